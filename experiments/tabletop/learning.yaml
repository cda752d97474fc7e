# Closed-loop behaviour cloning at CPU scale (issue 14): does a policy trained from images on a 2-core
# machine succeed on held-out seeds of its own training tasks? Three tasks of three different scenes
# (press, push, articulated), 40 Panda episodes each with their paired GR1 demos, 20 held-out evaluation
# seeds per task (initial states disjoint from every training episode), 112 px images (the `small`
# vision tower's input size: no resampling), all three cameras.
#
#   dcvla run experiments/tabletop/learning.yaml            # generation ~35 min, then each run ~60 min + eval
#   dcvla eval outputs/learning/<run> --split seen          # the seen-task seeds again (resumable)
#
# Results, the success-vs-steps plot and the experiments behind the settings: docs/learning.md.
name: learning
description: behaviour cloning on 3 tabletop tasks, evaluated on held-out seeds of the same tasks
output_dir: outputs

backbone:
  type: gr00t_n15
  size: small
  tune_llm: true        # random init at CPU scale: train every part
  tune_visual: true
  attn_implementation: eager

data:
  benchmark:
    type: tabletop          # the registered benchmark (dcvla benchmark info tabletop)
    split: null         # training episodes and evaluation seeds for every listed task
    tasks: [press_button, push_block, close_laptop]
    episodes: 40
    eval_seeds: 20
    image_size: 112
    workers: 2
    vcodec: h264
    demos: cross
  cameras: [observation.images.front, observation.images.side, observation.images.wrist]
  num_workers: 1

train:
  steps: 4500          # 57 min at the 1.32 steps/s measured here (bf16, batch 16, 3 cameras)
  batch_size: 16
  lr: 3.0e-4
  warmup_steps: 200
  mixed_precision: auto  # bf16 where the CPU/GPU has it natively (AMX, AVX512-BF16), fp32 elsewhere
  log_every: 50
  checkpoint_every: 750  # checkpoints kept for the success-vs-steps curve
  keep_checkpoints: 10

eval:
  executed_steps: 8
  workers: 2
  videos_per_task: 1

grid:
  method:
    method:
      - {type: no_demo}
      - {type: seetraceact, encoder_size: small, num_frames: 16, trace_cameras: [front, side]}

table:
  kind: main
  rows: method
  ours: seetraceact
  title: Behaviour cloning at CPU scale, held-out seeds of the training tasks
