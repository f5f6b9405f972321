"""``python -m evolve.sweep``: the quick sweep end to end, resume, retries, statistics, plots."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from evolve.backends import InProcess
from evolve.config import ConfigError, SweepConfig, run_seed
from evolve.figures import FIGURES, all_figures
from evolve.jobs import Job, JobStats, JobStore, JobStoreError, run_jobs
from evolve.problem import HELDOUT_BASE, TRAIN_SEED_LIMIT, episode_seeds
from evolve.stats import bootstrap_ci, mann_whitney_u, rankdata, spearman
from evolve.summary import claims, plateau_generation, summarise_rows
from evolve.sweep import RESULT_COLUMNS
from evolve.sweep_cli import QUICK, main, parse_levels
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
    "mean_steps",
    "sd_steps",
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
    assert t.u1 == 1.5 and t.u2 == 10.5
    assert t.z == pytest.approx(-4.0 / math.sqrt(55 / 7))
    assert t.z == pytest.approx(-1.427, abs=1e-3)
    assert t.p == pytest.approx(math.erfc(4.0 / math.sqrt(55 / 7) / math.sqrt(2)))
    assert t.p == pytest.approx(0.1536, abs=1e-3)
    # without continuity correction: z = -4.5 / sqrt(55/7)
    assert mann_whitney_u([1, 2, 3], [2, 4, 5, 6], continuity=False).z == pytest.approx(
        -4.5 / math.sqrt(55 / 7)
    )
    # symmetric, and all-equal samples give p = 1
    assert mann_whitney_u([2, 4, 5, 6], [1, 2, 3]).z == pytest.approx(-t.z)
    assert mann_whitney_u([1, 1], [1, 1, 1]).p == 1.0


def test_ranks_and_spearman():
    assert rankdata([10, 20, 20, 5]).tolist() == [2.0, 3.5, 3.5, 1.0]
    assert spearman([1, 2, 3, 4], [10, 20, 30, 40]) == pytest.approx(1.0)
    assert spearman([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-1.0)


def test_bootstrap_ci_is_reproducible_with_its_seed():
    x = [1.0, 2.0, 3.0, 4.0, 10.0]
    a = bootstrap_ci(x, seed=7, n_boot=500)
    assert a == bootstrap_ci(x, seed=7, n_boot=500)
    rng = np.random.Generator(np.random.PCG64(7))
    idx = rng.integers(0, 5, size=(500, 5))
    means = np.asarray(x)[idx].mean(axis=1)
    assert a == (float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975)))
    assert a[0] <= np.mean(x) <= a[1]
    assert bootstrap_ci([5.0, 5.0], seed=1) == (5.0, 5.0)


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
    from evolve.config import GAConfig

    cfg = SweepConfig(scenario=debie2021(), ga=GAConfig(population=6, seed=3), generations=2)
    run = cfg.run_config(0.6, 1)
    assert run.ga == GAConfig(population=6, seed=run_seed(3, 0.6, 1))
    assert run.scenario.actuation_noise == 0.6 and run.generations == 2 and run.heldout == 0
    assert run.episodes_per_eval == cfg.episodes_per_eval == 10  # the one default


def test_sweep_cli_reports_field_errors_under_their_flags(tmp_path: Path, capsys):
    assert main(["--episodes-per-eval", "0", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err == "error: --episodes-per-eval: must be at least 1, got 0\n"
    assert main(["--population", "1", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err == "error: --population: must be at least 2, got 1\n"
    assert main(["--workers", "0", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err == "error: --workers: must be at least 1, got 0\n"
    assert not (tmp_path / "o").exists()


def test_quick_preset_keeps_its_own_values():
    from evolve.sweep_cli import build_parser, config_from_args

    cfg = config_from_args(build_parser()[0].parse_args(["--quick"]))
    assert cfg.levels == tuple(QUICK["levels"]) and cfg.runs == QUICK["runs"]
    assert cfg.ga.population == QUICK["population"] and cfg.generations == QUICK["generations"]
    assert cfg.episodes_per_eval == QUICK["episodes_per_eval"]
    assert cfg.eval_episodes == QUICK["eval_episodes"]
    assert cfg.scenario.max_steps == QUICK["max_steps"]
