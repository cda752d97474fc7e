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
# It is what experiments/quickstart.yaml would be without the 30-minute budget; the quickstart runs the same
# data and methods for fewer steps.
name: which_push_tiny
description: 5 methods, tiny backbone, the which_push demo-needed family, 2000 steps, cross-embodiment demos
output_dir: outputs

backbone:
  type: gr00t_n15
  size: tiny              # 1.3M parameters, 56 px input (4 tokens per view); a `small` step costs 10-17x
  tune_llm: true          # random init here (no pretrained weights): train every part
  tune_visual: true
  attn_implementation: eager

data:
  benchmark:
    type: tabletop          # the registered benchmark (dcvla benchmark info tabletop)
    split: demo_needed
    tasks: [which_push_block, which_push_can]   # the family's two tasks (dcvla benchmark info tabletop)
    episodes: 10            # Panda training episodes per task, each with a paired GR1 demo
    eval_seeds: 30          # held-out evaluation seeds per task: 60 episodes per method
    image_size: 64
    workers: 2              # generation processes
    vcodec: h264
    demos: cross
  cameras: [observation.images.front, observation.images.side, observation.images.wrist]
  num_workers: 0          # decoding in the training process: one core per run with --jobs 2

train:
  steps: 2000
  batch_size: 16
  lr: 3.0e-4
  warmup_steps: 100
  mixed_precision: auto  # bf16 where the CPU/GPU has it natively (AMX, AVX512-BF16), fp32 elsewhere
  log_every: 100
  checkpoint_every: 1000

eval:
  executed_steps: 8     # of each H = 16 chunk
  workers: 1            # one environment process per run (two runs at once with --jobs 2)
  videos_per_task: 1    # outputs/which_push_tiny/<run>/eval/videos/

grid:
  method:
    method:
      - {type: no_demo}
      - {type: vid2robot, num_frames: 16, embed_dim: 128, perceiver_heads: 4, perceiver_head_dim: 32}
      - {type: uniskill, isd_size: tiny, skill_interval: 20}   # random-init ISD: `dcvla pretrain uniskill-isd` for real use
      - {type: vivla, encoder_size: small, num_frames: 16, perceiver_heads: 4, perceiver_head_dim: 32, laq_size: tiny, lact_camera: observation.images.front}
      - {type: seetraceact, encoder_size: small, num_frames: 16, trace_cameras: [front, side]}

table:
  kind: main
  rows: method
  ours: seetraceact
  title: The which_push demo-needed family on the tiny backbone, 2000 steps, held-out seeds, cross-embodiment demos
  labels:
    no_demo: GR00T N1.5 backbone (no demonstrations)
    vid2robot: Vid2Robot
    uniskill: UniSkill
    vivla: ViVLA
    seetraceact: SeeTraceAct (Ours)
