"""tools/run_spread.py: whether study runs differ in truth or by held-out noise (the
criterion "every run >= 0.8 x the level's best", docs/MODEL.md, second protocol)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from support import load_tool, refusal, tool_path

TOOL = tool_path("run_spread")


def _tool():
    return load_tool("run_spread")


def test_criterion_holds_at_exactly_eight_tenths_of_the_best_and_not_below():
    tool = _tool()
    success = np.array([[0.5, 0.4, 0.45], [0.5, 0.39, 0.45], [0.0, 0.0, 0.0]])
    # 0.4 = 0.8 x 0.5 holds; 0.39 does not; runs that all fail are "all equal"
    assert tool.criterion_holds(success).tolist() == [True, False, True]


def test_criterion_probability_by_hand():
    tool = _tool()
    # run A succeeds on both episodes, run B on the first only
    outcomes = np.array([[1.0, 1.0], [1.0, 0.0]])
    # one episode drawn: column 0 holds (1 vs 1), column 1 fails (1 vs 0): P = 1/2
    assert tool.criterion_probability(outcomes, 1, 40000, seed=0) == pytest.approx(0.5, abs=0.01)
    # two drawn: only (0, 0) holds; (1, 1) gives B = 0, (0, 1) and (1, 0) give B = 0.5 < 0.8
    assert tool.criterion_probability(outcomes, 2, 40000, seed=1) == pytest.approx(0.25, abs=0.01)
    # identical runs pass every draw, a run that never succeeds beside one that does none
    same = np.array([[1.0, 0.0, 1.0]] * 3)
    assert tool.criterion_probability(same, 5, 500, seed=2) == 1.0
    apart = np.array([[1.0, 1.0], [0.0, 0.0]])
    assert tool.criterion_probability(apart, 3, 500, seed=3) == 0.0


def test_criterion_probability_is_seeded():
    tool = _tool()
    outcomes = np.random.Generator(np.random.PCG64(4)).integers(0, 2, size=(4, 30)).astype(float)
    a = tool.criterion_probability(outcomes, 20, 1000, seed=7)
    assert a == tool.criterion_probability(outcomes, 20, 1000, seed=7)
    assert 0.0 <= a <= 1.0


@pytest.mark.parametrize(
    "extra",
    [
        ["--noise-levels", "2"],
        ["--noise-levels", "a,b"],
        ["--episodes", "10"],
        ["--workers", "0"],
    ],
)
def test_bad_arguments_are_refused_in_one_line(tmp_path: Path, extra: list[str], capsys):
    argv = [str(tmp_path), "--out", str(tmp_path / "s"), *extra]
    lines = refusal(_tool(), argv, capsys)
    assert len(lines) == 1 and lines[0].startswith("run_spread: ")
    assert not (tmp_path / "s").exists()


@pytest.mark.slow
def test_a_folder_that_is_no_sweep_is_named(tmp_path: Path):
    (tmp_path / "sweep.json").write_text("{not json")
    out = subprocess.run(
        [sys.executable, str(TOOL), str(tmp_path), "--out", str(tmp_path / "s")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2 and str(tmp_path / "sweep.json") in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and not (tmp_path / "s").exists()


def test_the_ratio_of_a_level_where_every_run_failed_is_left_empty():
    tool = _tool()
    assert tool.min_over_best([0.0, 0.0]) == ""
    assert tool.min_over_best(np.array([0.3, 0.6])) == 0.5
