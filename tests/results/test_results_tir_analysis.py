"""`dcvla analyze tir`: Spearman's rho of TIR and per-task gain, against scipy, the paper, and bad CSVs."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from framework.cli import main
from framework.core.errors import InvalidInputError
from framework.results.tir_analysis import read_results_csv, tir_correlations

# A hand-made table with ties in TIR (t2, t3) and in the gains over "b" (t1, t4: +10; t2, t5: 0).
RATES = {
    "ours": [50.0, 40.0, 30.0, 60.0, 20.0, 10.0],
    "a": [20.0, 40.0, 25.0, 55.0, 30.0, 15.0],
    "b": [40.0, 40.0, 35.0, 50.0, 20.0, 0.0],
}
TIR = [0.5, 1.0, 1.0, 2.0, 4.0, 8.0]
TASKS = [f"t{i + 1}" for i in range(len(TIR))]

# The paper's Table 3 (per-task success, percent) and TIR: rho vs the per-task strongest baseline -0.63.
PAPER = """\
CloseDoubleDoor 83.3 51.9 85.2 72.2 6.403
CloseDrawer 98.1 100.0 94.4 94.4 4.736
CloseSingleDoor 94.4 96.3 94.4 92.6 8.801
CoffeePressButton 64.8 37.0 70.4 83.3 0.092
CoffeeServeMug 53.7 57.4 74.1 53.7 0.507
CoffeeSetupMug 25.9 18.5 27.8 24.1 0.708
OpenDoubleDoor 20.8 13.2 41.5 17.0 1.349
OpenDrawer 33.3 48.1 53.7 48.1 0.281
OpenSingleDoor 57.4 29.6 55.6 61.1 0.439
PnPCabToCounter 42.6 51.9 44.4 50.0 0.427
PnPCounterToCab 33.3 11.1 22.2 33.3 0.671
PnPCounterToMicrowave 20.4 14.8 22.2 18.5 0.452
PnPCounterToSink 37.0 14.8 31.5 38.9 0.153
PnPCounterToStove 30.2 7.5 32.1 26.4 0.366
PnPMicrowaveToCounter 27.8 9.3 51.9 33.3 0.275
PnPSinkToCounter 7.4 7.4 18.5 22.2 0.165
PnPStoveToCounter 40.7 18.5 51.9 48.1 0.165
TurnOffMicrowave 79.6 48.1 74.1 83.3 0.262
TurnOffSinkFaucet 75.9 72.2 75.9 85.2 0.116
TurnOffStove 37.0 42.6 46.3 50.0 0.049
TurnOnMicrowave 64.8 63.0 68.5 66.7 0.470
TurnOnSinkFaucet 20.4 37.0 31.5 46.3 0.189
TurnOnStove 60.4 66.0 54.7 79.2 0.067
TurnSinkSpout 87.0 94.4 88.9 87.0 0.336
"""
PAPER_METHODS = ("vid2robot", "uniskill", "vivla", "seetraceact")


def write_csv(path: Path, rates: dict[str, list[float]], tir: list[float], tasks: list[str]) -> Path:
    lines = ["task,method,success_rate,tir"]
    for method, values in rates.items():
        lines += [f"{task},{method},{value},{t}" for task, value, t in zip(tasks, values, tir, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_matches_scipy_with_ties(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_csv(tmp_path / "results.csv", RATES, TIR, TASKS)
    ours = np.array(RATES["ours"])
    expected = {}
    for method in ("a", "b"):
        r = stats.spearmanr(TIR, ours - np.array(RATES[method]), alternative="less")
        expected[method] = {"rho": r.statistic, "p": r.pvalue}
    strongest = np.maximum(RATES["a"], RATES["b"])
    r = stats.spearmanr(TIR, ours - strongest, alternative="less")
    expected["strongest"] = {"rho": r.statistic, "p": r.pvalue}

    assert main(["analyze", "tir", str(path), "--method", "ours", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert list(printed) == ["a", "b", "strongest"]
    assert all(set(v) == {"rho", "p"} for v in printed.values())
    for name, values in expected.items():
        assert printed[name]["rho"] == pytest.approx(values["rho"], abs=1e-12)
        assert printed[name]["p"] == pytest.approx(values["p"], abs=1e-12)

    assert main(["analyze", "tir", str(path), "--method", "ours"]) == 0
    text = capsys.readouterr().out
    assert "6 tasks" in text and re.search(r"^strongest\s+[+-]\d\.\d{3}\s+\d\.\d\de[+-]\d\d", text, re.M)


def test_float_noise_keeps_ties(tmp_path: Path) -> None:
    # 22.2 - 7.4 and 48.1 - 33.3 are both 14.8 but differ in floating point; they must stay tied
    rates = {"ours": [22.2, 48.1, 10.0], "base": [7.4, 33.3, 20.0]}
    assert 22.2 - 7.4 < 48.1 - 33.3
    path = write_csv(tmp_path / "r.csv", rates, [1.0, 2.0, 3.0], ["x", "y", "z"])
    rho = tir_correlations(read_results_csv(path), "ours")["base"].rho
    assert rho == pytest.approx(stats.spearmanr([1, 2, 3], [14.8, 14.8, -10.0]).statistic)
    assert rho != pytest.approx(stats.spearmanr([1, 2, 3], [22.2 - 7.4, 48.1 - 33.3, -10.0]).statistic)


def test_reproduces_the_paper(tmp_path: Path) -> None:
    rows = [line.split() for line in PAPER.splitlines()]
    tasks = [row[0] for row in rows]
    rates = {m: [float(row[1 + i]) for row in rows] for i, m in enumerate(PAPER_METHODS)}
    path = write_csv(tmp_path / "paper.csv", rates, [float(row[5]) for row in rows], tasks)
    c = tir_correlations(read_results_csv(path), "seetraceact")
    # §4.3 (rho to 0.01: the 1-decimal table ties some gains, e.g. -1.8 on two tasks, that the paper's
    # unrounded rates, or float noise, do not tie)
    for name, rho, p in [
        ("strongest", -0.63, 1e-3),
        ("vid2robot", -0.80, 1e-5),
        ("uniskill", -0.45, 0.05),
        ("vivla", -0.52, 0.01),
    ]:
        assert c[name].rho == pytest.approx(rho, abs=0.01) and c[name].p < p, name
    assert c["strongest"].tasks == 24


def test_constant_gain_is_null(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_csv(
        tmp_path / "r.csv", {"ours": [50, 40, 30], "b": [40, 30, 20]}, [1, 2, 3], ["x", "y", "z"]
    )
    assert main(["analyze", "tir", str(path), "--method", "ours", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {
        "b": {"rho": None, "p": None},
        "strongest": {"rho": None, "p": None},
    }


@pytest.mark.parametrize(
    ("text", "method", "message"),
    [
        ("task,method,success_rate\nx,a,1\n", "a", r"row 1 \(header\): missing column\(s\) tir"),
        (
            "task,method,success_rate,tir\nx,a,1,2\nx,b,abc,2\n",
            "a",
            r"row 3, column success_rate: expected a number",
        ),
        ("task,method,success_rate,tir\nx,a,1,\n", "a", r"row 2, column tir: expected a number"),
        ("task,method,success_rate,tir\nx,a,150,1\n", "a", r"row 2, column success_rate: .*0 to 100"),
        (
            "task,method,success_rate,tir\nx,a,1,2\nx,b,1,3\n",
            "a",
            r"row 3, column tir: task 'x' has TIR 3 here but 2 on row 2",
        ),
        (
            "task,method,success_rate,tir\nx,a,1,2\nx,a,5,2\n",
            "a",
            r"row 3: a second row for task 'x' and method 'a'",
        ),
        ("task,method,success_rate,tir\n,a,1,2\n", "a", r"row 2, column task: empty"),
        ("task,method,success_rate,tir\n", "a", r"no data rows"),
        (
            "task,method,success_rate,tir\nx,a,1,1\ny,a,1,2\nz,a,1,3\nx,b,1,1\ny,b,2,2\n",
            "a",
            r"column method: method 'b' has no row for task\(s\) z",
        ),
        (
            "task,method,success_rate,tir\nx,ours,1,1\ny,ours,1,2\nz,ours,1,3\nx,b,1,1\ny,b,2,2\nz,b,0,3\n",
            "our",
            r"column method: no rows for method 'our' \(did you mean 'ours'\?\); methods: ours, b",
        ),
        ("task,method,success_rate,tir\nx,a,1,1\ny,a,1,2\nz,a,1,3\n", "a", r"only method 'a'"),
        (
            "task,method,success_rate,tir\nx,a,1,1\ny,a,1,2\nx,b,1,1\ny,b,2,2\n",
            "a",
            r"2 task\(s\); .* at least 3",
        ),
    ],
)
def test_bad_csv(tmp_path: Path, text: str, method: str, message: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InvalidInputError, match=message) as info:
        tir_correlations(read_results_csv(path), method)
    assert str(info.value).startswith(str(path))


def test_cli_error_exit_code(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope.csv"
    assert main(["analyze", "tir", str(missing), "--method", "a"]) == 2
    assert f"error: {missing}: file not found" in capsys.readouterr().err
