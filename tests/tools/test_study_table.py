"""tools/study_table.py: the RESULTS table printed from a sweep folder's own files."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
from support import load_tool, refusal, tool_path

TOOL = tool_path("study_table")


def _tool():
    return load_tool("study_table")


def _write_csv(path: Path, rows: list[dict[str, object]]) -> None:
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def _summary(policy: str, noise: float, success: float, median: float) -> dict[str, object]:
    return {
        "policy": policy,
        "noise": noise,
        "success_rate": success,
        "success_ci_low_runs": success - 0.02,
        "success_ci_high_runs": success + 0.03,
        "median_steps": median,
    }


def _folder(tmp_path: Path) -> Path:
    _write_csv(
        tmp_path / "summary.csv",
        [
            _summary("nn", 0.5, 0.75, 1600.0),
            _summary("strombom", 0.5, 0.70, 1700.5),
            _summary("cadsheep", 0.5, 0.80, 1650.0),
        ],
    )
    runs = [
        {"noise": 0.5, "run": 0, "heldout_success": 0.6, "below_best": 0, "start_network": 1},
        {"noise": 0.5, "run": 1, "heldout_success": 0.8, "below_best": 0, "start_network": 0},
        {"noise": 0.5, "run": 2, "heldout_success": 0.5, "below_best": 1, "start_network": 1},
    ]
    _write_csv(tmp_path / "runs.csv", runs)
    level = {
        "noise": 0.5,
        "nn_vs_strombom": {"z": -1.2, "p": 0.0123},
        "nn_vs_strombom_runs": {"diff": 0.05, "p": 0.5},
    }
    (tmp_path / "claims.json").write_text(json.dumps({"a_success": {"levels": [level]}}))
    invocations = [
        {"wall_seconds": 1000.4, "jobs_run": 200},
        {"wall_seconds": 500.0, "jobs_run": 42},
        {"wall_seconds": 6.0, "jobs_run": 0},
    ]
    (tmp_path / "sweep.json").write_text(json.dumps({"invocations": invocations}))
    return tmp_path


def test_a_row_carries_the_folders_numbers(tmp_path: Path):
    rows = _tool().table_rows(_folder(tmp_path))
    assert len(rows) == 3 and rows[0].startswith("| noise |")
    cells = [c.strip() for c in rows[2].strip("|").split("|")]
    assert cells == [
        "0.5",
        "75.0%",
        "73%–78%",
        "70%",
        "80%",
        "− p = 0.012 / + p = 0.5",
        "1600 (1700)",  # 1700.5 rounds half to even
        "50.0% / 80.0% (0.62)",
        "1",
        "2",
    ]


def test_the_wall_time_lists_the_invocations_that_ran_jobs(tmp_path: Path):
    line = _tool().wall_line(_folder(tmp_path))
    assert line == "wall time: 1000 s (200 jobs), 500 s (42 jobs)"


def test_a_missing_file_is_named_in_one_line(tmp_path: Path, capsys):
    folder = _folder(tmp_path)
    (folder / "claims.json").unlink()
    lines = refusal(_tool(), [str(folder)], capsys)
    assert len(lines) == 1 and "claims.json" in lines[0]


def test_a_level_without_its_baseline_is_refused(tmp_path: Path, capsys):
    folder = _folder(tmp_path)
    rows = list(csv.DictReader((folder / "summary.csv").open()))
    _write_csv(folder / "summary.csv", [r for r in rows if r["policy"] != "cadsheep"])
    lines = refusal(_tool(), [str(folder)], capsys)
    assert len(lines) == 1 and "noise 0.5" in lines[0]


def test_the_cost_line_sums_the_job_files_by_kind(tmp_path: Path):
    tool = _tool()
    folder = _folder(tmp_path)
    assert tool.cost_line(tool.read_jobs(folder)) is None  # a committed folder keeps none
    jobs = [
        ("ga", "a", {"kind": "ga"}, 30.0),
        ("ga", "b", {"kind": "ga"}, 10.0),
        ("eval", "c", {"kind": "eval", "policy": "strombom"}, 10.0),
        ("eval", "d", {"kind": "eval", "policy": "nn"}, 50.0),
    ]
    for sub, name, spec, seconds in jobs:
        (folder / "jobs" / sub).mkdir(parents=True, exist_ok=True)
        job = {"spec": spec, "result": {"seconds": seconds}}
        (folder / "jobs" / sub / f"{name}.json").write_text(json.dumps(job))
    assert tool.cost_line(tool.read_jobs(folder)) == (
        "job seconds (all workers): training 40 s (40 %), baselines' held-out 10 s (10 %), "
        "networks' held-out 50 s (50 %)"
    )


@pytest.mark.slow
def test_the_first_n_held_out_episodes_give_their_own_criterion(tmp_path: Path):
    tool = _tool()
    folder = _folder(tmp_path)
    (folder / "jobs" / "eval").mkdir(parents=True)
    # run 0 succeeds on episodes 0-3 of 4, run 1 on episodes 0-1: on the first two both
    # are at 100 %, on all four run 1 is at 0.5 x run 0
    for run, wins in ((0, 4), (1, 2)):
        episodes = [{"success": i < wins} for i in range(4)]
        spec = {"kind": "eval", "policy": "nn", "level": 0.5}
        job = {"spec": spec, "result": {"episodes": episodes, "seconds": 1.0}}
        (folder / "jobs" / "eval" / f"nn-noise-0.5-run-{run}.json").write_text(json.dumps(job))
    jobs = tool.read_jobs(folder)
    two, four = tool.prefix_lines(jobs, 2), tool.prefix_lines(jobs, 4)
    assert two[1] == "  noise 0.5: worst / best 1.00 / 1.00 (1.00), 0 of 2 runs below 0.8 x best"
    assert four[1] == "  noise 0.5: worst / best 0.50 / 1.00 (0.50), 1 of 2 runs below 0.8 x best"
    out = subprocess.run(
        [sys.executable, str(TOOL), str(folder), "--first", "5"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "fewer than --first 5" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_the_header_counts_the_folders_runs_and_names_its_kind_of_noise(tmp_path: Path):
    tool = _tool()
    folder = _folder(tmp_path)
    assert "| noise | NN pooled (3 runs) |" in tool.table_rows(folder)[0]  # runs.csv's 3
    rows = list(csv.DictReader((folder / "runs.csv").open()))
    _write_csv(folder / "runs.csv", rows[:2])
    meta = json.loads((folder / "sweep.json").read_text())
    meta["config"] = {"sweep": "perception", "runs": 2}
    (folder / "sweep.json").write_text(json.dumps(meta))
    head = tool.table_rows(folder)[0]
    assert head.startswith("| perception noise | NN pooled (2 runs) |"), head


def test_a_level_without_runs_is_refused(tmp_path: Path, capsys):
    folder = _folder(tmp_path)
    _write_csv(folder / "runs.csv", [{"noise": 0.9, "run": 0, "heldout_success": 0.5,
                                       "below_best": 0, "start_network": 0}])  # fmt: skip
    lines = refusal(_tool(), [str(folder)], capsys)
    assert len(lines) == 1 and "no run at noise 0.5" in lines[0]
