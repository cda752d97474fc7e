# The embedded-default quickstart: the whole loop at CPU size. It generates a small tabletop benchmark
# (real-world split: 4 seen tasks x 2 Panda episodes with paired GR1 humanoid demos, 1 evaluation seed per
# task: a held-out initial state of each seen task and one of each unseen task, 64x64 images; cached in
# outputs/datasets/), trains the no-demo backbone, SeeTraceAct and the three baselines for a short real
# schedule (`small` backbone, random init), evaluates each on the 8 seeds conditioned on each seed's GR1 demo
# (cross-embodiment), and prints the Table-1-shaped result with seen and unseen tasks side by side. Runs
# already finished are skipped on a rerun.
#
#   dcvla run experiments/quickstart.yaml              # <= 30 min on a 2-core CPU, generation included
#   dcvla run experiments/quickstart.yaml --dry-run    # the 5 runs and their commands
#   dcvla table experiments/quickstart.yaml --format latex
#
# Sized to finish in 30 minutes there (batch 8, 2 episodes per task, 120-step episodes: with batch 16, 3
# episodes and each task's own step limit it took ~50 min once seen tasks got their evaluation seeds).
# At this size the numbers are a smoke test of the pipeline, not a result: 150 steps on 8 episodes
# cannot solve unseen tasks, nor its seen ones. Where behaviour cloning does succeed at CPU scale:
# experiments/tabletop/learning.yaml and docs/learning.md. Paper scale: table1.yaml, table2_ablations.yaml,
# table3_all_tasks.yaml.
name: quickstart
description: 5 methods, small backbone, tabletop real-world split, cross-embodiment demos, CPU-sized
output_dir: outputs

backbone:
  type: gr00t_n15
  size: small
  tune_llm: true        # random init here (no pretrained weights): train every part
  tune_visual: true
  attn_implementation: eager   # ~20% faster than sdpa for bf16 training on CPU

data:
  benchmark:
    type: tabletop          # the registered benchmark (dcvla benchmark info tabletop)
    split: real_world
    episodes: 2
    eval_seeds: 1
    image_size: 64
    workers: 2
    demos: cross
  cameras: [observation.images.front, observation.images.side, observation.images.wrist]
  num_workers: 1

train:
  steps: 150
  batch_size: 8
  lr: 3.0e-4
  warmup_steps: 20
  mixed_precision: auto  # bf16 where the CPU/GPU has it natively (AMX, AVX512-BF16), fp32 elsewhere
  log_every: 10
  checkpoint_every: 150

eval:
  executed_steps: 8     # of each H = 16 chunk
  max_steps: 120        # per episode (the experts take 60-138 steps on these tasks; the tasks' own limits,
                        # 200-700, made evaluation 5 of the 8 minutes per method)
  workers: 2            # 2 environment processes, their chunk requests batched
  videos_per_task: 1    # outputs/quickstart/<run>/eval/videos/

grid:
  method:
    method:
      - {type: no_demo}
      - {type: vid2robot, num_frames: 16, embed_dim: 128}
      - {type: uniskill, isd_size: tiny, skill_interval: 20}   # random-init ISD: `dcvla pretrain uniskill-isd` for real use
      - {type: vivla, encoder_size: small, num_frames: 16, perceiver_heads: 4, perceiver_head_dim: 32, laq_size: tiny, lact_camera: observation.images.front}
      - {type: seetraceact, encoder_size: small, num_frames: 16, trace_cameras: [front, side]}

table:
  kind: main
  rows: method
  ours: seetraceact
  title: Quickstart (CPU size), real-world split (held-out seeds of the seen tasks, unseen tasks), cross-embodiment demos
  labels:
    no_demo: GR00T N1.5 backbone (no demonstrations)
    vid2robot: Vid2Robot
    uniskill: UniSkill
    vivla: ViVLA
    seetraceact: SeeTraceAct (Ours)
