# Why does no_demo fail press_button in experiments/tabletop/learning.yaml (0/20 held-out seeds at step
# 3750, 100% close_laptop)? Press_button alone, the same 40 training episodes and 20 held-out seeds (the
# generator's seeds depend only on task, split and index, so both datasets hold the same episodes), 1500
# steps of batch 16 = the 24000 press_button samples the 3-task run saw in 4500 steps:
#   privileged=false  the robot state only (the 3-task benchmark, its press_button episodes 0-39)
#   privileged=true   the state also holds every object's position and joint positions (a debugging
#                     switch, data.benchmark.privileged_state): if this learns and `robot` does not, the
#                     gap is seeing which button is the pink one, not the control
#
#   dcvla run experiments/tabletop/learning_press_button.yaml
#
# Results: docs/learning.md.
base: learning.yaml
name: learning_press_button
description: press_button alone, with and without privileged object state

method:
  type: no_demo

train:
  steps: 1500           # 24000 samples: as many press_button samples as the 3-task run's 4500 steps
  checkpoint_every: 750

eval:
  tasks: [press_button]

grid:
  method: null          # no_demo only (learning.yaml's method axis dropped)
  privileged:
    data.benchmark.privileged_state: [false, true]
    data.benchmark.tasks: [[press_button, push_block, close_laptop], [press_button]]
    data.episodes:
      - [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27,
         28, 29, 30, 31, 32, 33, 34, 35, 36, 37, 38, 39]  # the 3-task benchmark's press_button episodes
      - null

table:
  kind: main
  rows: privileged
  labels: {"false": robot state, "true": robot + object state}
  title: press_button alone, held-out seeds, with and without privileged object state
