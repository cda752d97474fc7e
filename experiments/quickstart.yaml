# The embedded-default quickstart: a short real training run of the plain backbone (`no_demo`) at the
# `small` size on a procedural LeRobot v3.0 tabletop dataset that is written on first use.
#
#   dcvla train experiments/quickstart.yaml
#   dcvla train experiments/quickstart.yaml --set train.steps=2000 --out outputs/quickstart-long
#
# Full-scale settings (the paper's appendix) are the TrainConfig defaults; this file scales them down.
name: quickstart
description: no_demo policy, small backbone, synthetic tabletop data, CPU-sized schedule
output_dir: outputs

backbone:
  type: gr00t_n15
  size: small
  tune_llm: true        # random init here (no pretrained weights): train every part
  tune_visual: true
  attn_implementation: eager   # ~20% faster than sdpa for bf16 training on CPU

method:
  type: no_demo

data:
  dataset: outputs/datasets/synthetic_tabletop
  demo_dataset: outputs/datasets/synthetic_tabletop_gr1
  synthetic:
    num_tasks: 4
    episodes_per_task: 6
    min_length: 40
    max_length: 60
    image_size: 64
  num_workers: 1

train:
  steps: 150
  batch_size: 16
  lr: 3.0e-4
  warmup_steps: 20
  mixed_precision: bf16
  log_every: 10
  checkpoint_every: 50
