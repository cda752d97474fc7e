# SeeTraceAct on the tabletop benchmark's real-world split, cross- and same-embodiment demos (2 runs).
#
#   dcvla validate experiments/tabletop/seetraceact.yaml
#   dcvla run experiments/tabletop/seetraceact.yaml     # train + evaluate both runs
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
  demos: {data.benchmark.demos: [cross, same]}   # GR1 humanoid demos, or the Panda's own (train and eval)
