# Methods that differ on the embedded benchmark (issue 16): the demo-needed families, where one
# instruction covers two targets and only the demonstration says which (which_button: pink / blue,
# which_push: red block / coke can, which_block: blue / green). A policy that ignores its demo succeeds on
# at most half of a family's episodes (`dcvla benchmark info tabletop`). All five methods are trained the
# same way on the six tasks (20 Panda episodes each, paired GR1 demos) and evaluated on 30 held-out seeds
# per task (initial states disjoint from every training episode), with the demo-use probe beside the table.
#
#   dcvla run experiments/tabletop/demo_needed.yaml          # generation, then each method: train + eval
#   dcvla analyze demo-use outputs/demo_needed/method=*      # open loop: demo swap vs noise (~1: ignored)
#   dcvla eval outputs/demo_needed/<run> --swapped-demos     # closed loop: success with the wrong target's demo
#
# CPU scale as the learning experiment (experiments/tabletop/learning.yaml, docs/learning.md): small
# backbone, 112 px, three cameras, 4500 steps of batch 16 (about an hour per method on 2 cores).
name: demo_needed
description: five methods on the demo-needed tabletop families, held-out seeds, chance = half the success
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
    split: demo_needed  # the six family tasks: all trained, evaluated on held-out seeds
    episodes: 20
    eval_seeds: 30
    image_size: 112
    workers: 2
    vcodec: h264
    demos: cross
  cameras: [observation.images.front, observation.images.side, observation.images.wrist]
  num_workers: 1

train:
  steps: 4500
  batch_size: 16
  lr: 3.0e-4
  warmup_steps: 200
  mixed_precision: auto  # bf16 where the CPU/GPU has it natively (AMX, AVX512-BF16), fp32 elsewhere
  log_every: 50
  checkpoint_every: 1500  # checkpoints kept for the success-vs-steps curve
  keep_checkpoints: 5

eval:
  executed_steps: 8
  workers: 2
  videos_per_task: 1

grid:
  method:
    method:
      - {type: no_demo}
      - {type: vid2robot, num_frames: 16, embed_dim: 128}
      - {type: uniskill, isd_size: tiny, skill_interval: 20}   # random-init ISD at CPU scale
      - {type: vivla, encoder_size: small, num_frames: 16, perceiver_heads: 4, perceiver_head_dim: 32, laq_size: tiny, lact_camera: observation.images.front}
      - {type: seetraceact, encoder_size: small, num_frames: 16, trace_cameras: [front, side]}

table:
  kind: main
  rows: method
  ours: seetraceact
  title: Demo-needed families (held-out seeds; a demo-blind policy reaches at most half its target success)
  labels:
    no_demo: GR00T N1.5 backbone (no demonstrations)
    vid2robot: Vid2Robot
    uniskill: UniSkill
    vivla: ViVLA
    seetraceact: SeeTraceAct (Ours)
