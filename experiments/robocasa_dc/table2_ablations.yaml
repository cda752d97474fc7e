# Table 2 (the paper's tab:ablation) on RoboCasa-DC: the no-demo backbone and SeeTraceAct ablations,
# cross-embodiment demos, averaged over both splits = 6 rows x 2 splits = 12 runs.
# PAPER SCALE, GPU only; data layout and train -> serve -> client -> table steps: see _base.yaml
# (client: --demo-kind cross --demos /data/robocasa_dc/eval/demos_gr1).
#   dcvla run experiments/robocasa_dc/table2_ablations.yaml --dry-run
#   dcvla table experiments/robocasa_dc/table2_ablations.yaml
name: robocasa_dc_table2
base: _base.yaml

data:
  benchmark: {demos: cross}

# no_validity_head: the paper's reading (in_front: points in front of the camera regressed, targets
# unclipped); set no_validity_targets: clipped in that row for the clipped-target variant (methods/seetraceact/README.md).
grid:
  row:
    description: [no_demo, no_trace, no_validity_head, siglip_encoder, trace_3d, full]   # Table 2 rows
    method:
      - {type: no_demo}
      - {type: seetraceact, trace: none, encoder_size: vitl, encoder_pretrained: /models/vjepa2-vitl-fpc64-256, num_frames: 64, trace_cameras: [left_view, right_view]}
      - {type: seetraceact, validity_head: false, no_validity_targets: in_front, encoder_size: vitl, encoder_pretrained: /models/vjepa2-vitl-fpc64-256, num_frames: 64, trace_cameras: [left_view, right_view]}
      - {type: seetraceact, video_encoder: siglip, num_frames: 64, trace_cameras: [left_view, right_view]}
      - {type: seetraceact, trace: 3d, encoder_size: vitl, encoder_pretrained: /models/vjepa2-vitl-fpc64-256, num_frames: 64, trace_cameras: [left_view, right_view]}
      - {type: seetraceact, encoder_size: vitl, encoder_pretrained: /models/vjepa2-vitl-fpc64-256, num_frames: 64, trace_cameras: [left_view, right_view]}
  split: {data.benchmark.split: [category_balanced, precision_sensitive]}

table:
  kind: ablation
  rows: row
  average: [split]
  ours: full
  title: Ablations on RoboCasa-DC, cross-embodiment demos, averaged over both splits
  labels:
    no_demo: GR00T N1.5 backbone (no demonstrations)
    no_trace: SeeTraceAct w/o trace supervision
    no_validity_head: SeeTraceAct w/o validity head
    siglip_encoder: SeeTraceAct w/o action-aware video encoder
    trace_3d: SeeTraceAct w/ 3D trace supervision
    full: SeeTraceAct (Ours)
