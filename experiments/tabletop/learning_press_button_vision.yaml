# press_button alone (experiments/tabletop/learning_press_button.yaml): no_demo learns it with the object
# positions in its state (17/20 held-out seeds) and not from images (0/20), so the gap is seeing which
# button is the pink one. Two ways to give the policy a better view, same data and schedule:
#   variant=seetraceact  SeeTraceAct: the GR1 demo (which shows the pink button pressed) and trace
#                        supervision, i.e. where the end effector goes in each static camera's image
#   variant=no_demo      no_demo with 64 vision tokens per camera instead of 16 (no pixel shuffle); the
#                        16-token no_demo is learning_press_button.yaml's privileged=false run
#
#   dcvla run experiments/tabletop/learning_press_button_vision.yaml
#
# Results: docs/learning.md.
base: learning.yaml
name: learning_press_button_vision
description: press_button alone, from images, with trace supervision or more vision tokens

data:
  benchmark:
    type: tabletop          # the registered benchmark (dcvla benchmark info tabletop)
    tasks: [press_button, push_block, close_laptop]  # the 3-task benchmark, its press_button episodes
  episodes: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25,
             26, 27, 28, 29, 30, 31, 32, 33, 34, 35, 36, 37, 38, 39]

train:
  steps: 1500           # as learning_press_button.yaml
  checkpoint_every: 750

eval:
  tasks: [press_button]

grid:
  method: null
  variant:
    method:
      - {type: seetraceact, encoder_size: small, num_frames: 16, trace_cameras: [front, side]}
      - {type: no_demo}
    backbone.use_pixel_shuffle: [null, false]

table:
  kind: main
  rows: variant
  title: press_button alone from images, with trace supervision or 64 vision tokens per camera
