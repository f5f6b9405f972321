"""The seeded start (``--start strombom``), the final-only validation scope and the
ranking-reliability measurement (evolve.study.reliability) behind the definitive study's
protocol (docs/MODEL.md, "The definitive study's protocol")."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from support import ROOT

from evolve.cli.evolve import main as evolve_main
from evolve.core.backends import InProcess, ProcessPool
from evolve.core.config import ConfigError, GAConfig, RunConfig
from evolve.core.problem import (
    ChunkTask,
    evaluate_chunk,
    strombom_weights,
    validation_seeds,
)
from evolve.core.run import Evolution, make_searcher, start_weights
from evolve.study.reliability import fitness_matrix, race_values, reliability, top
from policies.heuristics import StrombomPolicy
from policies.mlp import ACTIONS, BatchedMLP, NeuralPolicy, threshold_params, unflatten
from policies.policy_file import read_policy_file
from shepherd2d.params import ModelParams
from shepherd2d.runner import run_episodes
from shepherd2d.scenario import debie2021

TINY = debie2021().replace(actuation_noise=0.6, max_steps=120)


def _config(**changes) -> RunConfig:
    base = {
        "scenario": TINY,
        "algorithm": "cmaes",
        "start": "strombom",
        "ga": GAConfig(population=4, seed=3, sigma=0.1),
        "generations": 2,
        "episodes_per_eval": 2,
        "validation_episodes": 3,
        "heldout": 0,
    }
    base.update(changes)
    return RunConfig(**base)


# ---------------------------------------------------------------------- Strombom as a network


def test_threshold_network_decides_as_the_threshold_by_hand():
    """Collect exactly where the straggler input exceeds the threshold, drive at or below
    it (the tie goes to drive, as Strombom's strict '>'), never rest; the first input
    (GCM -> goal) changes nothing."""
    threshold = 0.0208
    net = BatchedMLP(threshold_params(threshold))
    rng = np.random.default_rng(4)
    x = np.stack([rng.uniform(0, 1.5, 4000), rng.uniform(0, 0.1, 4000)], axis=-1)
    x[:5, 1] = threshold  # exact ties
    q = net.q_values(x[None, :, :])[0]
    behaviour = q.argmax(axis=-1)
    expected = np.where(x[:, 1] > threshold, ACTIONS.index("collect"), ACTIONS.index("drive"))
    assert np.array_equal(behaviour, expected)
    assert not np.any(behaviour == ACTIONS.index("rest"))
    with pytest.raises(ValueError, match="threshold"):
        threshold_params(math.nan)


@pytest.mark.parametrize(
    "noise, perception, reading",
    [(0.0, 0.0, "displacement"), (0.7, 0.4, "displacement"), (1.0, 0.0, "heading")],
)
def test_strombom_network_runs_strombom_step_for_step(noise, perception, reading):
    """The seeded start is Strombom's rule itself: on every seed the network's episodes
    end exactly as Strombom's do (same steps, same final positions' metrics)."""
    scenario = debie2021().replace(
        actuation_noise=noise,
        perception_noise=perception,
        max_steps=400,
        model=ModelParams(noise_model=reading),
    )
    seeds = list(range(70, 78))
    network = run_episodes(scenario, NeuralPolicy(strombom_weights(scenario)), seeds)[0]
    strombom = run_episodes(scenario, StrombomPolicy(), seeds)[0]
    assert [m.steps for m in network] == [m.steps for m in strombom]
    assert network == strombom


def test_strombom_weights_follow_the_scenarios_f_n():
    """The threshold is f_N over the diagonal of the scenario at hand: more sheep, a
    wider threshold."""
    small, large = debie2021(), debie2021().replace(n_sheep=50)

    def threshold(scenario):
        first = unflatten(strombom_weights(scenario))
        return -first["fc1.bias"][0] / first["fc1.weight"][0, 1]

    t_small, t_large = threshold(small), threshold(large)
    assert t_small == pytest.approx(small.model.f_n(20) / small.diagonal)
    assert t_large == pytest.approx(large.model.f_n(50) / large.diagonal)
    assert t_large > t_small


# ---------------------------------------------------------------------- the seeded searcher


def test_seeded_start_is_cmaes_only_and_named_when_refused():
    with pytest.raises(ConfigError, match=r"^start: strombom needs the cmaes searcher"):
        _config(algorithm="ga")
    with pytest.raises(ConfigError, match=r"^start: expected one of random, strombom"):
        _config(start="heuristic")
    with pytest.raises(ConfigError, match=r"^validation_scope: expected one of"):
        _config(validation_scope="some")


def test_default_settings_add_nothing_to_records():
    """A run at the defaults records exactly what it did before these settings existed
    (its checkpoint identity and job specs), so old runs and sweeps resume."""
    plain = _config(start="random")
    assert "start" not in plain.identity() and "validation_scope" not in plain.identity()
    seeded = _config(validation_scope="final")
    assert seeded.identity()["start"] == "strombom"
    assert seeded.identity()["validation_scope"] == "final"


def test_generation_one_opens_with_the_seed_network_and_moves_round_it():
    config = _config()
    searcher = make_searcher(config)
    population = searcher.ask()
    x0 = strombom_weights(TINY)
    assert population[0] == x0.tolist()
    spread = np.abs(np.array(population[1:]) - x0).max(axis=1)
    assert np.all(spread > 0)  # the rest are samples round it, not copies


def test_the_seed_network_is_always_a_validation_candidate():
    """Whatever wins generation 1, the seeded network is validated and kept in the
    archive; the run returns the validated candidate of highest validation fitness, so
    never one that validated worse than the seed."""
    config = _config(validation_scope="final", generations=2)
    with InProcess() as backend:
        evo = Evolution(config, backend)
        state = evo.train()
    seeds = [a for a in state.archive if a.get("start") == "strombom"]
    assert len(seeds) == 1 and seeds[0]["weights"] == start_weights(config).tolist()
    assert seeds[0]["generation"] == 1
    candidates = [*state.archive, *state.final]
    assert state.best["validation_fitness"] == max(c["validation_fitness"] for c in candidates)
    assert state.best["validation_fitness"] >= seeds[0]["validation_fitness"]
    # the seed's validation is Strombom's on the validation seeds, by hand
    (evaluation,) = evaluate_chunk(
        ChunkTask(
            scenario=TINY,
            sigma=1.0,
            chains=(tuple(start_weights(config)),),
            seeds=tuple(validation_seeds(3)),
            distance="final",
            encoding="weights",
        )
    )
    assert seeds[0]["validation_fitness"] == evaluation.fitness
    # "final" scope: no generation before the last validated its top individual
    assert state.history[0]["top_validation"] is None
    assert state.history[-1]["top_validation"] is not None


def test_final_scope_validates_fewer_and_generations_scope_validates_every_top():
    runs = {}
    for scope in ("generations", "final"):
        with InProcess() as backend:
            evo = Evolution(_config(validation_scope=scope, generations=3), backend)
            evo.train()
            runs[scope] = evo
    tops = [r["top_validation"] for r in runs["generations"].state.history]
    assert all(t is not None for t in tops)
    assert runs["final"].episodes_run < runs["generations"].episodes_run
    assert _config(validation_scope="final", generations=3).validated_count() == 1 + 3 + 1
    assert _config(generations=3).validated_count() == 3 + 3 + 1


@pytest.mark.slow
def test_seeded_runs_are_worker_independent():
    results = []
    for backend in (InProcess(), ProcessPool(2)):
        with backend:
            evo = Evolution(_config(validation_scope="final"), backend)
            evo.train()
            history = [{k: v for k, v in r.items() if k != "seconds"} for r in evo.state.history]
            results.append((history, evo.state.ga.state_dict(), evo.state.best))
    assert results[0] == results[1]


@pytest.mark.slow
def test_a_seeded_run_resumes_into_the_same_bytes(tmp_path: Path, capsys):
    args = [
        "--algorithm", "cmaes", "--start", "strombom", "--sigma", "0.1",
        "--validation-scope", "final", "--noise", "0.6", "--population", "4",
        "--generations", "2", "--episodes-per-eval", "2", "--validation-episodes", "2",
        "--max-steps", "100", "--heldout", "2", "--no-video", "--no-progress",
    ]  # fmt: skip
    whole, split = tmp_path / "whole", tmp_path / "split"
    assert evolve_main([*args, "--out", str(whole)]) == 0
    first = list(args)
    first[first.index("--generations") + 1] = "1"
    assert evolve_main([*first, "--out", str(split)]) == 0
    assert evolve_main([*args, "--out", str(split), "--resume"]) == 0
    capsys.readouterr()
    assert (split / "best.pt").read_bytes() == (whole / "best.pt").read_bytes()
    checkpoint = json.loads((whole / "checkpoint").read_text())
    assert checkpoint["config"]["start"] == "strombom"
    _, meta = read_policy_file(whole / "best.pt")
    assert meta["cmaes"]["start"] == "strombom" and "Strombom" in meta["cmaes"]["x0"]
    # a resume with another start is refused in one line, naming the setting
    code = evolve_main([*[a if a != "strombom" else "random" for a in args], "--out",
                        str(split), "--resume"])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "start" in err[0]


# ---------------------------------------------------------------------- ranking reliability


def test_race_values_replay_the_loops_racing_exactly():
    """Ranking values computed from a fitness matrix equal those the evolution loop gives
    the same generation (episode results depend only on network and seed)."""
    config = _config(
        episodes_per_eval=4, racing_stages=3, ga=GAConfig(population=6, seed=2, sigma=0.1)
    )
    with InProcess() as backend:
        evo = Evolution(config, backend)
        genomes = evo.state.ga.ask()
        seeds = evo.problem.episode_seeds(config.ga.seed, 1)
        told: list[list[float]] = []
        original_tell = evo.state.ga.tell
        evo.state.ga.tell = lambda values: (told.append(list(values)), original_tell(values))[1]
        evo.run_generation()
        matrix = fitness_matrix(TINY, genomes, seeds, backend)
    assert np.array_equal(race_values(matrix, config.racing_plan()), np.array(told[0]))


def test_reliability_by_hand():
    """Three networks, reference 3 > 2 > 1: a block ranking them rightly scores rho 1,
    the whole top half and no regret; the reversed block scores rho -1 and the regret
    of taking the worst."""
    reference = np.array([1.0, 2.0, 3.0])
    right = np.array([[0.1, 0.1], [0.5, 0.5], [0.9, 0.9]])
    wrong = right[::-1].copy()
    r = reliability(reference, [right, wrong], ((3, 2),))
    assert r.spearman == (1.0, -1.0)
    assert r.top_half == (1.0, 0.0)
    assert r.regret == (0.0, 2.0)
    assert top(np.array([1.0, 3.0, 3.0]), 2) == [1, 2]
    with pytest.raises(ValueError, match="block"):
        race_values(right[:, :1], ((3, 2),))


def test_racing_survivors_run_on_and_losers_stop():
    block = np.array([[0.0, 9.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    values = race_values(block, ((4, 1), (2, 2)))
    # stage 0 keeps networks 2 and 3 (fitness 2 and 3); they then average two episodes
    assert values.tolist() == [0.0, 1.0, 11.0, 11.5]


@pytest.mark.slow
def test_reliability_tool_refuses_bad_input_in_one_line(tmp_path: Path):
    import subprocess
    import sys

    tool = ROOT / "tools" / "ranking_reliability.py"
    for extra in (["--population", "x=ga:strombom:4:0.1"], ["--protocol", "0"],
                  ["--noise-levels", "2"], ["--population", "nonsense"]):  # fmt: skip
        out = subprocess.run(
            [sys.executable, str(tool), "--out", str(tmp_path / "r"), *extra],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        lines = out.stderr.strip().splitlines()
        assert out.returncode == 2 and len(lines) == 1, out.stderr
        assert not (tmp_path / "r" / "reliability.csv").exists()


@pytest.mark.slow
def test_fitness_matrix_does_not_depend_on_the_chunks():
    weights = [strombom_weights(TINY), threshold_params(0.05), threshold_params(0.0)]
    seeds = [11, 12]
    with InProcess() as one, ProcessPool(2) as two:
        a = fitness_matrix(TINY, weights, seeds, one)
        b = fitness_matrix(TINY, weights, seeds, two)
    assert a.shape == (3, 2) and np.array_equal(a, b)
    assert dataclasses.is_dataclass(reliability(a[:, 0], [a], ((3, 1),)))
