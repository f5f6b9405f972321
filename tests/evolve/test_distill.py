"""``evolve-distill``: the oracle's costs as soft targets, the fit, rollouts independent of
how they are split, a run that resumes into the bytes of the one that never stopped, and
the one-line refusals."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from support import ROOT

from evolve.core.distill import (
    DistillConfig,
    Labelled,
    RolloutTask,
    branch_costs,
    fit,
    fitness,
    rollout,
    split,
    targets_of,
)
from policies.learned import LearnedPolicy
from shepherd2d.scenario import debie2021

TINY = [
    "--noise", "0.0", "--rounds", "1", "--episodes", "2", "--validation-episodes", "2",
    "--epochs", "2", "--teacher", "lookahead:horizon=30,every=15", "--label-every", "15",
    "--finetune-generations", "2", "--finetune-population", "3", "--finetune-episodes", "2",
    "--validate-every", "1", "--max-steps", "120", "--no-figure",
]  # fmt: skip


def test_costs_put_every_success_before_every_failure():
    scores = np.array([[[0.0, 130.0], [1.0, 25.0], [0.0, 112.0]]])  # at step 100, horizon 50
    costs = branch_costs(scores, step=100, horizon=50)
    assert costs.tolist() == [[30.0, 75.0, 12.0]]
    assert np.argmin(costs, axis=-1).tolist() == [2]


def test_soft_targets_by_hand():
    p = targets_of(np.array([[10.0, 10.0, 10.0], [0.0, 20.0, 1e9]]), temperature=20.0)
    assert np.allclose(p[0], 1 / 3)  # no preference: "any"
    e = np.exp(-1.0)
    assert np.allclose(p[1], [1 / (1 + e), e / (1 + e), 0.0])


def test_fitness_ranks_every_success_above_every_failure():
    sc = debie2021()
    result = Labelled(
        features=np.zeros((0, 0)),
        costs=np.zeros((0, 3)),
        success=np.array([True, False]),
        steps=np.array([1000, 2000]),
        bounds=np.array([500, 500]),
    )
    value = fitness(result, sc, np.array([0.0, sc.diagonal / 2]))
    assert value == pytest.approx(((2 - 0.5) + (1 - 0.5)) / 2)


@pytest.mark.slow
def test_the_fitted_network_is_the_policy_that_runs():
    rng = np.random.default_rng(0)
    features = rng.uniform(-1, 1, (200, 19))
    costs = np.stack([features[:, 0] * 40, -features[:, 0] * 40, np.full(200, 30.0)], axis=1)
    config = DistillConfig(hidden=(8,), epochs=30, temperature=5.0)
    params, widths, agreement = fit(features, costs, config, seed=3)
    again, _, _ = fit(features, costs, config, seed=3)
    assert np.array_equal(params, again)  # seeded: the same bytes
    assert widths == (19, 8, 3) and agreement > 0.8
    import torch

    layers = [torch.nn.Linear(19, 8, dtype=torch.float64), torch.nn.Softsign(),
              torch.nn.Linear(8, 3, dtype=torch.float64)]  # fmt: skip
    at = 0
    for layer in (layers[0], layers[2]):
        n = layer.weight.numel()
        layer.weight.data = torch.from_numpy(params[at : at + n].reshape(layer.weight.shape))
        at += n
        layer.bias.data = torch.from_numpy(params[at : at + layer.bias.numel()].copy())
        at += layer.bias.numel()
    reference = torch.nn.Sequential(*layers)(torch.from_numpy(features)).detach().numpy()
    scores, choice = LearnedPolicy(params, widths).scores(features[:, None, :])
    assert np.allclose(scores[:, 0], reference, rtol=0, atol=1e-12)
    assert np.array_equal(choice[:, 0], reference.argmax(axis=1))


def test_a_rollout_does_not_depend_on_how_its_episodes_are_split():
    sc = debie2021().replace(max_steps=60, actuation_noise=0.4)
    seeds = (5, 6, 7)
    whole = rollout(RolloutTask(sc, seeds, "lookahead:horizon=20,every=10", 10))
    parts = [rollout(RolloutTask(sc, chunk, "lookahead:horizon=20,every=10", 10))
             for chunk in split(seeds, 2)]  # fmt: skip
    assert [len(c) for c in split(seeds, 2)] == [2, 1]
    assert np.array_equal(whole.features, np.concatenate([p.features for p in parts]))
    assert np.array_equal(whole.costs, np.concatenate([p.costs for p in parts]))
    assert np.array_equal(whole.steps, np.concatenate([p.steps for p in parts]))


def _distill(out: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "evolve.distill", *TINY, "--out", str(out), *extra],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )


@pytest.mark.slow
def test_a_resumed_run_is_the_run_that_never_stopped_whatever_the_workers(tmp_path: Path):
    whole = tmp_path / "whole"
    done = _distill(whole)
    assert done.returncode == 0, done.stderr
    assert (whole / "learned.pt").is_file() and (whole / "distill.json").is_file()
    curve = (whole / "curve.csv").read_text().splitlines()
    assert curve[0].startswith("round,stage") and len(curve) == 1 + 2 + 2
    # Stopped after round 0: only its file and the settings remain, then resumed.
    part = tmp_path / "part"
    assert _distill(part, "--workers", "2").returncode == 0
    for name in ("learned.pt", "curve.csv", "distill.json", "finetune.json"):
        (part / name).unlink()
    (part / "rounds" / "round-001.npz").unlink()
    again = _distill(part, "--workers", "2", "--resume")
    assert again.returncode == 0, again.stderr
    for name in ("learned.pt", "curve.csv", "rounds/round-000.npz", "rounds/round-001.npz"):
        assert (part / name).read_bytes() == (whole / name).read_bytes(), name
    a, b = (json.loads((p / "distill.json").read_text()) for p in (whole, part))
    assert a["curve"] == b["curve"] and a["best_round"] == b["best_round"]
    # the resumed run's time is both invocations', not its last call's
    assert len(a["invocations"]) == 1 and a["seconds"] == a["invocations"][0]["seconds"] > 0
    first, second = b["invocations"]
    assert "--resume" not in first["command"] and "--resume" in second["command"]
    assert b["seconds"] == round(first["seconds"] + second["seconds"], 1)
    assert first["seconds"] > 0 and second["seconds"] > 0
    policy = subprocess.run(
        [
            sys.executable,
            "-m",
            "shepherd2d",
            "episode",
            "--policy",
            f"learned:{whole / 'learned.pt'}",
            "--max-steps",
            "50",
            "--no-progress",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert policy.returncode == 0, policy.stderr


@pytest.mark.slow
@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--rounds", "-1"], "--rounds: must be a whole number in [0, 100]"),
        (["--mixture", "1.5"], "--mixture: must lie in [0, 1]"),
        (["--hidden", "8,x"], "--hidden: expected widths like 64,64"),
        (["--hidden", "0"], "--hidden: every width must lie in [1, 1024]"),
        (["--teacher", "strombom"], "--teacher: "),
        (["--resume", "--overwrite"], "--resume and --overwrite"),
    ],
)
def test_bad_options_are_one_line_and_write_nothing(tmp_path: Path, extra, message):
    out = tmp_path / "run"
    done = _distill(out, *extra)
    assert done.returncode == 2
    lines = [line for line in done.stderr.splitlines() if not line.startswith("compiling")]
    assert len(lines) == 1 and message in lines[0], done.stderr
    assert not out.exists()


@pytest.mark.slow
def test_a_folder_holding_a_run_is_refused_without_resume_or_overwrite(tmp_path: Path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "settings.json").write_text("{}")
    done = _distill(out)
    assert done.returncode == 2 and "already holds an unfinished run" in done.stderr
    again = _distill(out, "--resume")
    assert again.returncode == 2 and "holds a run of other settings" in again.stderr
