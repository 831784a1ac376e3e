# imrl-eval defaults: the closed-loop evaluation matrix (every policy on the same seeded episodes).
# Episode (or AFS run) i of a condition has the seed (scene and policy)
#   seed * 1_000_000_000 + (zlib.crc32(KEY) % 100_000) * 10_000 + i
# with KEY the UTF-8 bytes of "BOWL|FOOD" (seen, unseen) or "afs|BOWL|FOOD" (AFS runs), names as written
# here. It depends on nothing else, so an episode keeps its seed whichever conditions are enabled.
# A missing or null group (seen, unseen, afs) is not evaluated.
policies: [bundled, expert]      # specs for make_policy ('expert', 'bundled' or a checkpoint folder)
run: default                     # configs/run/default.yaml: physics, executor rates, metric thresholds
safety: default                  # configs/safety/default.yaml, a YAML path, or "off"
fill_fraction: 0.5               # of the bowl's volume, every episode
seed: 0
workers: 2                       # processes; each episode is independent (results do not depend on it)
seen:                            # trained conditions
  bowls: [white_circular]
  foods: [cereal, water, jello]
  episodes: 20                   # independent one-scoop episodes, each from a fresh bowl
unseen:                          # zero-shot: never used for training or tuning
  bowls: [large_blue_circular, small_blue_circular, transparent_square]
  foods: [rice, mixed_beans, milk]
  episodes: 20                   # the issue's at least 20 per condition (seeds 0-9 as with 10, so earlier runs carry on)
afs:                             # the paper's AFS: N sequential scoops from one bowl, no refill
  bowl: white_circular
  food: cereal
  scoops: 10
  runs: 1
