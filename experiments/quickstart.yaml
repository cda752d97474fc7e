# The embedded-default quickstart: the whole loop at CPU size, on a family where the demo is needed. It
# generates the `which_push` demo-needed family of the tabletop benchmark (one instruction, "Push the object
# the demonstration pushes onto the yellow square", two targets, the red block and the coke can: only the
# demo says which; 10 Panda episodes per task with paired GR1 humanoid demos, 20 held-out evaluation seeds
# per task, 64x64 images; cached in outputs/datasets/), trains the no-demo backbone, SeeTraceAct and the
# three baselines alike (`tiny` backbone at random init, 1200 steps of batch 16), evaluates each on the same
# 40 held-out episodes conditioned on each seed's GR1 demo (cross-embodiment; episodes of at most 200
# steps), and prints the table with 95% Wilson intervals. A policy that ignores its demo succeeds on at most
# half of its pushes. Runs already finished are skipped on a rerun.
#
#   dcvla run experiments/quickstart.yaml --jobs 2     # <= 30 min on 2 cores, setup and generation included
#   dcvla run experiments/quickstart.yaml --dry-run    # the 5 runs and their commands
#   dcvla table experiments/quickstart.yaml --format latex
#
# Sized to 30 minutes on 2 cores (docs/quickstart_size.md). On this data and backbone the methods separate
# only later: SeeTraceAct 25/60 = 41.7% at 1000 steps and 39/60 = 65.0% at 2000 against no_demo's 28-30% at
# 1500 and 3000; the five methods at 2000 steps on 60 episodes (experiments/tabletop/which_push_tiny.yaml)
# take ~45 minutes. Paper scale: table1.yaml, table2_ablations.yaml, table3_all_tasks.yaml; every
# demo-needed family at 112 px: experiments/tabletop/demo_needed.yaml.
name: quickstart
description: 5 methods, tiny backbone, the which_push demo-needed family, cross-embodiment demos, CPU-sized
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
    eval_seeds: 20          # held-out evaluation seeds per task: 40 episodes per method
    image_size: 64
    workers: 2              # generation processes
    vcodec: h264
    demos: cross
  cameras: [observation.images.front, observation.images.side, observation.images.wrist]
  num_workers: 0          # decoding in the training process: one core per run with --jobs 2

train:
  steps: 1200
  batch_size: 16
  lr: 3.0e-4
  warmup_steps: 100
  mixed_precision: auto  # bf16 where the CPU/GPU has it natively (AMX, AVX512-BF16), fp32 elsewhere
  log_every: 100
  checkpoint_every: 600

eval:
  executed_steps: 8     # of each H = 16 chunk
  max_steps: 200        # per episode (the tasks' own limit is 300; most successes take 110-200 steps, failures
                        # run to the limit and were most of the evaluation's time)
  workers: 1            # one environment process per run (two runs at once with --jobs 2)
  videos_per_task: 1    # outputs/quickstart/<run>/eval/videos/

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
  title: Quickstart (CPU size), the which_push demo-needed family, held-out seeds, cross-embodiment demos
  labels:
    no_demo: GR00T N1.5 backbone (no demonstrations)
    vid2robot: Vid2Robot
    uniskill: UniSkill
    vivla: ViVLA
    seetraceact: SeeTraceAct (Ours)
