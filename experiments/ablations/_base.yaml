# Shared settings of the Table 4 ablation files (a partial base: files named _*.yaml are not runs).
# CPU scale: small backbone, synthetic tabletop data with paired humanoid (cross-embodiment) demos.
# Full scale (paper App. B): backbone.size=n1.5 with backbone.pretrained, train.* = TrainConfig defaults
# (50,000 steps, batch 128, lr 1e-4, 2,500 warmup), RoboCasa-DC data.
output_dir: outputs

backbone:
  type: gr00t_n15
  size: small
  tune_llm: true        # random init at CPU scale: train every part
  tune_visual: true
  attn_implementation: eager

data:
  dataset: outputs/datasets/synthetic_tabletop
  demo_dataset: outputs/datasets/synthetic_tabletop_gr1   # cross-embodiment demos (Table 4's setting)
  synthetic:
    num_tasks: 4
    episodes_per_task: 6
    min_length: 40
    max_length: 60
    image_size: 64
  num_workers: 1

train:
  steps: 300
  batch_size: 16
  lr: 3.0e-4
  warmup_steps: 30
  mixed_precision: auto  # bf16 where the CPU/GPU has it natively (AMX, AVX512-BF16), fp32 elsewhere
  log_every: 10
  checkpoint_every: 100
