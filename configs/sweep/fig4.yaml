# imrl-sweep configs/sweep/fig4.yaml: the paper's Fig. 4 in simulation, every row on the same demos,
# the same BC (configs/policy/imrl.yaml's bc section), the same seeds and the same eval matrix.
#   imrl-food-images && imrl-record && imrl-sweep configs/sweep/fig4.yaml
# On the 2-core CPU machine each run trains in about 11 min (imagenet_frozen and no_geometric, which
# train less, in 2-4 min) and each policy's eval takes about 30 min: about 4 h in all.
# Not here, because they do not exist in this project: a SCONE-like RGB-only policy and Vis
# (Sundaresan et al., visual information only).
out: runs/fig4
seeds: [0]
variants:
  - name: imrl                      # the shipped config: every representation loss, the anchored action
  - name: imagenet_frozen           # the pretrained EfficientNet-Lite0 without representation learning
    set:
      representation.optim.epochs: 0
      representation.encoder.fine_tune: false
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
  # A ResNet-50 (or any torchvision ResNet state_dict: MoCo-v3's, say) from a file of yours, frozen;
  # without the file imrl-train stops with a clear error (nothing is downloaded):
  # - name: resnet50_frozen
  #   set:
  #     representation.encoder.kind: resnet50
  #     representation.encoder.weights_path: /path/to/resnet50.pth
  #     representation.encoder.input_size_px: 128
  #     representation.optim.epochs: 0
  #     representation.encoder.fine_tune: false
eval:
  config: default
  policies: [expert]
