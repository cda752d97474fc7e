# Shared settings of the RoboCasa-DC files (table1.yaml, table2_ablations.yaml, table3_all_tasks.yaml);
# a partial base (files named _*.yaml are not runs).
#
# PAPER SCALE, GPU only: GR00T N1.5-3B, App. B recipe (TrainConfig defaults: 50,000 steps, global batch 128,
# AdamW 1e-4, 2,500 warmup, cosine, bf16). About a day per run on 8 GPUs. Data (docs/robocasa.md):
#   /data/robocasa_dc/<setting>/panda      GR00T LeRobot v2 (single_panda_gripper.<Task>, meta/modality.json)
#                                          of the setting's seen tasks (read directly, see framework/data/gr00t_v2.py)
#   /data/robocasa_dc/<setting>/gr1        cross-emb settings: the paired GR-1 demos + meta/pairing.json
# Evaluation is NOT `dcvla eval` (RoboCasa runs in its own venv; `dcvla eval RUN` prints the commands): per run,
#   dcvla train <file> --run <run>          # `dcvla run <file> --dry-run` lists the runs
#   dcvla serve outputs/<run> --port 8000
#   <robocasa venv>/bin/python scripts/robocasa_client.py --run-dir outputs/<run> --demos /data/robocasa_dc/eval/<demos>
#       --demo-kind same|cross --tasks <the split's unseen tasks> --port 8000
#   dcvla table <file>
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
    type: robocasa_dc      # the registered benchmark (dcvla benchmark info robocasa_dc)
    root: /data/robocasa_dc  # <root>/<split>_<demos>/panda (+ <split>_cross/gr1), <root>/eval/demos_<kind>
    split: category_balanced
    demos: same
  cameras: [observation.images.left_view, observation.images.right_view, observation.images.wrist_view]
  state_key: observation.state   # PandaOmron 16-d (modality.json slices it; the full vector is used)
  action_key: action             # 12-d: base motion 4, control mode 1, eef position 3, rotation 3, gripper 1
  num_workers: 8

train:
  mixed_precision: bf16
  log_every: 50
  checkpoint_every: 5000

eval:
  executed_steps: 8        # of each H = 16 chunk (scripts/robocasa_client.py --executed 8)
