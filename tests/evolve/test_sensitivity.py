"""The calibrated noise reading, its gain fit, and the sensitivity study's verdicts."""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from evolve.cli.sweep import main as sweep_main
from evolve.study.sensitivity import CLAIMS_COLUMNS, Variant, variants, verdicts
from policies.heuristics import StrombomPolicy
from shepherd2d.cli import main as cli_main
from shepherd2d.cli.calibrate import choose_gain, line_distance, parse_gains
from shepherd2d.cli.common import UsageError
from shepherd2d.kernel_params import P_LAMBDA, param_vector
from shepherd2d.params import ModelParams
from shepherd2d.runner import run_episodes
from shepherd2d.scenario import debie2021

# ------------------------------------------------------------------ the calibrated reading


def test_calibrated_lambda_is_the_literal_one_times_the_gain():
    base = debie2021().replace(actuation_noise=0.7)
    literal = base.replace(model=dataclasses.replace(base.model, noise_model="literal"))
    calibrated = base.replace(
        model=dataclasses.replace(base.model, noise_model="calibrated", calibrated_gain=0.25)
    )
    lam_literal = param_vector(literal)[P_LAMBDA]
    assert lam_literal == pytest.approx(0.7 * 3 * 2.0 * 20 ** (2 / 3))  # Eq. 16 by hand
    assert param_vector(calibrated)[P_LAMBDA] == pytest.approx(0.25 * lam_literal)


def test_calibrated_moves_sheep_as_displacement_with_the_matching_gain():
    # Both add lambda * N(0, I) to the unit step; at Act = 1 the two lambdas are the same float.
    base = debie2021().replace(actuation_noise=1.0, max_steps=300)
    g = 0.04
    calibrated = base.replace(
        model=dataclasses.replace(base.model, noise_model="calibrated", calibrated_gain=g)
    )
    same_lambda = g * base.model.noise_lambda(1.0, base.n_sheep)
    displacement = base.replace(model=dataclasses.replace(base.model, noise_gain=same_lambda))
    a = run_episodes(calibrated, StrombomPolicy(), [3], trace=True)[1]
    b = run_episodes(displacement, StrombomPolicy(), [3], trace=True)[1]
    assert np.array_equal(a.sheep, b.sheep)
    other = calibrated.replace(model=dataclasses.replace(calibrated.model, calibrated_gain=2 * g))
    c = run_episodes(other, StrombomPolicy(), [3], trace=True)[1]
    assert not np.array_equal(a.sheep, c.sheep)


@pytest.mark.parametrize("gain", [-0.1, 1.5, math.nan])
def test_calibrated_gain_out_of_range_is_refused(gain):
    with pytest.raises(ValueError, match="calibrated_gain"):
        ModelParams(calibrated_gain=gain)


# ------------------------------------------------------------------------------ gain fit


def test_line_distance_and_choice_by_hand():
    levels = [0.0, 0.5, 1.0]
    # the line from 0.8: 0.8, 0.4, 0.0
    assert line_distance(levels, [0.8, 0.4, 0.0]) == 0.0
    assert line_distance(levels, [0.8, 0.8, 0.8]) == pytest.approx(0.4**2 + 0.8**2)
    best, dist = choose_gain(levels, {0.1: [0.8, 0.8, 0.8], 0.2: [0.8, 0.3, 0.1], 0.3: [0.8, 0, 0]})
    assert dist[0.2] == pytest.approx(0.1**2 + 0.1**2)
    assert dist[0.3] == pytest.approx(0.4**2)
    assert best == 0.2
    tie, _ = choose_gain(levels, {0.5: [1.0, 0.75, 0.0], 0.3: [1.0, 0.25, 0.0]})
    assert tie == 0.3  # equal distance: the smaller gain


@pytest.mark.parametrize("text", ["0.1,x", "0,0.1", "1.5", "0.1,0.1", "nan"])
def test_parse_gains_refuses(text):
    with pytest.raises(UsageError, match="--fit-gain"):
        parse_gains(text)


def test_fit_gain_cli_reports_the_closest_gain(capsys):
    argv = ["calibrate", "--fit-gain", "0.02,0.2", "--episodes", "2", "--max-steps", "300"]
    assert cli_main([*argv, "--no-progress", "--sheep", "8"]) == 0
    out = capsys.readouterr().out
    assert "chosen gain" in out and out.count("sum of squares") == 2


def test_fit_gain_refuses_other_readings(capsys):
    assert cli_main(["calibrate", "--fit-gain", "0.1", "--noise-models", "heading"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--fit-gain" in err[0]


# ------------------------------------------------------------------------------ verdicts


def _rows(nn_steps: dict[tuple[float, int], float], base_steps: dict[str, dict[float, float]]):
    rows = []
    for (lv, run), steps in nn_steps.items():
        rows += [{"policy": "nn", "noise": lv, "run": run, "steps": steps}] * 3
    for policy, per in base_steps.items():
        for lv, steps in per.items():
            rows += [{"policy": policy, "noise": lv, "run": "", "steps": steps}] * 3
    return rows


def _claims(*, ge95: int, n_levels: int, rho, p_rho, hi_lo_p, median, p_e, levels):
    return {
        "a_success": {"levels_nn_ge_95pct": ge95, "n_levels": n_levels},
        "d_rest_frequency": {
            "spearman_rho": rho,
            "spearman_p": p_rho,
            "per_level_mean_rest": {str(levels[0]): 0.01, str(levels[-1]): 0.2},
            "lowest_vs_highest": {"test_runs": {"p": hi_lo_p}},
            "n_networks": 6,
        },
        "e_plateau": {
            "median_plateau_generation": median,
            "levels": [{"plateau_generations": [3, 4, 5]}, {"plateau_generations": [2, 6, 4]}],
            "pooled": {"gen5_vs_last": {"p": p_e}},
        },
    }


def test_verdicts_by_hand():
    levels = [0.0, 1.0]
    # networks: 50-60 % fewer steps than Strombom, 10 % fewer than CAD-SHEEP at 1.0
    nn = {
        (0.0, 0): 500.0,
        (0.0, 1): 450.0,
        (0.0, 2): 480.0,
        (1.0, 0): 900,
        (1.0, 1): 880,
        (1.0, 2): 910,
    }
    base = {"strombom": {0.0: 1000.0, 1.0: 2000.0}, "cadsheep": {0.0: 900.0, 1.0: 1000.0}}
    claims = _claims(
        ge95=2, n_levels=2, rho=0.5, p_rho=0.01, hi_lo_p=0.01, median=4, p_e=0.2, levels=levels
    )
    got = {r["claim"]: r for r in verdicts(claims, _rows(nn, base), runs=3)}
    assert got["a"]["verdict"] == "holds" and got["a"]["statistic"] == 1.0
    red_b = np.mean([0.5, 0.55, 0.52, 0.55, 0.56, 0.545])
    assert got["b"]["statistic"] == pytest.approx(red_b)
    assert got["b"]["verdict"] == "holds" and got["b"]["p_value"] < 0.05 and got["b"]["runs"] == 6
    assert got["c"]["statistic"] == pytest.approx(np.mean([0.1, 0.12, 0.09]))
    assert got["c"]["verdict"] == "partly" and got["c"]["runs"] == 3  # significant but < 17 %
    assert got["d"]["verdict"] == "holds" and got["e"]["verdict"] == "holds"
    assert got["e"]["runs"] == 6

    slower = {k: v * 2.2 for k, v in nn.items()}  # now more steps than every baseline
    weak = _claims(
        ge95=0, n_levels=2, rho=0.4, p_rho=0.3, hi_lo_p=0.02, median=4, p_e=0.01, levels=levels
    )
    got = {r["claim"]: r for r in verdicts(weak, _rows(slower, base), runs=3)}
    assert got["a"]["verdict"] == "does not" and got["b"]["verdict"] == "does not"
    assert got["c"]["verdict"] == "does not" and got["b"]["statistic"] < 0
    assert got["d"]["verdict"] == "partly" and got["e"]["verdict"] == "partly"
    none = _claims(
        ge95=1, n_levels=2, rho=-0.2, p_rho=0.01, hi_lo_p=0.5, median=7, p_e=0.5, levels=levels
    )
    got = {r["claim"]: r for r in verdicts(none, _rows(slower, base), runs=3)}
    assert got["a"]["verdict"] == "partly"
    assert got["d"]["verdict"] == "does not" and got["e"]["verdict"] == "does not"


def test_claim_c_is_untested_without_a_high_level():
    nn = {(0.0, 0): 500.0, (0.0, 1): 450.0}
    base = {"strombom": {0.0: 1000.0}, "cadsheep": {0.0: 900.0}}
    claims = _claims(
        ge95=0, n_levels=1, rho=None, p_rho=None, hi_lo_p=None, median=3, p_e=None, levels=[0.0]
    )
    got = {r["claim"]: r for r in verdicts(claims, _rows(nn, base), runs=2)}
    assert got["c"]["verdict"] == "untested" and got["c"]["runs"] == 0


def test_variants():
    study = variants(["heading", "calibrated"], 2000, 3000)
    assert [v.name for v in study] == ["heading-2000", "calibrated-2000", "displacement-3000"]
    assert variants(["heading"], 2000, None) == [Variant("heading", 2000)]
    with pytest.raises(ValueError, match="unknown reading"):
        variants(["loud"], 2000, None)
    with pytest.raises(ValueError, match="repeated"):
        variants(["displacement"], 2000, 2000)


# ------------------------------------------------------------------------------ command


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--readings", "heading"], "--readings: only with --sensitivity"),
        (["--long-budget", "10"], "--long-budget: only with --sensitivity"),
        (["--sensitivity", "--readings", "loud", "--out", "{tmp}/s"], "unknown reading 'loud'"),
        (["--sensitivity"], "--sensitivity: give the study's folder with --out"),
        (["--sensitivity", "--out", "{tmp}/s", "--noise-model", "heading"], "--noise-model"),
        (["--sensitivity", "--out", "{tmp}/s", "--long-budget", "-3"], "--long-budget: must be"),
        (["--sensitivity", "--out", "{tmp}/s", "--resume"], "holds no sensitivity study"),
    ],
)
def test_bad_sensitivity_options_are_one_line(extra, message, tmp_path: Path, capsys):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in ["--quick", *extra]]
    assert sweep_main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "s").exists()


@pytest.mark.slow
def test_quick_study_writes_claims_and_resumes(tmp_path: Path, capsys):
    out = tmp_path / "study"
    argv = ["--quick", "--sensitivity", "--readings", "calibrated", "--long-budget", "1600"]
    argv += ["--no-figures", "--workers", "1", "--out", str(out)]
    assert sweep_main(argv) == 0
    with (out / "claims.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0].keys()) == CLAIMS_COLUMNS
    assert [(r["reading"], r["budget"]) for r in rows[::5]] == [
        ("calibrated", "1500"),
        ("displacement", "1600"),
    ]
    assert {r["claim"] for r in rows} == set("abcde")
    first = (out / "claims.csv").read_bytes()
    capsys.readouterr()
    assert sweep_main(argv) == 2  # a finished study needs --resume or --overwrite
    assert "--resume" in capsys.readouterr().err
    (out / "claims.csv").unlink()
    assert sweep_main([*argv, "--resume"]) == 0  # every job skipped, same verdicts
    assert "0 jobs run" in capsys.readouterr().out
    assert (out / "claims.csv").read_bytes() == first
    # read back from the folders alone, without their jobs/ (not kept with a study)
    import shutil

    from evolve.cli.sensitivity import main as verdicts_main

    for sub in ("calibrated-1500", "displacement-1600"):
        shutil.rmtree(out / sub / "jobs")
    assert verdicts_main([str(out / "calibrated-1500"), str(out / "displacement-1600")]) == 0
    assert capsys.readouterr().out.encode() == first
    assert verdicts_main([str(out / "nowhere")]) == 2
    assert "not a finished sweep" in capsys.readouterr().err


# ------------------------------------------------------------------ old sweeps, re-measuring


def test_a_spec_stored_before_calibrated_gain_still_matches(tmp_path: Path):
    import json

    from evolve.study.jobs import JOB_FORMAT, Job, JobStore, JobStoreError
    from evolve.study.sweep import upgraded_spec

    spec = {"scenario": debie2021().to_dict(), "seed": 3}
    old = json.loads(json.dumps(spec))
    del old["scenario"]["model"]["calibrated_gain"]
    job = Job("ga", "one", json.loads(json.dumps(spec)))
    (tmp_path / "ga").mkdir()
    record = {"format": JOB_FORMAT, "spec": old, "result": {"x": 1}}
    (tmp_path / "ga" / "one.json").write_text(json.dumps(record))
    assert upgraded_spec(old) == json.loads(json.dumps(spec))
    assert JobStore(tmp_path, upgrade=upgraded_spec).load(job) == {"x": 1}
    with pytest.raises(JobStoreError):
        JobStore(tmp_path).load(job)  # without the upgrade the specs differ
    other = json.loads(json.dumps(old))
    other["scenario"]["model"]["r_s"] = 50.0  # an old field that differs still refuses
    record["spec"] = other
    (tmp_path / "ga" / "one.json").write_text(json.dumps(record))
    with pytest.raises(JobStoreError):
        JobStore(tmp_path, upgrade=upgraded_spec).load(job)


def test_remeasure_runs_shipped_files(tmp_path: Path, capsys):
    import shutil

    from evolve.cli.remeasure import main as remeasure
    from policies.policy_file import trained_dir

    shutil.copy(Path(str(trained_dir())) / "noise-0.5.pt", tmp_path / "noise-0.5.pt")
    assert remeasure(["--dir", str(tmp_path), "--episodes", "2"]) == 0
    out = capsys.readouterr().out
    assert "noise-0.5.pt: recorded held-out" in out and "largest |z|" in out
    assert remeasure(["--dir", str(tmp_path / "none")]) == 2
