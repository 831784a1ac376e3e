# imrl-record defaults: the paper's seen bowl and foods (10 fresh bowls per seen food), and from each
# bowl three sequential scoops, each its own demo: 90 demos, two thirds from partly emptied bowls
# (a meal's later scoops; with fresh-bowl demos only, the policy's second scoop often missed, and
# with two per bowl its third).
# Bowl i of foods[j] has seed = seed * 1_000_000 + 1_000 * j + i (scene and policy) and a fill
# fraction drawn uniformly from fill_range by numpy.random.default_rng(that seed).
bowl: white_circular
foods: [cereal, jello, water]
demos_per_food: 10
scoops_per_bowl: 3
seed: 0
fill_range: [0.35, 0.7]   # of the bowl's volume; the expert is tuned at 0.5 and weak at 0.25
render_size_px: 128       # both cameras, square
policy: expert_anchored   # the scripted demonstrator, scooping at the anchor and heading the anchored policy
                          # measures (policies/scene_anchor.py): each demo's path is exactly anchored there
robot: ur3e
safety: default           # configs/safety/default.yaml, a YAML path, or "off"
run: default              # configs/run/default.yaml: physics, executor rates, metric thresholds
out: data/demos.hdf5
