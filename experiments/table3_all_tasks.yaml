# Table 3 (the paper's tab:all-tasks-same-emb): every method trained on all tabletop tasks and evaluated
# on 50 held-out seeds of each, same-embodiment demos (to factor out the cross-embodiment gap), with each
# task's target interaction ratio (TIR). `dcvla table ... --format csv` writes the per-task CSV that
# `dcvla analyze tir RESULTS.csv --method seetraceact` reads (Spearman's rho of TIR vs SeeTraceAct's gain).
#
# PAPER SCALE, meant for GPU machines (see _paper_scale.yaml):
#   dcvla run experiments/table3_all_tasks.yaml --executor slurm --jobs 4 --partition gpu --gpus-per-node 8
#   dcvla table experiments/table3_all_tasks.yaml --format csv --out outputs/table3/results.csv
#   dcvla analyze tir outputs/table3/results.csv --method seetraceact
name: table3
base: _paper_scale.yaml

data:
  benchmark: {type: tabletop, split: null, demos: same}   # every task trains and is evaluated (held-out seeds)

grid:
  method:
    method:
      - {type: vid2robot, num_frames: 64, text_encoder: /models/siglip-so400m-patch14-224}
      - {type: uniskill, isd_size: full, isd_pretrained: /models/UniSkill/UniSkill_final_weight/idm.pth, depth_pretrained: /models/Depth-Anything-V2-Small-hf, skill_interval: 20}
      - {type: vivla, encoder_size: vitl, encoder_pretrained: /models/vjepa2-vitl-fpc64-256, num_frames: 64, laq_size: full, laq_pretrained: /models/LAPA/laq_openx.pt, lact_camera: observation.images.front}
      - {type: seetraceact, encoder_size: vitl, encoder_pretrained: /models/vjepa2-vitl-fpc64-256, num_frames: 64, trace_cameras: [front, side]}

table:
  kind: per_task
  rows: method
  ours: seetraceact
  title: Per-task success, all tasks trained, same-embodiment demos
  labels: {vid2robot: Vid2Robot, uniskill: UniSkill, vivla: ViVLA, seetraceact: SeeTraceAct (Ours)}
