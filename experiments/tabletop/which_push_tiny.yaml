# The fastest setting found that separates a demo-conditioned method from no_demo with all five methods
# trained and evaluated alike (issue 31, docs/quickstart_size.md): the `which_push` demo-needed family (one
# instruction, "Push the object the demonstration pushes onto the yellow square", two targets, the red block
# and the coke can: only the demo says which; 10 Panda episodes per task with paired GR1 humanoid demos, 30
# held-out evaluation seeds per task, 64x64 images), the `tiny` backbone at random init, 2000 steps of
# batch 16, each method evaluated on the same 60 held-out episodes conditioned on each seed's GR1 demo. A
# policy that ignores its demo succeeds on at most half of its pushes.
#
#   dcvla run experiments/tabletop/which_push_tiny.yaml --jobs 2     # 45.5 min on 2 cores from a fresh clone
#
# Measured (docs/quickstart_size.md): no_demo 16/60 = 26.7% [17.1, 39.0], Vid2Robot 11.7%, UniSkill 40.0%,
# ViVLA 45/60 = 75.0% [62.8, 84.2], SeeTraceAct 39/60 = 65.0% [52.4, 75.8].
#
# It is experiments/quickstart.yaml (its base: backbone, data, methods, table) without the 30-minute budget:
# 2000 steps instead of 1200, 30 evaluation seeds per task instead of 20, the tasks' own 300-step limit.
name: which_push_tiny
base: ../quickstart.yaml
description: 5 methods, tiny backbone, the which_push demo-needed family, 2000 steps, cross-embodiment demos

data:
  benchmark:
    eval_seeds: 30          # held-out evaluation seeds per task: 60 episodes per method

train:
  steps: 2000
  checkpoint_every: 1000

eval:
  max_steps: null         # the tasks' own limit (300 steps)

table:
  title: The which_push demo-needed family on the tiny backbone, 2000 steps, held-out seeds, cross-embodiment demos
