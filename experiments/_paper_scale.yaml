# Shared settings of the paper-scale tabletop files (table1.yaml, table2_ablations.yaml,
# table3_all_tasks.yaml); a partial base (files named _*.yaml are not runs).
#
# PAPER SCALE, meant for GPU machines: GR00T N1.5-3B (official weights), the paper's App. B training recipe
# (the TrainConfig defaults: 50,000 steps, global batch 128, AdamW 1e-4, 2,500 warmup, cosine, bf16) on the
# tabletop benchmark at RoboCasa-DC's protocol sizes (100 paired episodes per seen task, 50 evaluation
# seeds per unseen task). One run is about a day on 8 GPUs; on a CPU use experiments/quickstart.yaml.
# The /models/... paths are local copies of the public checkpoints (nothing is downloaded at run time):
#   nvidia/GR00T-N1.5-3B, its Eagle tokenizer, facebook/vjepa2-vitl-fpc64-256,
#   google/siglip-so400m-patch14-224, LAPA's laq_openx.pt (latent-action-pretraining/LAPA-7B-openx), UniSkill's
#   idm.pth (HanjungKim/UniSkill) and depth-anything/Depth-Anything-V2-Small-hf (the ISD's depth model).
output_dir: outputs

backbone:
  type: gr00t_n15
  size: n1.5
  pretrained: /models/GR00T-N1.5-3B
  tokenizer: /models/eagle2hg-processor-groot-n1p5
  tune_llm: false          # N1.5 fine-tuning defaults (NVIDIA gr00t_finetune.py, lerobot): LLM and
  tune_visual: false       # vision tower (SigLIP + mlp1) frozen; projector and DiT trained
  tune_projector: true
  tune_diffusion_model: true

data:
  benchmark:
    type: tabletop          # the registered benchmark (dcvla benchmark info tabletop)
    episodes: 100          # RoboCasa-DC: 100 Panda/GR1 pairs per task
    eval_seeds: 50         # 50 evaluation seeds per unseen task, each with its paired demos
    image_size: 128
    workers: 16
  cameras: [observation.images.front, observation.images.side, observation.images.wrist]
  num_workers: 8

train:
  mixed_precision: bf16
  log_every: 50
  checkpoint_every: 5000

eval:
  executed_steps: 8        # of each H = 16 chunk
  workers: 16
  videos_per_task: 2
