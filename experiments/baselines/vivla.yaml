# ViVLA baseline (paper App. B): SeeTraceAct's V-JEPA 2 demo tokens + 9 LACT query tokens supervised with
# the codes of a frozen LAPA LAQ (8 demo segments + the robot's next latent action), CPU scale.
#
#   dcvla pretrain laq outputs/datasets/synthetic_tabletop --size tiny --offset 16 --steps 2000 \
#       --out outputs/laq/lapa_laq_tiny     # then set method.laq_pretrained to its model.safetensors
#   dcvla validate experiments/baselines/vivla.yaml
#   dcvla train experiments/baselines/vivla.yaml --out outputs/baselines/vivla
#
# CPU scale: a small random-init V-JEPA 2 on 16 demo frames, the tiny LAQ (random init unless
# laq_pretrained is set: random codes are deterministic but carry no motion; real use needs a trained
# LAQ). Full scale (the paper): encoder_size vitl with encoder_pretrained pointing at a local V-JEPA 2
# ViT-L fpc64-256, num_frames 64, laq_size full with laq_pretrained from
# `dcvla pretrain laq DATASET --size full --steps 100000`, and _base.yaml's full-scale notes.
name: baselines/vivla
base: ../ablations/_base.yaml
method:
  type: vivla
  encoder_size: small
  num_frames: 16
  perceiver_heads: 4
  perceiver_head_dim: 32
  laq_size: tiny
  laq_pretrained: null       # outputs/laq/lapa_laq_tiny/model.safetensors after `dcvla pretrain laq`
  lact_camera: observation.images.front
  lambda_lact: 1.0
  lact_loss: ce              # ce (codes) | regression (MSE to the continuous LAQ latents)
