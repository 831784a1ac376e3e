# imrl-train (configs/policy/imrl.yaml): the IMRL policy, the representation stage then BC on it.
# The bundled policy (policies/bundled/imrl_sim) is this config, reproduced by:
#   imrl-food-images && imrl-record && imrl-train --out runs/imrl --export policies/bundled/imrl_sim --overwrite
# The paper did not publish k, alpha, r, m, the lambdas or the BC sizes; these are this project's choices.
representation:             # = configs/policy/representation.yaml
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
bc:
  representation_checkpoint: null   # null: the representation this run trains (OUT/representation)
  model:
    frames: 2                  # k: the last k eye-in-hand frames and joint positions
    hidden: [512, 512]
    modes: 5                   # robomimic's BC-GMM default
    min_std: 1.0e-4            # in normalised action units (robomimic)
    action: anchored           # the spoon tip's next pose relative to the scoop point the RGB-D env camera measures,
                               # turned into joints by IK (policies/scene_anchor.py). "absolute" (the next joint
                               # target) memorises the demos' bowl: 3 % SUR on unseen bowls; "delta" got stuck
    time_input: true           # time since the scoop's first step
    absolute_inputs: false     # no joint positions or image-space scoop point: the tip's pose relative to the anchor
                               # says where the spoon is (both place the scoop in the demos' bowl)
    anchor_heading: true       # the anchor's frame turns with the scoop's heading (the drag through the most food,
                               # measured with the anchor; the demos' expert scoops at that anchor and heading)
    z_dropout: 0.8             # dropout on each frame's z in training: at 0 the policy froze mid-scoop on foods and
                               # bowls no demo holds (0/18 on configs/eval/validation.yaml's, 12/18 at 0.5); 0.8 and no
                               # absolute inputs were chosen on that config (README: the learned policy)
    thin_food_submersion_m: 0.006  # run time only: over food thinner than the 10 mm floor bound + 6 mm the bound
    thin_food_floor_m: 0.007       # comes down to let the dish 6 mm under the surface, to 7 mm at the lowest (the
                                   # small validation bowl's thin layers: 8 of its 30 scoops gained on seeds 1 and 2,
                                   # no one-scoop episode lost; README: the floor bound)
    fallback_scoop: true       # run time: a scoop the network would end without one (before the spoon has been
                               # below the rim it turns back up or says done) follows the demos' median scoop from
                               # where that passes the spoon; the network's own scoops are never changed (validation:
                               # 1 of 120 one-scoop episodes gained, none lost; README: the fallback scoop)
    fallback_stall_steps: 15   # ... and so does a spoon held still below the rim, 5 mm or more short of its target,
                               # 15 policy steps in a row (held there, in a meal's later scoops), from the
                               # fallback's pose nearest it after the dive
    done_progress: 0.95        # done once the predicted progress reaches it ...
    max_steps_factor: 1.1      # ... or after 1.1 x the longest demo's steps
  optim:
    epochs: 100                # validation action error is lowest by ~20-100 epochs and grows after (overfitting)
    batch_size: 64
    lr: 1.0e-3
    z_lr_scale: 0.1            # the z heads (fine-tuned by BC) learn 10x slower
    weight_decay: 1.0e-4
    fine_tune: z_heads         # z_heads | none (the image trunk's features are cached, not fine-tuned)
    q_noise_rad: 0.02          # joint-input noise; the target stays the demonstrated one
    progress_weight: 1.0
    eval_every: 25
    seed: 0
    threads: 1
  data:
    demos: data/demos.hdf5     # imrl-record: 30 bowls (white_circular x cereal, jello, water) x 3 sequential scoops
    train_filter: train
    valid_filter: valid
    success_only: true         # the expert's unsuccessful training demos are left out (71 of the 81 train)
    augment_copies: 0          # N > 0: the trunk also encodes N augmented copies of every frame (bc.data.augment:
                               # shift, crop, colour jitter, channel gain, blur; no flip); 4 was no better closed loop
  storage: fp16                # the deployable checkpoint's weights (the model is rounded to it before evaluation)
