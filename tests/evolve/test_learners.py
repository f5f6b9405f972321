"""The learner ladder (evolve.study.learners, evolve-learners): rows by hand, same seeds for
every learner, resume, workers, and the one-line errors."""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from evolve.cli.learners import main
from evolve.study.learners import (
    BOUND,
    LadderError,
    cell_jobs,
    cell_scenario,
    execute_cell,
    ladder_row,
    parse_learner,
)
from policies import get_policy
from shepherd2d.metrics import efficiency
from shepherd2d.runner import run_episodes
from shepherd2d.scenario import debie2021

SMALL = ["--noise-levels", "0.5", "--readings", "heading", "--episodes", "3", "--max-steps", "300"]


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("strombom", "NAME=POLICY"),
        ("=strombom", "NAME=POLICY"),
        ("a b=strombom", "letters"),
        ("ga=nn:{noise}@0", "[1, 100]"),
        ("ga=nn:{noise}@x", "[1, 100]"),
        ("ga=nn:{noise}@101", "[1, 100]"),
        ("ga=nn:{noise}@1e308", "[1, 100]"),
        ("ga=nn:{noise}@-1", "[1, 100]"),
        ("ga=nn:{level}", "{level}"),
        ("ga=nn:{noise}@3", "{run}"),
        ("ga=nn:{noise", "--learner"),
    ],
)
def test_a_bad_learner_is_one_line_naming_it(text: str, words: str) -> None:
    with pytest.raises(LadderError, match="--learner") as info:
        parse_learner(text)
    assert words in str(info.value) and "\n" not in str(info.value)


def test_learners_fill_their_cells_and_know_what_is_deployable() -> None:
    ga = parse_learner("ga=nn:runs/{reading}/noise-{noise}-run-{run}.pt@5")
    assert ga.runs == 5 and ga.deployable
    assert (
        ga.policy_name(noise=0.5, reading="heading", run=3) == "nn:runs/heading/noise-0.5-run-3.pt"
    )
    assert not parse_learner("oracle=lookahead:horizon=50,every=10").deployable
    assert not parse_learner(f"b={BOUND}").deployable
    assert not parse_learner("oracle=lookahead").deployable
    # a user's module whose name merely begins like the oracle's is a dog like any other
    assert parse_learner("mine=lookaheadlib.dogs:Mine").deployable


def test_a_row_by_hand() -> None:
    """Two runs; failures count at the budget in steps and efficiency."""
    runs = [
        {"success": [1, 0], "steps": [400, 1000], "bound_steps": [200, 300]},
        {"success": [1, 1], "steps": [500, 600], "bound_steps": [250, 300]},
    ]
    learner = parse_learner("x=nn:f-{run}.pt@2")
    row = ladder_row(learner, reading="heading", noise=0.5, results=runs, max_steps=1000)
    assert row["runs"] == 2 and row["episodes"] == 4
    assert row["success"] == pytest.approx(0.75)
    assert row["median_steps"] == statistics.median([400, 1000, 500, 600])
    assert row["efficiency"] == pytest.approx(statistics.median([0.5, 0.3, 0.5, 0.5]))
    for key in ("success", "median_steps", "efficiency"):
        assert row[f"{key}_lo"] <= row[key] <= row[f"{key}_hi"]
    # two runs: the bootstrap resamples whole runs, so its bounds are statistics of
    # one run repeated or of both
    assert {row["success_lo"], row["success_hi"]} <= {0.5, 0.75, 1.0}
    again = ladder_row(learner, reading="heading", noise=0.5, results=runs, max_steps=1000)
    assert again == row  # a fixed bootstrap seed


def test_the_bound_cell_is_the_bound_and_others_run_the_same_seeds() -> None:
    base = debie2021().replace(max_steps=300)
    seeds = [11, 12, 13]
    jobs = cell_jobs(
        [parse_learner("s=strombom"), parse_learner("b=bound")],
        base=base,
        noises=[0.5],
        readings=["heading"],
        seeds=seeds,
    )
    strombom, bound = (execute_cell(j) for j in jobs)
    assert bound["steps"] == bound["bound_steps"] == strombom["bound_steps"]
    scenario = cell_scenario(base, noise=0.5, reading="heading")
    assert scenario.actuation_noise == 0.5 and scenario.model.noise_model == "heading"
    metrics, _ = run_episodes(scenario, get_policy("strombom"), seeds)
    assert strombom["steps"] == [m.steps for m in metrics]
    assert strombom["success"] == [int(m.success) for m in metrics]
    row = ladder_row(
        parse_learner("s=strombom"), reading="heading", noise=0.5, results=[strombom], max_steps=300
    )
    assert row["efficiency"] == pytest.approx(efficiency(metrics, 300))


def _csv(out: Path) -> bytes:
    return (out / "learners.csv").read_bytes()


@pytest.mark.slow
def test_the_command_writes_resumes_and_refuses(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "ladder"
    args = ["--out", str(out), "--learner", "s=strombom", "--learner", "b=bound", "--no-figure"]
    assert main([*args, *SMALL, "--workers", "1"]) == 0
    first = _csv(out)
    lines = first.decode().splitlines()
    assert lines[0].startswith("learner,reading,noise,runs,episodes,success")
    assert [line.split(",")[0] for line in lines[1:]] == ["s", "b"]
    progress = [line for line in capsys.readouterr().out.splitlines() if " done" in line]
    assert progress and not any("(0.0 s)" in line for line in progress)  # cells keep no time
    # a folder holding a ladder: neither --resume nor --overwrite is an error, nothing touched
    assert main([*args, *SMALL]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--resume" in err and "--overwrite" in err
    assert _csv(out) == first
    # resumed: no cell runs again, the same bytes; two workers give the same bytes
    assert main([*args, *SMALL, "--resume"]) == 0
    assert "(0 cells run, 2 resumed)" in capsys.readouterr().out
    assert _csv(out) == first
    assert main([*args, *SMALL, "--overwrite", "--workers", "2"]) == 0
    assert _csv(out) == first
    # a resume with other settings is refused naming the stored cell
    other = [a if a != "300" else "400" for a in SMALL]
    capsys.readouterr()
    assert main([*args, *other, "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "other settings" in err
    assert _csv(out) == first


@pytest.mark.slow
@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--readings", "sideways"], "--readings"),
        (["--readings", "heading,heading"], "--readings"),
        (["--noise-levels", "2"], "--noise-levels"),
        (["--noise", "0.5"], "--noise"),
        (["--learner", "a=strombom", "--learner", "a=cadsheep"], "twice"),
        (["--learner", "a=nn:/nonexistent/{noise}.pt"], "nonexistent"),
        (["--resume", "--overwrite"], "choose one"),
        (["--workers", "100000"], "--workers"),
    ],
)
def test_bad_options_are_one_line_and_write_nothing(
    tmp_path: Path, extra: list[str], words: str
) -> None:
    out = tmp_path / "ladder"
    proc = subprocess.run(
        [sys.executable, "-m", "evolve.learners", "--out", str(out), *SMALL, *extra],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and words in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()


def test_bootstrap_over_one_run_resamples_episodes() -> None:
    run = {"success": [1, 0, 1, 1], "steps": [10, 20, 30, 40], "bound_steps": [5, 5, 5, 5]}
    row = ladder_row(parse_learner("x=strombom"), reading="d", noise=0, results=[run], max_steps=50)
    assert row["median_steps"] == float(np.median([10, 50, 30, 40]))  # the failure at 50
    assert row["success_lo"] < row["success"] == 0.75 <= row["success_hi"]
    assert row["median_steps_lo"] < row["median_steps"] < row["median_steps_hi"]


@pytest.mark.slow
def test_a_sweeps_networks_are_a_rung_with_its_own_held_out_episodes(tmp_path: Path) -> None:
    """``sweep:DIR``: each run's network; where the sweep evaluated it on the cell's very
    scenario and seeds its episodes are taken, and running them again gives the same."""
    import csv

    from evolve.cli.sweep import main as sweep_main

    sweep = tmp_path / "sweep"
    assert (
        sweep_main(
            [
                "--quick",
                "--noise-levels",
                "0.6",
                "--workers",
                "1",
                "--out",
                str(sweep),
                "--no-figures",
            ]
        )
        == 0
    )
    runs = list(csv.DictReader((sweep / "runs.csv").open()))
    taken, rerun = tmp_path / "taken", tmp_path / "rerun"
    common = [
        "--learner",
        f"ga=sweep:{sweep}@2",
        "--noise-levels",
        "0.6",
        "--readings",
        "displacement",
        "--max-steps",
        "1500",
        "--no-figure",
        "--workers",
        "1",
    ]
    assert main(["--out", str(taken), "--episodes", "8", *common]) == 0  # the sweep's 8 seeds
    row = next(csv.DictReader((taken / "learners.csv").open()))
    assert float(row["success"]) == pytest.approx(
        np.mean([float(r["heldout_success"]) for r in runs])
    )
    assert main(["--out", str(rerun), "--episodes", "5", *common]) == 0  # other seeds: run
    for run in range(2):
        stored = json.loads(
            (taken / "jobs" / "ga" / f"displacement-noise-0.6-run-{run}.json").read_text()
        )
        again = json.loads(
            (rerun / "jobs" / "ga" / f"displacement-noise-0.6-run-{run}.json").read_text()
        )
        for key in ("success", "steps", "bound_steps"):
            assert again["result"][key] == stored["result"][key][:5]


def test_a_missing_sweep_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ladder"
    assert main(["--out", str(out), "--learner", f"ga=sweep:{tmp_path}/none@2", *SMALL]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "none/jobs/ga/noise-0.5-run-0.json" in err
    assert not out.exists()
