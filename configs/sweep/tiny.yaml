# imrl-sweep configs/sweep/tiny.yaml: the smallest sweep (3 variants x 1 seed, seconds of training
# each), used by tests/sim/test_sweep.py. A real comparison lists its variants over the full
# configs/policy/imrl.yaml and several seeds, e.g. seeds: [0, 1, 2].
# Every (variant, seed) trains into OUT/VARIANT/seed-SEED with imrl-train; a run whose
# bc/policy/checkpoint.json (a vis run's policy/checkpoint.json) exists is finished and kept.
out: runs/sweep-tiny
seeds: [0]
set:                              # every run: tiny data and tiny optimisation
  representation.data.food_images: data/food_images.hdf5
  representation.data.demos: data/demos.hdf5
  bc.data.demos: data/demos.hdf5
  bc.data.success_only: false
  representation.encoder.kind: small_cnn
  representation.encoder.input_size_px: 32
  representation.optim.epochs: 1
  representation.optim.steps_per_epoch: 2
  representation.optim.properties_per_batch: 2
  representation.optim.images_per_property: 2
  representation.optim.sequences_per_batch: 1
  bc.optim.epochs: 1
  bc.optim.eval_every: 1
  bc.optim.batch_size: 16
  bc.model.hidden: [32]
variants:
  - name: full                    # every representation loss term
  - name: no_temporal             # the ablation: no temporal loss
    set:
      representation.losses.temporal.enabled: false
  - name: vis                     # the Vis baseline: imrl-train --stage vis (its primitive, no training)
    stage: vis
eval:                             # imrl-eval of every run's policy, beside the expert
  policies: [expert]
  smoke: true
  only: [seen]
  ablations: [no_temporal]        # drawn against full in fig4.png's ablation panel, vis and the expert as baselines
