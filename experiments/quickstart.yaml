# The embedded-default quickstart: a short real training run of SeeTraceAct (`small` backbone, a small
# V-JEPA 2 demo encoder) on the simulated tabletop benchmark, cross-embodiment: every Panda training
# episode is conditioned on a GR1 humanoid's demonstration of the same task from the same initial state.
# The benchmark (real-world split: 4 seen tasks, 3 episodes each, 64x64 images; one evaluation seed per
# unseen task) is generated on first use, with 2 processes (framework/benchmarks/tabletop).
#
#   dcvla train experiments/quickstart.yaml
#   dcvla train experiments/quickstart.yaml --set train.steps=2000 --out outputs/quickstart-long
#
# Full-scale settings (the paper's appendix) are the TrainConfig defaults; this file scales them down.
# experiments/tabletop/ has the benchmark at its CPU default (10 episodes per task, 128x128).
name: quickstart
description: SeeTraceAct, small backbone, tabletop benchmark (real-world split), GR1 demos, CPU-sized schedule
output_dir: outputs

backbone:
  type: gr00t_n15
  size: small
  tune_llm: true        # random init here (no pretrained weights): train every part
  tune_visual: true
  attn_implementation: eager   # ~20% faster than sdpa for bf16 training on CPU

method:
  type: seetraceact
  encoder_size: small   # V-JEPA 2, random init (no hub here); full scale: vitl + encoder_pretrained
  num_frames: 16        # demo frames sampled uniformly (paper: 64)
  trace_cameras: [front, side]

data:
  dataset: outputs/datasets/tabletop_quickstart/robot
  demo_dataset: outputs/datasets/tabletop_quickstart/demos_gr1
  tabletop:
    split: real_world
    episodes: 3
    eval_seeds: 1
    image_size: 64
    workers: 2
  cameras: [observation.images.front, observation.images.side, observation.images.wrist]
  num_workers: 1

train:
  steps: 150
  batch_size: 16
  lr: 3.0e-4
  warmup_steps: 20
  mixed_precision: bf16
  log_every: 10
  checkpoint_every: 50
