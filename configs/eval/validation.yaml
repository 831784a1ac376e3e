# imrl-eval --config validation: the conditions design choices are selected on. Its "unseen" group
# is bowls and foods that no demonstration holds but that are not the eval's unseen conditions
# (configs/eval/default.yaml): the training-only bowls of the food-image set, a validation-only bowl
# smaller than any of them (small_orange_circular), and the food-image set's other foods.
# The eval's unseen bowls and foods are never used to train, tune or select anything.
policies: [bundled]
run: default
safety: default
fill_fraction: 0.5
seed: 1                          # not the eval's seeds either
workers: 2
seen:
  bowls: [white_circular]
  foods: [cereal, water, jello]
  episodes: 5
unseen:
  bowls: [red_circular, green_square, grey_circular, small_orange_circular]
  foods: [black_beans, soup, yogurt]
  episodes: 5                    # 60 scoops: 2 (24) could not tell an 18-point difference
afs:
  bowl: white_circular
  food: cereal
  scoops: 10
  runs: 1
