"""The paper-scale experiment files fine-tune GR00T N1.5 with the official fine-tuning freezing flags."""

from __future__ import annotations

from pathlib import Path

import pytest

from framework.config.loader import load_experiment

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"
PAPER_SCALE = ["table1.yaml", "robocasa_dc/table1.yaml", "examples/no_demo_full_scale.yaml"]


@pytest.mark.parametrize("name", PAPER_SCALE)
def test_paper_scale_runs_freeze_the_llm_and_the_vision_tower(name):
    # NVIDIA Isaac-GR00T scripts/gr00t_finetune.py (N1.5): tune_llm=False, tune_visual=False,
    # tune_projector=True, tune_diffusion_model=True; lerobot's GrootConfig has the same defaults.
    for run in load_experiment(EXPERIMENTS / name):
        backbone = run.config.backbone
        assert backbone.size == "n1.5" and backbone.pretrained is not None, run.name
        flags = (
            backbone.tune_llm,
            backbone.tune_visual,
            backbone.tune_projector,
            backbone.tune_diffusion_model,
        )
        assert flags == (False, False, True, True), run.name
        assert backbone.tokenizer is not None and backbone.load_is_strict(), run.name
        assert not backbone.vl_padding_masked() and not backbone.padded_steps_masked(), run.name
