# A grid example: 2 learning rates x (2 zipped warmup/steps settings) = 4 runs of the tiny backbone.
#
#   dcvla validate experiments/examples/backbone_tiny_grid.yaml        # lists the 4 runs
#   dcvla train experiments/examples/backbone_tiny_grid.yaml --run 'tiny_grid/lr=0.0003,schedule=50'
name: tiny_grid
base: ../quickstart.yaml
backbone:
  type: gr00t_n15
  size: tiny
method:                          # the quickstart's SeeTraceAct (its method axis is dropped below)
  type: seetraceact
  encoder_size: small
  num_frames: 16
  trace_cameras: [front, side]
train:
  mixed_precision: "no"
grid:
  method: null                   # the base's 5-method axis: not swept here
  lr: {train.lr: [1.0e-4, 3.0e-4]}
  schedule:                      # zipped: 2 points, not 4
    train.steps: [50, 200]
    train.warmup_steps: [5, 20]
