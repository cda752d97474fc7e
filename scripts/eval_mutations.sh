#!/usr/bin/env bash
# The deliberate bugs of issue 14 (item 3), each made in a scratch worktree of HEAD, and which default tests
# fail on it. Prints one line per (bug, test): "bug | test | pytest's last line". Takes ~10 min on 2 cores.
#   bash scripts/eval_mutations.sh
set -uo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
py="$repo/.venv/bin/python"
scratch="$(mktemp -d)/dcvla"
git -C "$repo" worktree add -q --detach "$scratch" HEAD
trap 'git -C "$repo" worktree remove --force "$scratch"' EXIT
cd "$scratch"
contract=tests/evaluation/test_eval_contract.py
demos=tests/evaluation/test_evaluate.py::test_evaluation_demos_are_the_training_demos_sampled_the_same_way
oracle=tests/evaluation/test_oracle.py::test_expert_oracle_succeeds_through_the_whole_action_path
flow=tests/backbones/test_gr00t_training.py
identity=tests/evaluation/test_input_identity.py

mutate() {  # name file from to test...
  local name=$1 file=$2 from=$3 to=$4
  shift 4
  "$py" - "$file" "$from" "$to" <<'PY'
import sys
path, old, new = sys.argv[1:4]
text = open(path).read()
assert old in text, f"{path}: {old!r} not found (the code moved: update scripts/eval_mutations.sh)"
open(path, "w").write(text.replace(old, new, 1))
PY
  for test in "$@"; do
    result=$(ORACLE_TASKS=press_button,push_block,pick_coke "$py" -m pytest -q -x -p no:cacheprovider "$test" 2>&1 | tail -1)
    echo "$name | $test | $result"
  done
  git checkout -q -- "$file"
}

mutate camera_swap framework/evaluation/workers.py \
  'images = np.stack([obs["images"][c] for c in self.cameras])' \
  'images = np.stack([obs["images"][c] for c in (self.cameras[1], self.cameras[0], *self.cameras[2:])])' \
  "$contract" "$oracle"
mutate extra_executed_step framework/evaluation/rollout.py \
  'worker.send(("act", chunk[:n]))' 'worker.send(("act", chunk[: n + 1]))' "$contract" "$oracle"
mutate demo_frames_sampled_otherwise framework/evaluation/demos.py \
  'frames = self.processor.from_dataset(self.dataset, episode, self.camera)' \
  'frames = self.processor.from_dataset(self.dataset, episode, self.camera).flip(0)' "$demos" "$identity"
mutate demo_sets_swapped framework/benchmarks/tabletop/files.py \
  'EVAL_DEMOS = {"cross": (EVAL_GR1_SET, "gr1"), "same": (EVAL_PANDA_SET, "panda")}' \
  'EVAL_DEMOS = {"cross": (EVAL_PANDA_SET, "panda"), "same": (EVAL_GR1_SET, "gr1")}' "$demos"
mutate noise_seed_dropped framework/evaluation/rollout.py \
  'demo.episode, demo.episode_length, seed=episode.noise_seed' 'demo.episode, demo.episode_length' "$contract"
mutate flow_target_sign backbones/gr00t_n15/action_head.py \
  '        target = actions - noise' '        target = noise - actions' "$flow"
