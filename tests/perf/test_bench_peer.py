"""``dcvla bench peer``: the driver with fake workers (default run) and the real one (``parity`` marker).

The fake workers speak the JSON-line protocol and answer with fixed times; what is asserted (medians,
ratios, the order the requests ran in) follows from those times and from the interleaving rule written
out here, not from the driver's code.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

from framework.cli import main
from framework.core.errors import DcvlaError
from framework.perf.peer import PeerBenchConfig, run_peer_bench

FAKE_WORKER = r"""
import json, sys
side, log_path, times_path = sys.argv[1:4]
times = json.loads(open(times_path).read())[side]
calls = {"train": 0, "chunk": 0}
log = open(log_path, "a")
for line in sys.stdin:
    request = json.loads(line)
    if request["cmd"] == "quit":
        break
    if request["cmd"] == "setup":
        log.write(json.dumps({"side": side, "cmd": "setup", "input_ids": request.get("input_ids")}) + "\n")
        reply = {"ready": True, "side": side, "parameters": 1}
        if side == "dcvla":
            reply.update(dims={"fake": 1}, input_ids=[[5, 6, 7]], image_token_index=261)
    elif request["cmd"] == "time":
        figure = request["figure"]
        if times.get("fail") == figure:
            reply = {"error": "fake failure"}
        else:
            # the first call of each figure is the warm-up round's: a large time that must be dropped
            value = [100.0] * request["iters"] if calls[figure] == 0 else times[figure]
            calls[figure] += 1
            reply = {"times_s": value}
        log.write(json.dumps({"side": side, "cmd": "time", "figure": figure}) + "\n")
    log.flush()
    sys.stdout.write(json.dumps(reply) + "\n")
    sys.stdout.flush()
"""


def _fake_commands(tmp_path: Path, times: dict) -> tuple[dict[str, list[str]], Path]:
    script = tmp_path / "fake_worker.py"
    script.write_text(FAKE_WORKER)
    log = tmp_path / "calls.jsonl"
    times_file = tmp_path / "times.json"
    times_file.write_text(json.dumps(times))
    commands = {side: [sys.executable, str(script), side, str(log), str(times_file)] for side in times}
    return commands, log


def test_peer_driver_ratios_and_interleaving(tmp_path: Path) -> None:
    times = {
        "dcvla": {"train": [1.0, 3.0], "chunk": [0.3, 0.3]},
        "lerobot": {"train": [4.0, 4.0], "chunk": [0.2, 0.2]},
    }
    commands, log = _fake_commands(tmp_path, times)
    cfg = PeerBenchConfig(sizes=("small",), rounds=2, iters=2, warmup=1, threads=1)
    payload = run_peer_bench(cfg, tmp_path / "work", commands)

    figures = payload["sizes"]["small"]["figures"]
    # train: dcvla samples 1, 3, 1, 3 -> median 2; lerobot 4 -> 0.5x the time, 2x the speed
    assert figures["train"]["dcvla_median_s"] == 2.0 and figures["train"]["lerobot_median_s"] == 4.0
    assert figures["train"]["dcvla_over_lerobot"] == 0.5 and figures["train"]["speedup"] == 2.0
    assert figures["train"]["target_met"] is True
    # chunk: 0.3 vs 0.2 -> 1.5x the time, speedup 2/3: not met
    assert figures["chunk"]["dcvla_over_lerobot"] == pytest.approx(1.5)
    assert figures["chunk"]["speedup"] == pytest.approx(2 / 3)
    assert figures["chunk"]["target_met"] is False
    assert figures["train"]["dcvla_times_s"] == [1.0, 3.0, 1.0, 3.0]  # the warm-up's 100 s dropped

    calls = [json.loads(line) for line in log.read_text().splitlines()]
    # dcvla is set up first; lerobot gets dcvla's token ids
    assert [(c["side"], c["cmd"]) for c in calls[:2]] == [("dcvla", "setup"), ("lerobot", "setup")]
    assert calls[1]["input_ids"] == [[5, 6, 7]]
    assert payload["sizes"]["small"]["sequence_length"] == 3
    # per round: train on both sides, then chunk on both; dcvla first in rounds 0 and 2, lerobot in 1
    d, le = "dcvla", "lerobot"
    expected = []
    for first, second in [(d, le), (le, d), (d, le)]:
        expected += [(first, "train"), (second, "train"), (first, "chunk"), (second, "chunk")]
    assert [(c["side"], c["figure"]) for c in calls[2:]] == expected
    assert [(s["round"], s["side"]) for s in payload["sizes"]["small"]["schedule"][:4]] == [
        (0, le),
        (0, d),
        (0, le),
        (0, d),
    ]


def test_peer_driver_reports_the_failing_worker(tmp_path: Path) -> None:
    times = {"dcvla": {"train": [1.0], "chunk": [1.0]}, "lerobot": {"fail": "chunk"}}
    commands, _ = _fake_commands(tmp_path, times)
    cfg = PeerBenchConfig(sizes=("small",), rounds=1, iters=1, warmup=0, threads=1)
    with pytest.raises(DcvlaError, match="the lerobot peer worker failed on 'time': fake failure"):
        run_peer_bench(cfg, tmp_path / "work", commands)


def test_peer_without_parity_venv_names_the_variable_and_script(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("DCVLA_PARITY_VENV", str(tmp_path / "no-venv"))
    assert main(["bench", "peer", "--sizes", "tiny"]) == 2
    err = capsys.readouterr().err
    assert "DCVLA_PARITY_VENV" in err and "scripts/setup_parity_env.sh" in err
    assert str(tmp_path / "no-venv" / "bin" / "python") in err


@pytest.mark.parity
def test_peer_bench_real_one_round(tmp_path: Path) -> None:
    """The real bench at ``tiny``, one round: both workers build, time and report."""
    if not os.environ.get("DCVLA_PARITY_VENV"):
        pytest.skip("DCVLA_PARITY_VENV is not set (bash scripts/setup_parity_env.sh makes the venv)")
    out = tmp_path / "peer.json"
    argv = ["bench", "peer", "--sizes", "tiny", "--rounds", "1", "--iters", "1", "--warmup", "0"]
    assert main([*argv, "--threads", "1", "--work-dir", str(tmp_path), "--out", str(out)]) == 0
    payload = json.loads(out.read_text())
    tiny = payload["sizes"]["tiny"]
    assert tiny["lerobot"]["versions"]["lerobot"] == "0.4.4"
    assert tiny["dcvla"]["threads"] == tiny["lerobot"]["threads"] == 1
    for figure in ("train", "chunk"):
        r = tiny["figures"][figure]
        assert len(r["dcvla_times_s"]) == len(r["lerobot_times_s"]) == 1
        assert r["dcvla_over_lerobot"] == pytest.approx(r["dcvla_times_s"][0] / r["lerobot_times_s"][0])


def test_medium_preset_is_a_valid_backbone_size() -> None:
    """``medium`` (the peer bench's second size): 168 px / patch 14 = 12 x 12 patches, pixel-shuffled 2x2."""
    from backbones.gr00t_n15.config import Gr00tN15Config
    from backbones.gr00t_n15.dims import PRESETS

    dims = PRESETS["medium"]
    assert dims.num_patches == 144 and dims.tokens_per_image == 36
    assert dims.connector_in_dim == 4 * 384
    assert Gr00tN15Config(size="medium").size == "medium"
