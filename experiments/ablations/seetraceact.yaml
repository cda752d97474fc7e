# Table 4: SeeTraceAct and its four ablations, as one grid (5 runs). Every row is a field of the one
# method config; `description` labels the runs.
#
#   dcvla validate experiments/ablations/seetraceact.yaml
#   dcvla train experiments/ablations/seetraceact.yaml --run 'ablations/seetraceact/row=full'
#
# CPU scale: a small V-JEPA 2 (random init) over 16 demo frames. Full scale (the paper): encoder_size vitl
# with encoder_pretrained pointing at facebook/vjepa2-vitl-fpc64-256, num_frames 64, and _base.yaml's
# full-scale notes.
name: ablations/seetraceact
base: _base.yaml
method:
  type: seetraceact
  encoder_size: small
  num_frames: 16
  trace_cameras: [front, side]   # the synthetic tabletop's static views
grid:
  row:
    description: [full, no_trace, no_validity_head, siglip_encoder, trace_3d]   # Table 4 rows
    method.trace: [2d, none, 2d, 2d, 3d]
    method.validity_head: [true, true, false, true, true]
    method.video_encoder: [vjepa2, vjepa2, vjepa2, siglip, vjepa2]
