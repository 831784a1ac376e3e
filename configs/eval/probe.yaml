# imrl-eval --config probe: a zero-shot probe of bowls and foods written after the bundled policy was
# frozen (configs/probe/), in the fixed bowl and food schema. It estimates what hidden conditions
# would give. Like the eval's unseen conditions, it is never used to train, tune or select
# anything; unlike them, it spans more of the schema: a black bowl, a yellow square one, a wide
# shallow one (18 cm, 4.5 cm deep), a deep narrow one (11 cm, 8 cm deep) and tinted glass; lentils
# (3.5 mm), chickpeas (7 mm), juice, a pudding and a soup with 30 % vegetable pieces.
# Paths are relative to the repository root (run imrl-eval from there).
policies: [bundled, expert]
run: default
safety: default
fill_fraction: 0.5
seed: 7                          # neither the eval's nor validation's seeds
workers: 2
seen: null
unseen:
  bowls:
    - configs/probe/bowls/black_circular.yaml
    - configs/probe/bowls/yellow_square.yaml
    - configs/probe/bowls/wide_shallow_pink.yaml
    - configs/probe/bowls/deep_green_circular.yaml
    - configs/probe/bowls/tinted_glass_circular.yaml
  foods:
    - configs/probe/foods/lentils.yaml
    - configs/probe/foods/chickpeas.yaml
    - configs/probe/foods/orange_juice.yaml
    - configs/probe/foods/chocolate_pudding.yaml
    - configs/probe/foods/minestrone.yaml
  episodes: 4
afs: null
