"""Values the schema derives: tabletop dataset paths, eval demos, data-dependent method defaults."""

from __future__ import annotations

import pytest

from framework.config.loader import load_experiment
from framework.core.errors import ConfigError

BASE = """\
name: t
backbone: {type: gr00t_n15, size: tiny}
method: {type: vid2robot}
data:
  tabletop: {split: category_balanced, episodes: 7, eval_seeds: 3, image_size: 64, demos: %s}
"""


def _load(tmp_path, text):
    path = tmp_path / "exp.yaml"
    path.write_text(text)
    return load_experiment(path)


def test_tabletop_paths_and_demo_setting_follow_the_generation_settings(tmp_path) -> None:
    (cross,) = _load(tmp_path, BASE % "cross")
    data = cross.config.data
    root = "outputs/datasets/tabletop_category_balanced_7ep_3eval_64px"
    assert (data.dataset, data.demo_dataset) == (f"{root}/robot", f"{root}/demos_gr1")
    assert cross.config.eval.demos == "cross" and cross.config.method.vvcl is True
    (same,) = _load(tmp_path, BASE % "same")
    assert same.config.data.demo_dataset == f"{root}/demos_panda"
    assert same.config.eval.demos == "same" and same.config.method.vvcl is False  # App. B: no VVCL
    # explicit values win
    (explicit,) = _load(tmp_path, BASE % "same" + "eval: {demos: cross}\n" + "output_dir: elsewhere\n")
    assert explicit.config.eval.demos == "cross"
    assert explicit.config.data.dataset.startswith("elsewhere/datasets/tabletop_category_balanced")
    text = (BASE % "same").replace("method: {type: vid2robot}", "method: {type: vid2robot, vvcl: true}")
    assert _load(tmp_path, text)[0].config.method.vvcl is True


def test_dataset_is_required_without_a_generator(tmp_path) -> None:
    text = "name: t\nbackbone: {type: gr00t_n15, size: tiny}\nmethod: {type: no_demo}\ndata: {}\n"
    with pytest.raises(ConfigError, match="dataset"):
        _load(tmp_path, text)
