# Table 1 (the paper's tab:sim) on the tabletop benchmark: Vid2Robot, UniSkill, ViVLA and SeeTraceAct x
# the category-balanced and precision-sensitive splits x same- and cross-embodiment demos = 16 runs. Each
# run trains on its split's seen tasks with that setting's paired demos (the Panda's own episodes, or the
# GR1 humanoid's) and is evaluated on the split's unseen tasks, each episode conditioned on its seed's
# demo of the same kind. Vid2Robot drops VVCL in the same-embodiment runs (App. B; `vvcl` resolves itself).
#
# PAPER SCALE, meant for GPU machines (see _paper_scale.yaml):
#   dcvla run experiments/table1.yaml --dry-run                       # the 16 runs and their commands
#   dcvla run experiments/table1.yaml --executor slurm --jobs 16 --partition gpu --gpus-per-node 8
#   dcvla table experiments/table1.yaml --format latex
name: table1
base: _paper_scale.yaml

grid:
  method:
    method:
      - type: vid2robot
        num_frames: 64
        text_encoder: /models/siglip-so400m-patch14-224
      - type: uniskill
        isd_size: full
        isd_pretrained: /models/UniSkill/UniSkill_final_weight/idm.pth   # the official ISD (HF HanjungKim/UniSkill)
        depth_pretrained: /models/Depth-Anything-V2-Small-hf   # its frozen depth model (idm.pth has none)
        skill_interval: 20
      - type: vivla
        encoder_size: vitl
        encoder_pretrained: /models/vjepa2-vitl-fpc64-256
        num_frames: 64
        laq_size: full
        laq_pretrained: /models/LAPA/laq_openx.pt              # the open-sourced LAPA LAQ (HF latent-action-pretraining/LAPA-7B-openx)
        lact_camera: observation.images.front
      - type: seetraceact
        encoder_size: vitl
        encoder_pretrained: /models/vjepa2-vitl-fpc64-256
        num_frames: 64
        trace_cameras: [front, side]
  split: {data.benchmark.split: [category_balanced, precision_sensitive]}
  demos: {data.benchmark.demos: [same, cross]}

table:
  kind: main
  rows: method
  columns: [split, demos]
  ours: seetraceact
  title: Success rate on the unseen tasks of each split (tabletop benchmark)
  labels:
    vid2robot: Vid2Robot
    uniskill: UniSkill
    vivla: ViVLA
    seetraceact: SeeTraceAct (Ours)
    category_balanced: Category-balanced split
    precision_sensitive: Precision-sensitive split
    same: Same-emb demo
    cross: Cross-emb demo
