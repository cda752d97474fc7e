# SeeTraceAct on the tabletop benchmark's real-world split, cross- and same-embodiment demos (2 runs).
#
#   dcvla validate experiments/tabletop/seetraceact.yaml
#   dcvla train experiments/tabletop/seetraceact.yaml --run 'tabletop/seetraceact/demo=gr1'
#
# CPU scale: a small V-JEPA 2 (random init) over 16 demo frames. Full scale: encoder_size vitl with
# encoder_pretrained, num_frames 64, and _base.yaml's full-scale notes.
name: tabletop/seetraceact
base: _base.yaml
method:
  type: seetraceact
  encoder_size: small
  num_frames: 16
  trace_cameras: [front, side]
grid:
  demo:
    description: [gr1, panda]
    data.demo_dataset:
      - outputs/datasets/tabletop_real_world/demos_gr1     # cross-embodiment (GR1 humanoid)
      - outputs/datasets/tabletop_real_world/demos_panda   # same-embodiment (the episode itself)
