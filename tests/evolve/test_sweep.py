"""``python -m evolve.sweep``: the quick sweep end to end, resume, retries, statistics, plots."""

from __future__ import annotations

import csv
import itertools
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from evolve.cli.sweep import QUICK, main, parse_levels
from evolve.core.backends import InProcess
from evolve.core.config import ConfigError, SweepConfig, run_seed
from evolve.core.problem import HELDOUT_BASE, TRAIN_SEED_LIMIT, episode_seeds
from evolve.study.figures import FIGURES, all_figures
from evolve.study.jobs import Job, JobStats, JobStore, JobStoreError, run_jobs
from evolve.study.stats import (
    bootstrap_ci,
    cluster_bootstrap_ci,
    compare_run_means,
    compare_runs,
    mann_whitney_u,
    rankdata,
    spearman,
    spearman_p,
)
from evolve.study.summary import claims, plateau_generation, summarise_rows
from evolve.study.sweep import RESULT_COLUMNS
from policies.policy_file import load_policy, read_policy_file, trained_dir
from shepherd2d.cli.common import UsageError
from shepherd2d.scenario import debie2021

SUMMARY_COLUMNS = {
    "policy",
    "noise",
    "episodes",
    "success_rate",
    "success_ci_low",
    "success_ci_high",
    "success_ci_low_runs",
    "success_ci_high_runs",
    "mean_steps",
    "sd_steps",
    "steps_ci_low",
    "steps_ci_high",
    "steps_ci_low_runs",
    "steps_ci_high_runs",
    "median_steps_success",
    "drive_frequency",
    "collect_frequency",
    "rest_frequency",
}


def _read(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


# ---------------------------------------------------------------------- end to end


@pytest.fixture(scope="module")
def quick(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sweep") / "quick"
    assert main(["--quick", "--workers", "2", "--out", str(out)]) == 0
    return out


@pytest.mark.slow
def test_quick_sweep_writes_every_output(quick: Path):
    for name in ("results.csv", "summary.csv", "convergence.csv", "claims.json", "sweep.json"):
        assert (quick / name).stat().st_size > 0, name
    for name in FIGURES:
        data = (quick / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, name
    rows = _read(quick / "results.csv")
    assert list(rows[0].keys())[: len(RESULT_COLUMNS)] == list(RESULT_COLUMNS)
    meta = json.loads((quick / "sweep.json").read_text())
    levels, runs = meta["config"]["levels"], meta["config"]["runs"]
    k = meta["config"]["eval_episodes"]
    assert len(levels) == 2 and runs == 2
    # every policy (and every run of the networks) on the same held-out seeds at every level
    expected = [str(HELDOUT_BASE + i) for i in range(k)]
    groups: dict[tuple[str, str, str], list[str]] = {}
    for r in rows:
        groups.setdefault((r["policy"], r["noise"], r["run"]), []).append(r["seed"])
    assert len(groups) == len(levels) * (2 + runs)
    assert all(seeds == expected for seeds in groups.values())
    # held-out seeds are disjoint from every training seed
    for seeds in meta["run_seeds"].values():
        for s in seeds:
            for g in range(1, meta["config"]["generations"] + 1):
                assert max(episode_seeds(s, g, meta["config"]["episodes_per_eval"])) < HELDOUT_BASE
    summary = _read(quick / "summary.csv")
    assert set(summary[0]) >= SUMMARY_COLUMNS
    assert {(r["policy"]) for r in summary} == {"nn", "strombom", "cadsheep"}
    assert len(summary) == 3 * len(levels)
    for r in summary:
        freq = sum(float(r[f"{b}_frequency"]) for b in ("drive", "collect", "rest"))
        assert freq == pytest.approx(1.0)
    conv = _read(quick / "convergence.csv")
    assert len(conv) == len(levels) * runs * meta["config"]["generations"]
    data = json.loads((quick / "claims.json").read_text())
    assert set(data) == {
        "a_success",
        "b_steps_vs_strombom",
        "c_steps_vs_cadsheep",
        "d_rest_frequency",
        "e_plateau",
    }
    # the run-level tests sit beside the episode-level ones
    for lv in data["b_steps_vs_strombom"]["levels"] + data["c_steps_vs_cadsheep"]["levels"]:
        assert set(lv["test"]) == {"U", "z", "p", "n1", "n2"}
        assert lv["test_runs"]["runs"] == runs and lv["test_runs"]["units_b"] == k
    for lv in data["a_success"]["levels"]:
        assert lv["nn_vs_strombom_runs"]["runs"] == runs
    assert data["d_rest_frequency"]["lowest_vs_highest"]["test_runs"]["runs_low"] == runs
    for r in summary:
        assert float(r["success_ci_low_runs"]) <= float(r["success_rate"])
        assert float(r["success_rate"]) <= float(r["success_ci_high_runs"])
    for lv in levels:
        p = quick / "best" / f"noise-{lv:.1f}.pt"
        params, m = read_policy_file(p)
        assert m["sweep"]["level"] == lv and m["noise"]["actuation"] == lv
        assert load_policy(p).params.shape == (1, params.size)


@pytest.mark.slow
def test_resume_reruns_only_the_missing_job(quick: Path, tmp_path: Path, capsys):
    out = tmp_path / "copy"
    import shutil

    shutil.copytree(quick, out)
    (out / "jobs" / "ga" / "noise-0.6-run-1.json").unlink()
    capsys.readouterr()
    assert main(["--quick", "--workers", "1", "--out", str(out), "--resume"]) == 0
    log = capsys.readouterr().out
    done = [line for line in log.splitlines() if line.strip().endswith("s)") and "done (" in line]
    assert len(done) == 1 and "ga/noise-0.6-run-1 done" in done[0]
    assert "1 jobs run, 11 skipped" in log
    # the rerun (in-process) reproduces the pool's results exactly
    assert (out / "results.csv").read_text() == (quick / "results.csv").read_text()
    assert (out / "convergence.csv").read_text() == (quick / "convergence.csv").read_text()
    invocations = json.loads((out / "sweep.json").read_text())["invocations"]
    assert [i["jobs_run"] for i in invocations] == [12, 1]


@pytest.mark.slow
def test_sweep_json_records_the_study_not_the_last_resume(
    quick: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
):
    """A resume that runs no job leaves the study's wall time, command and commit as the
    run that did the work recorded them; its own call is appended, with paths relative
    to the folder and the commit of the code (or None outside a git checkout)."""
    import shutil

    out = tmp_path / "moved" / "quick"
    shutil.copytree(quick, out)
    first = json.loads((out / "sweep.json").read_text())
    argv = ["--quick", "--workers", "1", "--out", str(out), "--resume"]
    monkeypatch.setattr("sys.argv", ["evolve.sweep", *argv])
    assert main(argv) == 0
    capsys.readouterr()
    meta = json.loads((out / "sweep.json").read_text())
    work, resume = meta["invocations"]
    assert work == first["invocations"][0] and resume["jobs_run"] == 0
    assert meta["wall_seconds"] == work["wall_seconds"] == first["wall_seconds"]
    assert meta["command"] == work["command"] and meta["commit"] == work.get("commit")
    assert resume["command"] == "python -m evolve.sweep --quick --workers 1 --out . --resume"
    assert resume["commit"] is None or len(resume["commit"]) == 40
    assert resume["started"] <= resume["finished"]


def test_study_record_sums_the_invocations_that_ran_jobs():
    from evolve.study.sweep import study_record

    def call(seconds: float, jobs: int, command: str) -> dict:
        return {"wall_seconds": seconds, "jobs_run": jobs, "command": command, "commit": None}

    # interrupted, resumed to the end, then resumed once more to install the policies
    calls = [call(50.0, 5, "a"), call(60.25, 7, "b"), call(1.5, 0, "c")]
    record = study_record(calls)
    assert record["wall_seconds"] == 110.2 and record["command"] == "a"
    assert record["invocations"] == calls
    # a folder whose jobs were all there already: the one call is the record
    assert study_record([call(2.0, 0, "d")])["wall_seconds"] == 2.0


def test_a_recorded_command_names_paths_from_the_output_folder(tmp_path: Path, monkeypatch):
    from evolve.study.sweep import recorded_command

    monkeypatch.chdir(tmp_path)
    (tmp_path / "maps").mkdir()
    out = tmp_path / "results" / "studies" / "x"
    argv = ["--quick", "--out", str(out), "--install-policies", "policies/trained"]
    assert recorded_command([*argv, "--scenario", "wall_gap"], out) == (
        "python -m evolve.sweep --quick --out . --install-policies ../../../policies/trained "
        "--scenario wall_gap"
    )
    assert recorded_command(["--scenario=maps/my map.toml", "--out=results"], out) == (
        "python -m evolve.sweep '--scenario=../../../maps/my map.toml' --out=../.."
    )


@pytest.mark.slow
def test_run_spread_reruns_every_run_on_fresh_seeds(quick: Path, tmp_path: Path):
    """tools/run_spread.py on the quick sweep: its held-out columns are the sweep's own,
    and its fresh success is the run's network on the fresh seeds, run here by hand."""
    from support import load_tool

    from evolve.study.learners import sweep_network
    from shepherd2d.runner import run_episodes

    tool = load_tool("run_spread")
    meta = json.loads((quick / "sweep.json").read_text())
    levels = meta["config"]["levels"]
    out = tmp_path / "spread"
    argv = [str(quick), "--noise-levels", ",".join(str(v) for v in levels)]
    argv += ["--episodes", "50", "--draws", "200", "--out", str(out), "--workers", "2"]
    assert tool.main(argv) == 0
    spread = _read(out / "spread.csv")
    runs = _read(quick / "runs.csv")
    assert len(spread) == len(runs) == len(levels) * meta["config"]["runs"]
    for mine, theirs in zip(spread, runs, strict=True):
        assert float(mine["noise"]) == float(theirs["noise"]) and mine["run"] == theirs["run"]
        assert float(mine["heldout_success"]) == pytest.approx(float(theirs["heldout_success"]))
        assert mine["heldout_below_best"] == theirs["below_best"]
    # run 0 at noise 0 is the quick sweep's one run that herds at all (its held-out 50 %)
    level = float(levels[0])
    scenario = debie2021().replace(actuation_noise=level, max_steps=QUICK["max_steps"])
    seeds = list(range(tool.SPREAD_BASE, tool.SPREAD_BASE + 50))
    metrics, _ = run_episodes(scenario, sweep_network(quick, level, 0), seeds)
    by_hand = sum(m.success for m in metrics) / 50
    row = next(r for r in spread if float(r["noise"]) == level and r["run"] == "0")
    assert by_hand > 0 and float(row["fresh_success"]) == pytest.approx(by_hand, abs=1e-4)
    criterion = _read(out / "criterion.csv")
    assert len(criterion) == len(levels)
    for r in criterion:
        assert all(0.0 <= float(r[f"p_criterion_n{n}"]) <= 1.0 for n in tool.SIZES)
        # a level where every run failed has no ratio (and does not stop the tool)
        failed = all(float(m["fresh_success"]) == 0 for m in spread if m["noise"] == r["noise"])
        assert (r["fresh_min_over_best"] == "") == failed
    assert "tools/run_spread.py" in json.loads((out / "spread.json").read_text())["command"]


@pytest.mark.slow
def test_an_old_sweep_folder_resumes_with_the_bound_filled_in(quick: Path, tmp_path: Path, capsys):
    """Evaluation jobs filed before ``bound_steps`` existed: the resumed sweep recomputes it
    from each start, so its CSVs are the fresh sweep's, byte for byte."""
    import shutil

    from shepherd2d.runner import start_bound_steps

    rows = _read(quick / "results.csv")
    assert list(rows[0])[-2:] == ["fitness", "bound_steps"]
    meta = json.loads((quick / "sweep.json").read_text())
    seeds = [HELDOUT_BASE + i for i in range(meta["config"]["eval_episodes"])]
    mine = [r for r in rows if r["policy"] == "strombom" and r["noise"] == rows[0]["noise"]]
    level = float(rows[0]["noise"])
    scenario = debie2021().replace(actuation_noise=level)
    assert [int(r["bound_steps"]) for r in mine] == start_bound_steps(scenario, seeds)
    assert list(_read(quick / "summary.csv")[0])[-2:] == ["median_bound_steps", "efficiency"]
    runs = _read(quick / "runs.csv")
    assert list(runs[0])[-3:] == ["heldout_efficiency", "start_network", "below_best"]
    for run in runs:  # below 0.8 x the best run of its level, by hand
        best = max(float(r["heldout_success"]) for r in runs if r["noise"] == run["noise"])
        assert run["below_best"] == str(int(float(run["heldout_success"]) < 0.8 * best))
        assert run["start_network"] == "0"  # a random start has no seeded network
    out = tmp_path / "old"
    shutil.copytree(quick, out)
    for path in (out / "jobs" / "eval").glob("*.json"):
        job = json.loads(path.read_text())
        for ep in job["result"]["episodes"]:
            del ep["bound_steps"]
        path.write_text(json.dumps(job))
    capsys.readouterr()
    assert main(["--quick", "--workers", "1", "--out", str(out), "--resume"]) == 0
    assert "0 jobs run" in capsys.readouterr().out
    for name in ("results.csv", "summary.csv", "runs.csv"):
        assert (out / name).read_text() == (quick / name).read_text(), name


def test_existing_jobs_need_resume_or_overwrite(tmp_path: Path, capsys):
    (tmp_path / "jobs" / "ga").mkdir(parents=True)
    (tmp_path / "jobs" / "ga" / "x.json").write_text("{}")
    assert main(["--quick", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--resume" in err


# ---------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "argv",
    [
        ["--noise-levels", "0:1"],
        ["--noise-levels", "a:b:c"],
        ["--noise-levels", "0:1:0"],
        ["--noise-levels", "0:1.5:0.5"],
        ["--noise-levels", "-0.1,0.5"],
        ["--perception-levels", "0:2:1"],
        ["--runs", "0"],
        ["--runs", "x"],
        ["--eval-episodes", "0"],
        ["--noise", "0.5"],
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, tmp_path: Path, capsys):
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.strip()
    assert not (tmp_path / "o").exists()


def test_parse_levels():
    assert parse_levels("0:1:0.1") == [round(0.1 * i, 1) for i in range(11)]
    assert parse_levels("0:1:0.25") == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert parse_levels("0.3,0.9") == [0.3, 0.9]
    with pytest.raises(UsageError):
        parse_levels("1:0:0.1")


def test_run_seeds_distinct_and_training_below_heldout():
    seeds = {run_seed(0, round(0.1 * i, 1), r) for i in range(11) for r in range(10)}
    assert len(seeds) == 110
    assert HELDOUT_BASE == TRAIN_SEED_LIMIT


# ---------------------------------------------------------------------- job retries

_CALLS: dict[str, int] = {}


def _flaky(job: Job) -> tuple[str, object]:
    _CALLS[job.name] = _CALLS.get(job.name, 0) + 1
    if job.name == "bad" or (job.name == "flaky" and _CALLS[job.name] == 1):
        return ("error", f"RuntimeError: boom {_CALLS[job.name]}")
    return ("ok", {"value": job.name, "seconds": 0.0})


def test_a_failed_job_is_retried_once_then_reported(tmp_path: Path):
    _CALLS.clear()
    store = JobStore(tmp_path)
    jobs = [Job("eval", n, {"n": n}) for n in ("good", "flaky", "bad")]
    stats = JobStats()
    lines: list[str] = []
    res = run_jobs(jobs, InProcess(), store, resume=False, stats=stats, log=lines.append, fn=_flaky)
    assert set(res) == {"eval/good", "eval/flaky"}
    assert stats.retried == ["eval/flaky", "eval/bad"]
    assert stats.failed == ["eval/bad"]
    assert _CALLS == {"good": 1, "flaky": 2, "bad": 2}
    assert any("bad failed twice" in line for line in lines)
    # finished jobs are stored; a resume runs only the failed one
    stats2 = JobStats()
    run_jobs(jobs, InProcess(), store, resume=True, stats=stats2, log=lines.append, fn=_flaky)
    assert sorted(stats2.skipped) == ["eval/flaky", "eval/good"]
    assert _CALLS["bad"] == 4 and _CALLS["good"] == 1


def test_resume_refuses_a_job_made_with_other_settings(tmp_path: Path):
    store = JobStore(tmp_path)
    store.save(Job("ga", "a", {"x": 1}), {"r": 1})
    assert store.load(Job("ga", "a", {"x": 1})) == {"r": 1}
    with pytest.raises(JobStoreError):
        store.load(Job("ga", "a", {"x": 2}))


# ---------------------------------------------------------------------- statistics


def test_mann_whitney_hand_computed():
    # x = 1, 2, 3; y = 2, 4, 5, 6.  Pooled ranks: 1 -> 1, 2 -> 2.5 (twice), 3 -> 4, 4 -> 5,
    # 5 -> 6, 6 -> 7; R1 = 7.5, U1 = 7.5 - 3*4/2 = 1.5 (pairs x > y: 3 > 2, plus half of 2 = 2).
    # mu = 6; one tie pair: sum(t^3 - t) = 6; var = 12/12 * (8 - 6/42) = 55/7;
    # z = (1.5 - 6 + 0.5) / sqrt(55/7) = -1.42700...; p = erfc(|z|/sqrt 2) = 0.15356...
    t = mann_whitney_u([1, 2, 3], [2, 4, 5, 6])
    assert t.u1 == 1.5 and t.u2 == 10.5 and (t.n1, t.n2) == (3, 4)
    assert t.effect == pytest.approx(1.5 / 12)
    assert t.z == pytest.approx(-4.0 / math.sqrt(55 / 7))
    assert t.z == pytest.approx(-1.427, abs=1e-3)
    assert t.p == pytest.approx(math.erfc(4.0 / math.sqrt(55 / 7) / math.sqrt(2)))
    assert t.p == pytest.approx(0.1536, abs=1e-3)
    # without continuity correction: z = -4.5 / sqrt(55/7), and p follows z
    t0 = mann_whitney_u([1, 2, 3], [2, 4, 5, 6], continuity=False)
    assert t0.z == pytest.approx(-4.5 / math.sqrt(55 / 7))
    assert t0.p == pytest.approx(math.erfc(4.5 / math.sqrt(55 / 7) / math.sqrt(2)))
    # symmetric, and all-equal samples give p = 1
    assert mann_whitney_u([2, 4, 5, 6], [1, 2, 3]).z == pytest.approx(-t.z)
    assert mann_whitney_u([2, 4, 5, 6], [1, 2, 3]).p == pytest.approx(t.p)
    assert mann_whitney_u([1, 1], [1, 1, 1]).p == 1.0
    # U1 = mu exactly (1, 4 against 2, 3: U1 = 2 = 2*2/2): the correction stops at mu
    t = mann_whitney_u([1, 4], [2, 3])
    assert (t.u1, t.z, t.p) == (2.0, 0.0, 1.0)
    # no ties, 1, 2, 3 against 4, 5, 6: U1 = 0, mu = 4.5, var = 9 * 7 / 12
    t = mann_whitney_u([1, 2, 3], [4, 5, 6])
    assert t.u1 == 0.0 and t.z == pytest.approx(-4.0 / math.sqrt(63 / 12))
    assert t.p == pytest.approx(math.erfc(4.0 / math.sqrt(63 / 12) / math.sqrt(2)))
    with pytest.raises(ValueError):
        mann_whitney_u([], [1.0])


def _t3_two_sided_p(t: float) -> float:
    """Two-sided p of Student's t with 3 degrees of freedom (closed form)."""
    a = abs(t) / math.sqrt(3)
    cdf = 0.5 + (a / (1 + a * a) + math.atan(a)) / math.pi
    return 2 * (1 - cdf)


def test_ranks_and_spearman():
    assert rankdata([10, 20, 20, 5]).tolist() == [2.0, 3.5, 3.5, 1.0]
    assert spearman([1, 2, 3, 4], [10, 20, 30, 40]) == pytest.approx(1.0)
    assert spearman([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-1.0)
    # no ties: rho = 1 - 6 sum d^2 / (n (n^2 - 1)); d = -1, 1, -1, 1, 0 -> 1 - 24/120 = 0.8
    x, y = [1, 2, 3, 4, 5], [2, 1, 4, 3, 5]
    assert spearman(x, y) == pytest.approx(0.8)
    # p: t = rho sqrt((n - 2) / (1 - rho^2)) with n - 2 = 3 degrees of freedom
    assert spearman_p(x, y) == pytest.approx(_t3_two_sided_p(0.8 * math.sqrt(3 / 0.36)))
    # ties: ranks of x are 1, 2.5, 2.5, 4; Pearson of the ranks = 4.5 / sqrt(4.5 * 5)
    assert spearman([1, 2, 2, 3], [1, 2, 3, 4]) == pytest.approx(3 / math.sqrt(10))
    assert math.isnan(spearman([1, 1, 1], [1, 2, 3]))
    assert math.isnan(spearman_p([1, 1, 1], [1, 2, 3]))
    assert math.isnan(spearman_p([1, 2], [1, 2]))


def test_bootstrap_ci_is_reproducible_with_its_seed():
    x = [1.0, 2.0, 3.0, 4.0, 10.0]
    a = bootstrap_ci(x, seed=7, n_boot=500)
    assert a == bootstrap_ci(x, seed=7, n_boot=500)
    assert a != bootstrap_ci(x, seed=8, n_boot=500)
    assert a[0] <= np.mean(x) <= a[1]
    assert bootstrap_ci([5.0, 5.0], seed=1) == (5.0, 5.0)
    assert bootstrap_ci([5.0]) == (5.0, 5.0)
    assert all(math.isnan(v) for v in bootstrap_ci([]))


def test_bootstrap_ci_hand_computed():
    # the mean of two draws from {0, 1} is 0, 0.5, 1 with probability 1/4, 1/2, 1/4: the
    # 30 % and 70 % quantiles are both 0.5, the 5 % and 95 % quantiles 0 and 1 (2000
    # resamples put each share within a few points of 1/4, far from the 0.3 / 0.05 cuts)
    assert bootstrap_ci([0.0, 1.0], level=0.4) == (0.5, 0.5)
    assert bootstrap_ci([0.0, 1.0], level=0.9) == (0.0, 1.0)
    # a statistic without ``axis``, called per resample: the max is 0 only for (0, 0)
    assert bootstrap_ci([0.0, 1.0], lambda v: float(np.max(v)), level=0.9) == (0.0, 1.0)
    assert bootstrap_ci([0.0, 1.0], lambda v: float(np.max(v)), level=0.4) == (1.0, 1.0)
    # a large normal sample: the interval of the mean is mean +- 1.96 s / sqrt(n)
    x = np.random.default_rng(3).normal(10.0, 2.0, 1000)
    lo, hi = bootstrap_ci(x, n_boot=4000, seed=5)
    half = 1.959964 * x.std(ddof=1) / math.sqrt(len(x))
    assert lo == pytest.approx(x.mean() - half, abs=0.1 * half)
    assert hi == pytest.approx(x.mean() + half, abs=0.1 * half)


def _exact_two_sided_u_p(a, b) -> float:
    """Two-sided p of U over every split of the pooled values (ties: half a pair)."""
    pooled = list(a) + list(b)

    def u(x, y):
        return sum((xi > yi) + 0.5 * (xi == yi) for xi in x for yi in y)

    u0 = u(a, b)
    us = []
    for pick in itertools.combinations(range(len(pooled)), len(a)):
        xs = [pooled[i] for i in pick]
        ys = [pooled[i] for i in range(len(pooled)) if i not in pick]
        us.append(u(xs, ys))
    le = sum(v <= u0 for v in us) / len(us)
    ge = sum(v >= u0 for v in us) / len(us)
    return min(1.0, 2 * min(le, ge))


def test_compare_runs_hand_computed():
    # 3 runs all above 3 runs: U = 9 of 9 pairs; the exact two-sided p is 2 / comb(6, 3)
    t = compare_runs([[4.0], [5.0], [6.0]], [[1.0], [2.0], [3.0]])
    assert (t.u, t.runs_a, t.runs_b, t.method) == (9.0, 3, 3, "exact")
    assert t.p == pytest.approx(2 / math.comb(6, 3)) and t.p == pytest.approx(0.1)
    assert t.effect == 1.0
    # episodes are reduced to their run's mean first (2, 4, 6 against 0.5, 1, 0)
    runs_a = [[1.0, 3.0], [4.0, 4.0, 4.0], [5.0, 7.0]]
    runs_b = [[0.0, 1.0], [1.0], [0.0, 0.0]]
    t = compare_runs(runs_a, runs_b)
    assert t.u == 9.0 and t.p == pytest.approx(0.1) and (t.runs_a, t.runs_b) == (3, 3)
    assert compare_runs(runs_b, runs_a).u == 0.0
    assert compare_runs(runs_b, runs_a).p == pytest.approx(0.1)
    # pooling the 7 episodes against the 5 would claim far more certainty
    pooled = mann_whitney_u([v for r in runs_a for v in r], [v for r in runs_b for v in r])
    assert pooled.p < 0.01 < t.p
    # ties: the exact permutation p given the tied values, against a brute-force count
    a, b = [1.0, 1.0, 2.0, 3.0], [0.0, 1.0, 1.0]
    t = compare_runs([[v] for v in a], [[v] for v in b])
    assert t.method == "permutation"
    # U: each 1 beats 0 and ties the two 1s (2 each), 2 and 3 beat all three: 2 + 2 + 3 + 3
    assert t.u == 10.0
    assert t.p == pytest.approx(_exact_two_sided_u_p(a, b))
    # all equal: p = 1
    assert compare_runs([[1.0], [1.0]], [[1.0, 1.0]]).p == 1.0
    # too many splits for the exact p: the normal approximation, as mann_whitney_u
    rng = np.random.default_rng(0)
    big_a, big_b = rng.normal(0, 1, 12), rng.normal(1, 1, 12)
    t = compare_runs([[v] for v in big_a], [[v] for v in big_b])
    assert t.method == "asymptotic"
    assert t.p == pytest.approx(mann_whitney_u(big_a, big_b).p)
    with pytest.raises(ValueError):
        compare_runs([[1.0], []], [[2.0]])


def test_compare_run_means_hand_computed():
    # run means a = 1, 2, 3 (sd 1), b = 2, 3, 4, 5 (var 5/3); diff = 2 - 3.5 = -1.5;
    # se^2 = 1/3 + (5/3)/4 = 3/4; t = -1.5 / sqrt(3/4) = -sqrt 3;
    # df = (3/4)^2 / ((1/3)^2 / 2 + (5/12)^2 / 3) (Welch-Satterthwaite)
    a, b = [[1.0], [1.0, 3.0], [3.0]], [[2.0], [3.0], [4.0], [5.0]]
    t = compare_run_means(a, b)
    assert t.diff == pytest.approx(-1.5) and (t.runs_a, t.runs_b) == (3, 4)
    assert t.t == pytest.approx(-math.sqrt(3))
    assert t.df == pytest.approx(0.75**2 / ((1 / 3) ** 2 / 2 + (5 / 12) ** 2 / 3))
    assert t.ci_low < t.diff < t.ci_high and t.ci_high > 0  # p > 0.05
    assert t.diff - t.ci_low == pytest.approx(t.ci_high - t.diff)
    # the interval at level 1 - p ends at 0 (the test and its interval agree)
    at_p = compare_run_means(a, b, level=1 - t.p)
    assert at_p.ci_high == pytest.approx(0.0, abs=1e-9)
    # both sides constant: no variance, the difference is certain
    c = compare_run_means([[1.0, 1.0], [1.0]], [[0.0], [0.0]])
    assert (c.diff, c.p, c.ci_low, c.ci_high) == (1.0, 0.0, 1.0, 1.0)
    assert compare_run_means([[1.0], [1.0]], [[1.0], [1.0]]).p == 1.0
    # one side constant: its variance is 0 (no warning), Welch keeps the other's; run
    # means 1, 3 (var 2) against 0: se^2 = 2/2, t = 2, df = 1 (Cauchy: p = 1 - 2 atan(2)/pi)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c = compare_run_means([[1.0], [3.0]], [[0.0]] * 4)
    assert (c.diff, c.t, c.df) == (pytest.approx(2.0), pytest.approx(2.0), pytest.approx(1.0))
    assert c.p == pytest.approx(1 - 2 * math.atan(2.0) / math.pi)
    # one run against a varying side: no between-run variance to test with
    assert math.isnan(compare_run_means([[1.0, 0.0]], [[0.0], [1.0]]).p)


def test_cluster_bootstrap_resamples_runs():
    # two runs with means 0 and 1: the mean of two resampled runs is 0, 0.5, 1 (as above)
    assert cluster_bootstrap_ci([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]], level=0.4) == (0.5, 0.5)
    assert cluster_bootstrap_ci([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]], level=0.9) == (0.0, 1.0)
    # resampling the six episodes instead gives a narrower interval
    lo, hi = bootstrap_ci([0.0, 0.0, 0.0, 1.0, 1.0, 1.0], level=0.9)
    assert lo > 0.0 and hi < 1.0  # six zeros (or ones) has chance 1 / 64, under 5 %
    # runs of one episode each: the episode bootstrap
    x = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0]
    assert cluster_bootstrap_ci([[v] for v in x], seed=4) == bootstrap_ci(x, seed=4)
    assert all(math.isnan(v) for v in cluster_bootstrap_ci([]))


def _row(policy, noise, run, seed, success, steps, drive, collect, rest):
    return {
        "policy": policy,
        "noise": noise,
        "run": run,
        "seed": seed,
        "success": success,
        "steps": steps,
        "drive": drive,
        "collect": collect,
        "rest": rest,
        "switches": 2,
    }


HAND = [
    _row("nn", 0.0, 0, 1, True, 100, 50, 30, 20),
    _row("nn", 0.0, 0, 2, True, 300, 150, 100, 50),
    _row("nn", 0.0, 1, 1, False, 2000, 1000, 1000, 0),
    _row("nn", 0.0, 1, 2, True, 200, 100, 50, 50),
    _row("strombom", 0.0, "", 1, False, 2000, 1000, 1000, 0),
    _row("strombom", 0.0, "", 2, True, 400, 200, 200, 0),
]


def test_summary_on_a_hand_made_table():
    rows = {r["policy"]: r for r in summarise_rows(HAND)}
    nn, sb = rows["nn"], rows["strombom"]
    assert nn["episodes"] == 4 and nn["runs"] == 2
    assert nn["success_rate"] == 0.75
    assert nn["median_steps_success"] == 200.0  # median of 100, 300, 200
    assert nn["mean_steps"] == 650.0
    assert nn["sd_steps"] == pytest.approx(np.std([100, 300, 2000, 200], ddof=1))
    assert nn["median_steps"] == 250.0
    # steps 2600: drive 1300, collect 1180, rest 120
    assert nn["drive_frequency"] == pytest.approx(1300 / 2600)
    assert nn["rest_frequency"] == pytest.approx(120 / 2600)
    assert sb["success_rate"] == 0.5 and sb["median_steps_success"] == 400.0
    assert nn["success_ci_low"] <= 0.75 <= nn["success_ci_high"]
    assert summarise_rows(HAND) == summarise_rows(HAND)  # the bootstrap is seeded
    c = claims(HAND, [])
    b = c["b_steps_vs_strombom"]["levels"][0]
    assert b["reduction"] == pytest.approx(1 - 650 / 1200)
    assert c["a_success"]["levels"][0]["runs_at_100pct"] == 1


def test_run_level_columns_on_a_hand_made_table():
    rows = {r["policy"]: r for r in summarise_rows(HAND)}
    nn, sb = rows["nn"], rows["strombom"]
    # nn: run 0 succeeds twice (mean 1), run 1 once (0.5); resampling the two runs gives
    # 0.5, 0.75, 1 with probability 1/4, 1/2, 1/4, so the 2.5 % and 97.5 % quantiles are
    # the extremes.  Steps: run means 200 and 1100.
    assert (nn["success_ci_low_runs"], nn["success_ci_high_runs"]) == (0.5, 1.0)
    assert (nn["steps_ci_low_runs"], nn["steps_ci_high_runs"]) == (200.0, 1100.0)
    # the baseline has no runs: its units are its episodes, the episode-level interval
    assert (sb["success_ci_low_runs"], sb["success_ci_high_runs"]) == (0.0, 1.0)
    assert (sb["steps_ci_low_runs"], sb["steps_ci_high_runs"]) == (400.0, 2000.0)
    assert sb["steps_ci_low_runs"] == sb["steps_ci_low"]
    assert sb["steps_ci_high_runs"] == sb["steps_ci_high"]
    c = claims(HAND, [])
    # steps, Welch on the run means 200, 1100 against Strombom's episodes 2000, 400:
    # diff = 650 - 1200; se^2 = 450^2 * 2 / 2 + 800^2 * 2 / 2 = 842,500
    tr = c["b_steps_vs_strombom"]["levels"][0]["test_runs"]
    assert (tr["runs"], tr["units_b"]) == (2, 2)
    assert tr["diff"] == pytest.approx(-550.0)
    assert tr["t"] == pytest.approx(-550.0 / math.sqrt(842_500))
    assert tr["df"] == pytest.approx(842_500**2 / (202_500**2 + 640_000**2))
    assert tr["ci_low"] < -550.0 < tr["ci_high"] and tr["p"] > 0.05
    assert c["b_steps_vs_strombom"]["levels_nn_significantly_fewer_runs"] == 0
    # success: run means 1, 0.5 against 0, 1: diff 0.25, se^2 = 0.125 / 2 + 0.5 / 2
    sr = c["a_success"]["levels"][0]["nn_vs_strombom_runs"]
    assert sr["diff"] == pytest.approx(0.25)
    assert sr["t"] == pytest.approx(0.25 / math.sqrt(0.3125))
    # and the episode-level entries are still there beside them
    assert c["b_steps_vs_strombom"]["levels"][0]["test"]["n1"] == 4


def test_rest_trend_compares_networks_with_runs_as_the_unit():
    # noise 1.0: the same episodes, but every network rests far more than at noise 0.0
    high = [{**r, "noise": 1.0, "rest": r["rest"] + 500} for r in HAND]
    d = claims(HAND + high, [])["d_rest_frequency"]["lowest_vs_highest"]
    # 2 networks against 2, both above: U = 4, exact two-sided p = 2 / comb(4, 2)
    assert d["test_runs"] == {
        "U": 4.0,
        "p": pytest.approx(1 / 3),
        "runs_high": 2,
        "runs_low": 2,
        "method": "exact",
    }


def test_plateau_generation():
    assert plateau_generation([0.5, 0.9, 1.0, 1.0, 1.0, 1.0, 1.0]) == 3
    assert plateau_generation([1.0, 1.0, 1.0]) == 1


def test_figures_are_written_from_a_hand_made_table(tmp_path: Path):
    rows = HAND + [{**r, "noise": 0.5, "steps": r["steps"] + 10} for r in HAND]
    conv = [
        {"noise": lv, "run": run, "generation": g, "best": 0.5 + 0.1 * g + 0.01 * run}
        for lv in (0.0, 0.5)
        for run in (0, 1)
        for g in (1, 2, 3)
    ]
    paths = all_figures(tmp_path, rows, summarise_rows(rows), conv)
    assert [p.name for p in paths] == list(FIGURES)
    for p in paths:
        assert p.read_bytes()[:4] == b"\x89PNG" and p.stat().st_size > 5000


def test_shipped_policies_match_their_names():
    import re

    folder = Path(str(trained_dir()))
    shipped = sorted(folder.glob("noise-*.pt")) if folder.is_dir() else []
    if not shipped:
        pytest.skip("no trained policies shipped")
    for path in shipped:
        level = float(re.fullmatch(r"noise-(.+)\.pt", path.name).group(1))
        policy = load_policy(f"{level:.1f}")  # the nn:0.6 alias
        assert policy.metadata["noise"]["actuation"] == level
        assert policy.metadata["sweep"]["level"] == level
        assert path.stat().st_size < 50_000


# ---------------------------------------------------------------------- settings


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"runs": 0}, "runs"),
        ({"eval_episodes": 0}, "eval_episodes"),
        ({"levels": ()}, "levels"),
        ({"sweep": "both"}, "sweep"),
        ({"generations": 0}, "generations"),
    ],
)
def test_sweep_config_errors_name_the_field(changes, field):
    with pytest.raises(ConfigError) as info:
        SweepConfig(scenario=debie2021(), **changes)
    assert info.value.field == field and "--" not in str(info.value)


def test_sweep_config_holds_the_ga_config_and_derives_the_run_seeds():
    from evolve.core.config import GAConfig

    cfg = SweepConfig(scenario=debie2021(), ga=GAConfig(population=6, seed=3), generations=2)
    run = cfg.run_config(0.6, 1)
    assert run.ga == GAConfig(population=6, seed=run_seed(3, 0.6, 1))
    assert run.scenario.actuation_noise == 0.6 and run.generations == 2 and run.heldout == 0
    assert run.episodes_per_eval == cfg.episodes_per_eval == 10  # the one default


def test_sweep_cli_reports_field_errors_under_their_flags(tmp_path: Path, capsys):
    assert main(["--episodes-per-eval", "0", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err == "error: --episodes-per-eval: must lie in [1, 10000], got 0\n"
    assert main(["--population", "1", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err == "error: --population: must lie in [2, 10000], got 1\n"
    assert main(["--workers", "0", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err == "error: --workers: must be at least 1, got 0\n"
    assert not (tmp_path / "o").exists()


def test_quick_preset_keeps_its_own_values():
    from evolve.cli.sweep import build_parser, config_from_args

    cfg = config_from_args(build_parser().parse_args(["--quick"]))
    assert cfg.levels == tuple(QUICK["levels"]) and cfg.runs == QUICK["runs"]
    assert cfg.ga.population == QUICK["population"] and cfg.generations == QUICK["generations"]
    assert cfg.episodes_per_eval == QUICK["episodes_per_eval"]
    assert cfg.eval_episodes == QUICK["eval_episodes"]
    assert cfg.scenario.max_steps == QUICK["max_steps"]
