# The paper's full-scale training recipe (App. B, Table 5) for the no-demonstration backbone, on a GPU
# cluster with the official GR00T N1.5-3B weights and a LeRobot v3.0 dataset on disk:
#
#   accelerate launch --num_processes 8 -m framework.cli train experiments/examples/no_demo_full_scale.yaml \
#       --set data.dataset=/data/my_robot_lerobot_v3 --set backbone.pretrained=/models/GR00T-N1.5-3B \
#       --set backbone.tokenizer=/models/eagle2hg-processor-groot-n1p5
#
# Every train value below is the TrainConfig default (the paper's); they are spelled out for reference.
name: no_demo_full_scale
output_dir: outputs

backbone:
  type: gr00t_n15
  size: n1.5
  pretrained: /models/GR00T-N1.5-3B          # local copy of nvidia/GR00T-N1.5-3B (config.json + safetensors)
  tokenizer: /models/eagle2hg-processor-groot-n1p5  # the Eagle tokenizer directory
  tune_llm: false          # N1.5 fine-tuning defaults (NVIDIA gr00t_finetune.py, lerobot): LLM and
  tune_visual: false       # vision tower (SigLIP + mlp1) frozen; projector and DiT trained
  tune_projector: true
  tune_diffusion_model: true

method:
  type: no_demo

data:
  dataset: /data/my_robot_lerobot_v3
  num_workers: 8

train:
  steps: 50000
  batch_size: 128          # global: 16 per GPU on 8 GPUs
  lr: 1.0e-4
  betas: [0.95, 0.999]
  eps: 1.0e-8
  weight_decay: 1.0e-5
  warmup_steps: 2500
  scheduler: cosine
  grad_clip: 1.0
  mixed_precision: bf16
  log_every: 50
  checkpoint_every: 5000
