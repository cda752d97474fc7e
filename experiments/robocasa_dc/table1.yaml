# Table 1 (the paper's tab:sim) on RoboCasa-DC: Vid2Robot, UniSkill, ViVLA, SeeTraceAct x 4 settings
# (category-balanced / precision-sensitive split x same- / cross-embodiment demos) = 16 runs.
# Each of the four settings has its own training dataset and demo dataset (the same-emb runs train on
# every seen-task trajectory, ~3000 per task, and use the Panda's own videos as demos; the cross-emb runs
# train on the 100 Panda episodes per task paired with GR-1 demos); the robocasa_dc benchmark places them
# from data.benchmark.split and .demos (<root>/<split>_<demos>/panda), so the two axes simply cross.
#
# PAPER SCALE, GPU only (see _base.yaml for data layout and the train -> serve -> client -> table steps):
#   dcvla run experiments/robocasa_dc/table1.yaml --dry-run           # the 16 runs
#   dcvla train experiments/robocasa_dc/table1.yaml --run <run>       # one run (or a SLURM array of them)
#   dcvla eval outputs/<run>                                          # prints the two commands below
#   dcvla serve outputs/<run> --port 8000 &
#   <robocasa venv>/bin/python scripts/robocasa_client.py --run-dir outputs/<run> \
#       --demos /data/robocasa_dc/eval/demos_<panda|gr1> --demo-kind <same|cross> \
#       --tasks <the split's 5 unseen tasks: dcvla benchmark info robocasa_dc> --episodes 50
#   dcvla table experiments/robocasa_dc/table1.yaml --format latex
name: robocasa_dc_table1
base: _base.yaml

grid:
  method:
    method:
      - type: vid2robot
        num_frames: 64
        text_encoder: /models/siglip-so400m-patch14-224
      - type: uniskill
        isd_size: full
        isd_pretrained: /models/UniSkill/UniSkill_final_weight/idm.pth   # the official ISD (HF HanjungKim/UniSkill)
        depth_pretrained: /models/Depth-Anything-V2-Small-hf   # its frozen depth model (idm.pth has none)
        skill_interval: 20
      - type: vivla
        encoder_size: vitl
        encoder_pretrained: /models/vjepa2-vitl-fpc64-256
        num_frames: 64
        laq_size: full
        laq_pretrained: /models/LAPA/laq_openx.pt              # the open-sourced LAPA LAQ (HF latent-action-pretraining/LAPA-7B-openx)
        lact_camera: observation.images.left_view
      - type: seetraceact
        encoder_size: vitl
        encoder_pretrained: /models/vjepa2-vitl-fpc64-256
        num_frames: 64
        trace_cameras: [left_view, right_view]
  split: {data.benchmark.split: [category_balanced, precision_sensitive]}
  demos: {data.benchmark.demos: [same, cross]}   # the benchmark places each setting's datasets

table:
  kind: main
  rows: method
  columns: [split, demos]
  ours: seetraceact
  title: Success rate on the five unseen tasks of each RoboCasa-DC split (50 seeds per task)
  labels:
    vid2robot: Vid2Robot
    uniskill: UniSkill
    vivla: ViVLA
    seetraceact: SeeTraceAct (Ours)
    category_balanced: Category-balanced split
    precision_sensitive: Precision-sensitive split
    same: Same-emb demo
    cross: Cross-emb demo
