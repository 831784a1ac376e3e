# imrl-train --stage representation configs/policy/representation.yaml
# IMRL's representation: all four losses on the ImageNet-pretrained EfficientNet-Lite0, fine-tuned.
# The paper did not publish k, alpha, r, m or the lambdas; these are this project's choices.
encoder:
  kind: efficientnet_lite0     # efficientnet_lite0 | resnet18 | resnet50 | dinov2_vit{s,b,l}14[_reg] (weights_path: a local file) | small_cnn
  weights_path: null
  fine_tune: true
  input_size_px: 96            # 96 px: ~3x faster than 128 px on CPU, as SCONE's 96 x 96 input
model:
  z_vp_dim: 64                 # visual-physical embedding (unit norm)
  z_u_dim: 32                  # temporal-dynamics embedding
  temporal_frames: 4           # N frames shuffled per sequence
losses:                        # total = sum of weight * term over the enabled terms
  ce: {enabled: true, weight: 1.0}
  triplet: {enabled: true, weight: 1.0, margin: 0.2, mining: batch_hard}
  temporal: {enabled: true, weight: 0.5}
  fullness: {enabled: true, weight: 20.0}  # MSE of a [0, 1] quantity is small: at 5, held-out MAE 0.118 vs 0.099
augment:                       # the paper's: random centre crop, horizontal flip, colour jitter, Gaussian blur
  crop_scale: [0.75, 1.0]
  hflip: 0.5
  brightness: 0.3
  contrast: 0.3
  saturation: 0.2
  hue: 0.02
  blur_p: 0.3
  blur_sigma: [0.1, 1.5]
data:
  food_images: data/food_images.hdf5   # imrl-food-images
  demos: data/demos.hdf5               # imrl-record (the temporal loss)
  real_photos_csv: null                # or a CSV file,food_type,property,fullness of real photos
  real_photos_heldout_fraction: 0.2
optim:
  epochs: 10
  steps_per_epoch: null        # null: one pass over the training images per epoch
  properties_per_batch: 4      # P x K batches for the triplet loss
  images_per_property: 8
  sequences_per_batch: 4
  lr: 1.0e-3
  encoder_lr_scale: 0.3
  weight_decay: 1.0e-4
  seed: 0
  threads: 1
