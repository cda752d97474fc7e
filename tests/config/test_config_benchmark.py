"""``data.benchmark``: a registered benchmark places the data; the old ``data.tabletop`` key still loads;
errors name the key; validating a file leaves the process environment alone."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

from framework.config.loader import dump_config, load_experiment
from framework.core.errors import ConfigError
from tests.helpers import REPO

HEAD = "name: t\nbackbone: {type: gr00t_n15, size: tiny}\nmethod: {type: no_demo}\n"
SETTINGS = "split: category_balanced, episodes: 7, eval_seeds: 3, image_size: 64, demos: same"


def _load(tmp_path: Path, text: str, name: str = "exp.yaml"):
    path = tmp_path / name
    path.write_text(HEAD + text)
    return load_experiment(path)


def test_the_old_tabletop_key_is_the_tabletop_benchmark(tmp_path: Path, caplog) -> None:
    (new,) = _load(tmp_path, f"data:\n  benchmark: {{type: tabletop, {SETTINGS}}}\n", "new.yaml")
    with caplog.at_level(logging.WARNING, logger="framework.config.loader"):
        (old,) = _load(tmp_path, f"data:\n  tabletop: {{{SETTINGS}}}\n", "old.yaml")
    assert dump_config(old.config) == dump_config(new.config)
    root = "outputs/datasets/tabletop_category_balanced_7ep_3eval_64px"  # the name it always had
    assert (new.config.data.dataset, new.config.data.demo_dataset) == (f"{root}/robot", f"{root}/demos_panda")
    assert new.config.eval.demos == "same" and new.config.data.same_embodiment_demos
    notices = [r.getMessage() for r in caplog.records]
    assert len(notices) == 1 and "old.yaml: data.tabletop is read as data.benchmark" in notices[0]
    assert "tabletop:" not in dump_config(new.config) and "type: tabletop" in dump_config(new.config)


def test_an_old_style_override_on_a_new_file_overrides_the_benchmark(tmp_path: Path) -> None:
    path = tmp_path / "exp.yaml"
    path.write_text(HEAD + f"data:\n  benchmark: {{type: tabletop, {SETTINGS}}}\n")
    (run,) = load_experiment(path, overrides=["data.tabletop.episodes=9"])
    assert run.config.data.benchmark.episodes == 9 and run.config.data.benchmark.eval_seeds == 3


def test_benchmark_errors_name_the_key(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"data\.benchmark\.type: unknown benchmark 'tabletopp'.*tabletop"):
        _load(tmp_path, "data:\n  benchmark: {type: tabletopp}\n")
    with pytest.raises(ConfigError, match=r"data\.benchmark\.episodes"):
        _load(tmp_path, "data:\n  benchmark: {type: tabletop, episodes: many}\n")
    with pytest.raises(ConfigError, match=r"data\.tabletop: given beside a data\.benchmark of another type"):
        _load(tmp_path, "data:\n  benchmark: {type: robocasa_dc}\n  tabletop: {episodes: 2}\n")
    with pytest.raises(ConfigError, match=r"data\.benchmark.*unknown split 'kitchen'"):
        _load(tmp_path, "data:\n  benchmark: {type: robocasa_dc, split: kitchen}\n")


def test_robocasa_settings_place_their_datasets_so_split_and_demos_cross(tmp_path: Path) -> None:
    grid = (
        "grid:\n  split: {data.benchmark.split: [category_balanced, all_tasks]}\n"
        "  demos: {data.benchmark.demos: [same, cross]}\n"
    )
    runs = _load(tmp_path, "data:\n  benchmark: {type: robocasa_dc, root: /d}\n" + grid)
    paths = {
        r.name.split("/")[-1]: (r.config.data.dataset, r.config.data.demo_dataset, r.config.eval.demos)
        for r in runs
    }
    assert paths == {  # docs/robocasa.md's layout
        "split=category_balanced,demos=same": ("/d/category_balanced_same/panda", None, "same"),
        "split=category_balanced,demos=cross": (
            "/d/category_balanced_cross/panda",
            "/d/category_balanced_cross/gr1",
            "cross",
        ),
        "split=all_tasks,demos=same": ("/d/all_tasks_same/panda", None, "same"),
        "split=all_tasks,demos=cross": ("/d/all_tasks_cross/panda", "/d/all_tasks_cross/gr1", "cross"),
    }


def test_validating_a_tabletop_file_does_not_set_mujoco_gl() -> None:
    """The GL backend is picked where robosuite is imported, not when a file is validated."""
    code = (
        "import os; from framework.config.loader import load_experiment; "
        "load_experiment('experiments/quickstart.yaml'); "
        "import framework.benchmarks.tabletop.tasks, framework.benchmarks.tabletop.splits; "
        "from framework.core.registry import BENCHMARKS; BENCHMARKS.names(); "
        "print(os.environ.get('MUJOCO_GL'), os.environ.get('PYOPENGL_PLATFORM'))"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    assert out.stdout.split() == ["None", "None"]
