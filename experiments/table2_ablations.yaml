# Table 2 (the paper's tab:ablation): SeeTraceAct's ablations and the plain backbone in the
# cross-embodiment setting, each row averaged over the category-balanced and precision-sensitive splits
# (6 rows x 2 splits = 12 runs). Every ablation is a field of the one SeeTraceAct config.
#
# PAPER SCALE, meant for GPU machines (see _paper_scale.yaml):
#   dcvla run experiments/table2_ablations.yaml --dry-run
#   dcvla run experiments/table2_ablations.yaml --executor slurm --jobs 12 --partition gpu --gpus-per-node 8
#   dcvla table experiments/table2_ablations.yaml
name: table2
base: _paper_scale.yaml

data:
  benchmark: {type: tabletop, demos: cross}

# no_validity_head: the paper's reading (in_front: points in front of the camera regressed, targets
# unclipped); set no_validity_targets: clipped in that row for the clipped-target variant (methods/seetraceact/README.md).
grid:
  row:
    description: [no_demo, no_trace, no_validity_head, siglip_encoder, trace_3d, full]   # Table 2 rows
    method:
      - {type: no_demo}
      - {type: seetraceact, trace: none, encoder_size: vitl, encoder_pretrained: /models/vjepa2-vitl-fpc64-256, num_frames: 64, trace_cameras: [front, side]}
      - {type: seetraceact, validity_head: false, no_validity_targets: in_front, encoder_size: vitl, encoder_pretrained: /models/vjepa2-vitl-fpc64-256, num_frames: 64, trace_cameras: [front, side]}
      - {type: seetraceact, video_encoder: siglip, num_frames: 64, trace_cameras: [front, side]}
      - {type: seetraceact, trace: 3d, encoder_size: vitl, encoder_pretrained: /models/vjepa2-vitl-fpc64-256, num_frames: 64, trace_cameras: [front, side]}
      - {type: seetraceact, encoder_size: vitl, encoder_pretrained: /models/vjepa2-vitl-fpc64-256, num_frames: 64, trace_cameras: [front, side]}
  split: {data.benchmark.split: [category_balanced, precision_sensitive]}

table:
  kind: ablation
  rows: row
  average: [split]
  ours: full
  title: Ablations, cross-embodiment demos, averaged over both splits
  labels:
    no_demo: GR00T N1.5 backbone (no demonstrations)
    no_trace: SeeTraceAct w/o trace supervision
    no_validity_head: SeeTraceAct w/o validity head
    siglip_encoder: SeeTraceAct w/o action-aware video encoder
    trace_3d: SeeTraceAct w/ 3D trace supervision
    full: SeeTraceAct (Ours)
