"""Named batch keys: what a batch holds besides a method's own requests.

The data pipeline (training), the evaluator, the policy server and the MCAP exporter build batches with
these keys; methods read them. Shapes are per batch of ``B`` samples.
"""

from __future__ import annotations

IMAGES = "images"  # (B, V, 3, H, W) uint8 camera views, in data.cameras order
IMAGE_MASK = "image_mask"  # (B, V) bool, True for a real view
STATE = "state"  # (B, S) normalized robot state
ACTIONS = "actions"  # (B, H, A) normalized action chunk (training only)
ACTION_IS_PAD = "action_is_pad"  # (B, H) bool, True past the episode end (training only)
INSTRUCTION = "instruction"  # list of B language instructions
EMBODIMENT_ID = "embodiment_id"  # (B,) long, the action expert's embodiment slot
EPISODE_INDEX = "episode_index"  # (B,) long, the robot episode of each sample (training only)
FRAME_INDEX = "frame_index"  # (B,) long, the sample's step t in its episode (training only)

DEMO_FRAMES = "demo_frames"  # (B, T, 3, H, W) uint8 paired demo video (DemoVideo request)
DEMO_FEATURES = "demo_features"  # (B, N, C) cached frozen-encoder features of the demo, instead of frames
ROBOT_FRAMES = "robot_frames"  # (B, T, 3, H, W) uint8 the robot episode's own video (training only)
ROBOT_FEATURES = "robot_features"  # (B, N, C) its cached features, instead of frames (training only)
DEMO_PAIR = "demo_pair"  # (B, 2, 3, h, w) uint8 two demo frames mapped from t (DemoFramePair request)
# (B, Nv, D) demo video tokens computed once per episode at inference (Method.prepare_demo_features)
DEMO_VIDEO_TOKENS = "demo_video_tokens"
