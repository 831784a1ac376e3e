# The labelled food-image set: stands in for the paper's labelled internet photos of food.
# 8 foods x 4 bowls x 4 fills = 128 scenes, 6 views each = 768 images at 128 px (about 3 min here).
# Never the eval's unseen bowls or foods (configs/eval/default.yaml: unseen): the zero-shot numbers
# are only zero-shot if no stage of training saw them (tests/unit/test_eval_config.py checks it).
foods: [black_beans, cereal, green_beans, jello, soup, water, yellow_beans, yogurt]
bowls: [white_circular, red_circular, green_square, grey_circular]  # the last three: training only
fill_fractions: [0.2, 0.4, 0.6, 0.8]
views_per_scene: 6
size_px: 128
seed: 0
holdout_fraction: 0.2        # whole scenes of every food held out for the test split
settle_s: 0.4
view:                        # a free camera looking at the bowl from above and the side
  distance_m: [0.28, 0.45]
  elevation_deg: [-80.0, -35.0]
  azimuth_deg: [0.0, 360.0]
  lookat_jitter_m: 0.015
  fovy_deg: [35.0, 50.0]
lighting:
  ambient: [0.25, 0.6]
  diffuse: [0.3, 0.7]
  top_light: [0.2, 0.8]
