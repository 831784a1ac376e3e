# imrl-sweep configs/sweep/fig4.yaml: the paper's Fig. 4 in simulation, every row on the same demos,
# the same BC (configs/policy/imrl.yaml's bc section), the same seeds and the same eval matrix.
#   imrl-food-images && imrl-record && imrl-sweep configs/sweep/fig4.yaml
# On the 2-core CPU machine each run trains in about 11 min (imagenet_frozen, scone_like and
# no_geometric, which train less, in 2-5 min; vis in seconds) and each policy's eval takes about
# 30 min (45 with 20 episodes per unseen condition): about 6 h in all.
# The baselines' rows: imagenet_frozen (the paper's pretrained feature extractor), scone_like (RGB
# frames and joints only: no representation learning, no scoop point, no geometry, joint targets)
# and vis (Sundaresan et al.'s Vis: visual information only, the demos' median scoop replayed open
# loop on the measured scoop point; policies/primitive.py; fitted in seconds).
out: runs/fig4
seeds: [0]
variants:
  - name: imrl                      # the shipped config: every representation loss, the anchored action
  - name: imagenet_frozen           # the pretrained EfficientNet-Lite0 without representation learning
    set:
      representation.optim.epochs: 0
      representation.encoder.fine_tune: false
  - name: scone_like                # a SCONE-like policy, RGB only: the frozen ImageNet trunk's features of the eye-in-hand
    set:                            # and environment frames and the joint positions -> joint targets (the same BC)
      representation.optim.epochs: 0
      representation.encoder.fine_tune: false
      bc.model.action: absolute
      bc.model.absolute_inputs: true
      bc.model.anchor_heading: false
      bc.model.scoop_point_input: false
      bc.model.thin_food_submersion_m: null  # the anchored action's floor bound: no anchor here
      bc.model.fallback_scoop: false         # nor its fallback scoop
      bc.model.fallback_stall_steps: null
  - name: vis                       # Vis (Sundaresan et al., visual information only): open loop, no learning
    stage: vis
  - name: no_visual_physical        # ablation: without the visual and physical representations
    set:
      representation.losses.ce.enabled: false
      representation.losses.triplet.enabled: false
  - name: no_temporal               # ablation: without the temporal one
    set:
      representation.losses.temporal.enabled: false
  - name: no_geometric              # ablation: without the geometric one (joint targets, image-space scoop point)
    set:
      bc.model.action: absolute
      bc.model.absolute_inputs: true  # the joint positions and the image-space scoop point (no anchor)
      bc.model.anchor_heading: false
      bc.model.thin_food_submersion_m: null
      bc.model.fallback_scoop: false
      bc.model.fallback_stall_steps: null
  # A ResNet-50 (or any torchvision ResNet state_dict: MoCo-v3's, say) from a file of yours, frozen;
  # without the file imrl-train stops with a clear error (nothing is downloaded):
  # - name: resnet50_frozen
  #   set:
  #     representation.encoder.kind: resnet50
  #     representation.encoder.weights_path: /path/to/resnet50.pth
  #     representation.encoder.input_size_px: 128
  #     representation.optim.epochs: 0
  #     representation.encoder.fine_tune: false
  # DINOv2 ViT-S/14 from Meta's backbone file (https://dl.fbaipublicfiles.com/dinov2/), frozen:
  # - name: dinov2_frozen
  #   set:
  #     representation.encoder.kind: dinov2_vits14
  #     representation.encoder.weights_path: /path/to/dinov2_vits14_pretrain.pth
  #     representation.encoder.input_size_px: 98
  #     representation.optim.epochs: 0
  #     representation.encoder.fine_tune: false
eval:
  config: default
  policies: [bundled, expert]       # beside the runs: the shipped checkpoint (trained on an earlier recording of
                                    # the same demo config, so not a same-demos row) and the scripted expert
  ablations: [no_visual_physical, no_temporal, no_geometric]  # fig4.png: against imrl in the ablation panel
