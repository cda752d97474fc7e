# Vid2Robot baseline (paper App. B): SigLIP demo tokens + VVCL + VTCL on the shared backbone, CPU scale.
#
#   dcvla validate experiments/baselines/vid2robot.yaml
#   dcvla train experiments/baselines/vid2robot.yaml --out outputs/baselines/vid2robot
#
# CPU scale: 16 demo frames through the small backbone's SigLIP, a tiny random-init SigLIP text tower,
# cross-embodiment demos (VVCL on). Full scale (the paper): num_frames 64, encoder_image_size null (the
# backbone's 224), embed_dim 512, text_encoder pointing at a local google/siglip-so400m-patch14-224 (its
# tokenizer needs the `sentencepiece` package), and _base.yaml's full-scale notes. Same-embodiment
# setting: method.vvcl false.
name: baselines/vid2robot
base: ../ablations/_base.yaml
method:
  type: vid2robot
  num_frames: 16
  embed_dim: 128
  text_encoder: null         # full scale: /path/to/google/siglip-so400m-patch14-224
  vvcl: null                 # resolved: on for cross-embodiment demos, off for same-embodiment
  lambda_vvcl: 1.0
  lambda_vtcl: 1.0
