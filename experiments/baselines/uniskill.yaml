# UniSkill baseline (paper App. B): a frozen UniSkill ISD turns demo frames (j, j+k), k = 20, into a 64-d
# skill, projected (Linear + LayerNorm) to ONE VLM token after the image/language tokens; action loss only.
#
#   dcvla pretrain uniskill-isd outputs/datasets/synthetic_tabletop outputs/datasets/synthetic_tabletop_gr1 \
#       --size tiny --interval 20 --steps 2000 --out outputs/uniskill/isd_tiny.safetensors
#   #   then set method.isd_pretrained to that file
#   dcvla validate experiments/baselines/uniskill.yaml
#   dcvla train experiments/baselines/uniskill.yaml --out outputs/baselines/uniskill
#
# CPU scale: the tiny ISD (random init unless isd_pretrained is set: random skills are deterministic but
# carry no motion; real use needs a trained ISD). Full scale (the paper): isd_size full with isd_pretrained
# pointing at the official idm.pth (HF HanjungKim/UniSkill) or at `dcvla pretrain uniskill-isd DATASETS
# --size full`, depth_pretrained / rgb_pretrained at local Depth-Anything-V2-Small-hf / ResNet-18 dirs,
# demo_camera the ego/agent view, and _base.yaml's full-scale notes.
name: baselines/uniskill
base: ../ablations/_base.yaml
method:
  type: uniskill
  isd_size: tiny
  isd_pretrained: null       # outputs/uniskill/isd_tiny.safetensors after `dcvla pretrain uniskill-isd`
  skill_interval: 20
  index_mapping: progress    # j = round(t / (L_robot - 1) * (L_demo - 1)); raw: j = t (UniSkill's)
  skill_source: demo         # robot: hindsight skills from the robot's own video (UniSkill's policy recipe)
