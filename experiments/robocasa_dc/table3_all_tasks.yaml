# Table 3 (the paper's tab:all-tasks-same-emb) on RoboCasa-DC: every method trained on all 24 tasks,
# same-embodiment demos, evaluated on 50 held-out seeds per task = 4 runs.
# PAPER SCALE, GPU only; data layout and train -> serve -> client -> table steps: see _base.yaml
# (client: --demo-kind same --demos /data/robocasa_dc/eval/demos_panda --tasks <all 24 tasks>).
#   dcvla run experiments/robocasa_dc/table3_all_tasks.yaml --dry-run
#   dcvla table experiments/robocasa_dc/table3_all_tasks.yaml
name: robocasa_dc_table3
base: _base.yaml

data:
  benchmark: {split: all_tasks, demos: same}   # /data/robocasa_dc/all_tasks_same/panda

grid:
  method:
    method:
      - {type: vid2robot, num_frames: 64, text_encoder: /models/siglip-so400m-patch14-224}
      - {type: uniskill, isd_size: full, isd_pretrained: /models/UniSkill/UniSkill_final_weight/idm.pth, depth_pretrained: /models/Depth-Anything-V2-Small-hf, skill_interval: 20}
      - {type: vivla, encoder_size: vitl, encoder_pretrained: /models/vjepa2-vitl-fpc64-256, num_frames: 64, laq_size: full, laq_pretrained: /models/LAPA/laq_openx.pt, lact_camera: observation.images.left_view}
      - {type: seetraceact, encoder_size: vitl, encoder_pretrained: /models/vjepa2-vitl-fpc64-256, num_frames: 64, trace_cameras: [left_view, right_view]}

table:
  kind: per_task
  rows: method
  ours: seetraceact
  title: Per-task success on RoboCasa-DC, all 24 tasks trained, same-embodiment demos
  labels: {vid2robot: Vid2Robot, uniskill: UniSkill, vivla: ViVLA, seetraceact: SeeTraceAct (Ours)}
