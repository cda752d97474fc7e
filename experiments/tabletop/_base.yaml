# Shared settings of the tabletop benchmark files (a partial base: files named _*.yaml are not runs).
# The benchmark (framework/benchmarks/tabletop) is generated on first use from data.tabletop: Panda
# training episodes of the split's seen tasks with paired GR1 demos, and evaluation seeds of its unseen
# tasks with their GR1 and Panda demos (`dcvla data generate tabletop --help`, `dcvla benchmark info tabletop`).
# CPU scale: small backbone, 10 episodes per seen task at 128x128. Full scale: backbone.size=n1.5 with
# backbone.pretrained, train.* = TrainConfig defaults, data.benchmark.episodes: 100 (RoboCasa-DC's 100
# pairs per task), eval_seeds: 50, workers: as many as the machine has.
output_dir: outputs

backbone:
  type: gr00t_n15
  size: small
  tune_llm: true        # random init at CPU scale: train every part
  tune_visual: true
  attn_implementation: eager

data:
  benchmark:             # generated into outputs/datasets/tabletop_real_world_10ep_5eval_128px/
    type: tabletop          # the registered benchmark (dcvla benchmark info tabletop)
    split: real_world
    episodes: 10
    eval_seeds: 5
    image_size: 128
    workers: 2
  cameras: [observation.images.front, observation.images.side, observation.images.wrist]
  num_workers: 1

train:
  steps: 2000
  batch_size: 16
  lr: 3.0e-4
  warmup_steps: 100
  mixed_precision: auto  # bf16 where the CPU/GPU has it natively (AMX, AVX512-BF16), fp32 elsewhere
  log_every: 10
  checkpoint_every: 500
