# Quickstart size search, candidate B (issue 31, docs/quickstart_size.md): candidate A's data (the which_push
# demo-needed family at 64 px, 10 Panda episodes per task with paired GR1 demos, 30 held-out seeds per task)
# on the `tiny` backbone (1.3M parameters, 56 px, 4 tokens per view; a training step ~17x cheaper than
# `small`'s), 3000 steps of batch 16 with a checkpoint every 500 steps, SeeTraceAct and no_demo:
#
#   dcvla run experiments/tabletop/quickstart_size_tiny.yaml              # train both, evaluate the last step
#   dcvla eval outputs/quickstart_size_tiny/method=<m> --checkpoint 1000  # a curve point
name: quickstart_size_tiny
description: quickstart size search, candidate B, which_push family at 64 px on the tiny backbone, SeeTraceAct and no_demo
output_dir: outputs

backbone:
  type: gr00t_n15
  size: tiny
  tune_llm: true
  tune_visual: true
  attn_implementation: eager

data:
  benchmark:
    type: tabletop
    split: demo_needed
    tasks: [which_push_block, which_push_can]
    episodes: 10
    eval_seeds: 30
    image_size: 64
    workers: 1
    vcodec: h264
    demos: cross
  cameras: [observation.images.front, observation.images.side, observation.images.wrist]
  num_workers: 0

train:
  steps: 3000
  batch_size: 16
  lr: 3.0e-4
  warmup_steps: 100
  mixed_precision: auto  # bf16 where the CPU/GPU has it natively (AMX, AVX512-BF16), fp32 elsewhere
  log_every: 100
  checkpoint_every: 500
  keep_checkpoints: 10

eval:
  executed_steps: 8
  workers: 1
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
  title: which_push at 64 px, 10 episodes per task, held-out seeds (a demo-blind policy reaches at most half its push success)
