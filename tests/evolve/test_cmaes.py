"""CMA-ES beside the GA (``python -m evolve --algorithm cmaes``): the search vector, the
searcher apart from the simulator, its replayed checkpoints, worker independence, resume
and the refusals."""

from __future__ import annotations

import csv
import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
from support import load_tool

from evolve.cli.evolve import main as evolve_main
from evolve.core.backends import InProcess, ProcessPool
from evolve.core.cmaes import CMAES, ReplayError, es_state, solutions_digest
from evolve.core.config import ConfigError, GAConfig, RunConfig
from evolve.core.ga import GeneticAlgorithm
from evolve.core.problem import (
    ChunkTask,
    ShepherdProblem,
    evaluate_chunk,
    genome_weights,
    initial_weights,
    replay_chain,
)
from evolve.core.run import Evolution
from policies.mlp import N_PARAMS, BatchedMLP, flatten, unflatten
from policies.policy_file import read_policy_file
from shepherd2d.scenario import debie2021

SIGMA = math.sqrt(0.1)
TINY = debie2021().replace(actuation_noise=0.6, max_steps=100)
TINY_ARGS = [
    "--algorithm",
    "cmaes",
    "--noise",
    "0.6",
    "--population",
    "4",
    "--generations",
    "3",
    "--episodes-per-eval",
    "2",
    "--validation-episodes",
    "2",
    "--max-steps",
    "100",
    "--heldout",
    "2",
    "--no-video",
    "--no-progress",
]


def _config(**changes) -> RunConfig:
    base = {
        "scenario": TINY,
        "algorithm": "cmaes",
        "ga": GAConfig(population=4, seed=5),
        "generations": 2,
        "episodes_per_eval": 2,
        "validation_episodes": 2,
        "heldout": 0,
    }
    base.update(changes)
    return RunConfig(**base)


def _run(argv: list[str], capsys) -> tuple[int, str, str]:
    code = evolve_main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _rows(path: Path) -> list[dict]:
    with path.open() as f:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(f)]


def _usage_error(code: int, err: str, *words: str) -> None:
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for w in words:
        assert w in lines[0], lines[0]


# ---------------------------------------------------------------------- the search vector


def test_search_vector_round_trips_to_the_network():
    """A genome is the 2->12->6->3 network's 135 weights: tensors -> flat vector -> the
    list a checkpoint stores (through JSON) -> the network, which computes what the
    tensors do by hand (softsign hidden layers, linear outputs)."""
    rng = np.random.default_rng(1)
    tensors = {
        "fc1.weight": rng.standard_normal((12, 2)),
        "fc1.bias": rng.standard_normal(12),
        "fc2.weight": rng.standard_normal((6, 12)),
        "fc2.bias": rng.standard_normal(6),
        "fc3.weight": rng.standard_normal((3, 6)),
        "fc3.bias": rng.standard_normal(3),
    }
    theta = flatten(tensors)
    genome = [float(v) for v in theta]  # what the searcher asks and a checkpoint stores
    weights = genome_weights(json.loads(json.dumps(genome)), SIGMA, "weights")
    assert weights.shape == (N_PARAMS,) == (135,)
    assert np.array_equal(weights, theta)  # repr floats are exact in JSON
    for name, value in unflatten(weights).items():
        assert np.array_equal(value, tensors[name])
    x = np.array([0.3, -0.7])

    def softsign(a: np.ndarray) -> np.ndarray:
        return a / (np.abs(a) + 1.0)

    h = softsign(tensors["fc1.weight"] @ x + tensors["fc1.bias"])
    h = softsign(tensors["fc2.weight"] @ h + tensors["fc2.bias"])
    q = tensors["fc3.weight"] @ h + tensors["fc3.bias"]
    got = BatchedMLP(weights[None, :]).q_values(x[None, None, :])[0, 0]
    assert np.allclose(got, q, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="weights"):
        genome_weights(genome[:-1], SIGMA, "weights")


def test_cmaes_starts_from_the_gas_first_initial_individual():
    ga = GeneticAlgorithm(config=GAConfig(population=6, seed=9))
    assert np.array_equal(initial_weights(9, 6), replay_chain(ga.population[0], SIGMA))
    es = CMAES(config=GAConfig(population=6, seed=9), x0=initial_weights(9, 6))
    assert np.array_equal(es.es.mean, initial_weights(9, 6)) and es.es.sigma == SIGMA


def test_weight_genomes_score_as_their_network(tmp_path: Path):
    theta = initial_weights(3, 4)
    seeds = (11, 12)
    as_weights = evaluate_chunk(
        ChunkTask(TINY, SIGMA, (tuple(float(v) for v in theta),), seeds, "final", "weights")
    )
    ga = GeneticAlgorithm(config=GAConfig(population=4, seed=3))
    as_chain = evaluate_chunk(ChunkTask(TINY, SIGMA, (tuple(ga.population[0]),), seeds, "final"))
    assert as_weights == as_chain  # same network, same episodes: same Eq. 14 values
    problem = ShepherdProblem(scenario=TINY, config=_config())
    assert problem.encoding == "weights"


# ---------------------------------------------------------------------- the searcher alone


def test_searcher_drives_a_quadratic_down():
    """A stub problem, no simulator: fitness = -|x - target|^2 (maximised), in 20
    dimensions (the searcher knows no network; 20 keeps pycma's eigendecompositions
    cheap).  From x0 = 0 (|target| = sqrt(20) ~ 4.47) the mean must close in on the
    target; a searcher that minimised the told values would run away instead."""
    dim = 20
    target = np.ones(dim)
    cma = CMAES(config=GAConfig(population=10, sigma=0.5, seed=2), x0=np.zeros(dim))
    distance = []
    for _ in range(80):
        xs = np.array(cma.ask())
        cma.tell([-float(np.sum((x - target) ** 2)) for x in xs])
        distance.append(float(np.linalg.norm(cma.es.mean - target)))
    start = float(np.linalg.norm(target))
    assert distance[-1] < 0.05 * start
    assert np.mean(distance[-10:]) < np.mean(distance[30:40]) < np.mean(distance[:10]) < start


def test_replay_reproduces_the_es_state_bit_for_bit():
    cfg = GAConfig(population=5, seed=7)  # popsize < 6: pycma's mirrored sampling too
    x0 = initial_weights(7, 5)
    whole = CMAES(config=cfg, x0=x0)
    rng = np.random.default_rng(0)
    for _ in range(8):
        whole.tell(list(rng.standard_normal(5)))
    state = json.loads(json.dumps(whole.state_dict()))  # through the checkpoint's JSON
    replayed = CMAES.from_state(cfg, x0, state)
    a, b = es_state(whole.es), es_state(replayed.es)
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    assert replayed.ask() == whole.ask() and replayed.generation == whole.generation == 9
    # a digest or a step size the replay does not reproduce is refused, not resumed
    bad = dict(state, asked_sha256=["0" * 64, *state["asked_sha256"][1:]])
    with pytest.raises(ReplayError, match="generation 1"):
        CMAES.from_state(cfg, x0, bad)
    bad = dict(state, sigma=[*state["sigma"][:-1], state["sigma"][-1] * 2])
    with pytest.raises(ReplayError, match="step size"):
        CMAES.from_state(cfg, x0, bad)


def test_blas_threads_do_not_change_the_search():
    """From a few hundred weights up pycma's eigendecomposition runs through LAPACK, whose
    two-thread sums differ in the last bits from one thread's: the searcher pins one, so
    a run (and a checkpoint's replay) samples the same whatever the process's BLAS threads
    (unpinned, generation 5's solutions differ here)."""
    from threadpoolctl import threadpool_limits

    def run(threads: int) -> tuple[dict, list[str]]:
        with threadpool_limits(limits=threads, user_api="blas"):
            x0 = np.linspace(-1.0, 1.0, 371)  # the distilled (16,) network's size
            searcher = CMAES(config=GAConfig(population=20, sigma=0.05, seed=3), x0=x0)
            for _ in range(8):
                searcher.tell([-float(np.sum(np.square(x))) for x in searcher.ask()])
            return es_state(searcher.es), searcher.asked

    (one, one_asked), (two, two_asked) = run(1), run(2)
    assert one_asked == two_asked
    for key in one:
        assert np.array_equal(one[key], two[key]), key


def test_randomness_is_the_seeds_alone():
    """Another seed samples otherwise; numpy's global generator is neither read nor set."""
    x0 = np.zeros(N_PARAMS)
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    a = CMAES(config=GAConfig(population=4, seed=1), x0=x0).ask()
    assert np.array_equal(np.random.get_state()[1], before)
    np.random.rand(10)  # disturbing the global state changes nothing
    assert CMAES(config=GAConfig(population=4, seed=1), x0=x0).ask() == a
    assert CMAES(config=GAConfig(population=4, seed=2), x0=x0).ask() != a
    assert solutions_digest([np.zeros(3)]) != solutions_digest([np.ones(3)])


# ---------------------------------------------------------------------- the loop and files


@pytest.mark.slow
def test_one_and_two_workers_give_identical_runs():
    runs = []
    config = _config(ga=GAConfig(population=6, seed=5))
    for backend in (InProcess(), ProcessPool(2)):
        with backend:
            evo = Evolution(config, backend)
            evo.train()
            history = [{k: v for k, v in r.items() if k != "seconds"} for r in evo.state.history]
            runs.append((history, evo.state.ga.state_dict(), evo.state.best))
    assert runs[0] == runs[1]
    assert "weights" in runs[0][2] and "chain" not in runs[0][2]


@pytest.mark.slow
def test_resume_equals_the_uninterrupted_run(tmp_path: Path, capsys):
    whole, split = tmp_path / "whole", tmp_path / "split"
    code, stdout, err = _run([*TINY_ARGS, "--workers", "2", "--out", str(whole)], capsys)
    assert code == 0, err
    assert "CMA-ES (pycma), popsize M=4" in stdout
    first = list(TINY_ARGS)
    first[first.index("--generations") + 1] = "1"
    assert _run([*first, "--workers", "1", "--out", str(split)], capsys)[0] == 0
    code, stdout, _ = _run([*TINY_ARGS, "--workers", "1", "--out", str(split), "--resume"], capsys)
    assert code == 0 and "resuming after generation 1" in stdout
    assert _rows(split / "history.csv") == _rows(whole / "history.csv")
    assert (split / "best.pt").read_bytes() == (whole / "best.pt").read_bytes()
    a, b = (json.loads((d / "checkpoint").read_text()) for d in (split, whole))
    same = load_tool("same_outputs")
    assert same.without_timing(a) == same.without_timing(b)
    assert (split / "cmaes.jsonl").read_bytes() == (whole / "cmaes.jsonl").read_bytes()
    told = [json.loads(line)["told"] for line in (whole / "cmaes.jsonl").read_text().splitlines()]
    assert (
        a["config"]["algorithm"] == "cmaes" and len(told) == 3 and a["ga"]["log"] == "cmaes.jsonl"
    )
    params, meta = read_policy_file(whole / "best.pt")
    assert np.array_equal(params, np.array(a["best"]["weights"]))
    assert meta["algorithm"] == "cmaes" and meta["cmaes"]["popsize"] == 4
    assert "chain" not in meta and "ga" not in meta


def test_a_checkpoint_is_resumed_only_by_its_algorithm(tmp_path: Path, capsys):
    out = tmp_path / "run"
    first = list(TINY_ARGS)
    first[first.index("--generations") + 1] = "1"
    assert _run([*first, "--workers", "1", "--out", str(out)], capsys)[0] == 0
    ga_args = [a for a in TINY_ARGS if a not in ("--algorithm", "cmaes")]
    code, _, err = _run([*ga_args, "--out", str(out), "--resume"], capsys)
    _usage_error(code, err, "--algorithm cmaes", "--algorithm ga")
    data = json.loads((out / "checkpoint").read_text())
    log = out / "cmaes.jsonl"
    line = json.loads(log.read_text())
    line["asked_sha256"] = "0" * 64  # solutions the replay does not ask again
    log.write_text(json.dumps(line) + "\n")
    data["ga"]["log_sha256"] = hashlib.sha256(log.read_bytes()).hexdigest()
    data["ga"]["last"] = line  # and the checkpoint's own copy of that generation
    (out / "checkpoint").write_text(json.dumps(data))
    code, _, err = _run([*TINY_ARGS, "--out", str(out), "--resume"], capsys)
    _usage_error(code, err, "checkpoint", "replaying generation 1")
    log.write_text("")  # fewer told generations than the checkpoint has done (and no copy)
    data["ga"]["last"] = None
    (out / "checkpoint").write_text(json.dumps(data))
    code, _, err = _run([*TINY_ARGS, "--out", str(out), "--resume"], capsys)
    _usage_error(code, err, "corrupt checkpoint", "cmaes.jsonl")
    line["told"] = [1.0]  # told values of another population
    log.write_text(json.dumps(line) + "\n")
    code, _, err = _run([*TINY_ARGS, "--out", str(out), "--resume"], capsys)
    _usage_error(code, err, "corrupt checkpoint", "cmaes.jsonl line 1")


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--algorithm", "pso"], ["--algorithm", "pso"]),
        (["--algorithm", "cmaes", "--elite", "2"], ["--elite", "GA only"]),
        (["--algorithm", "cmaes", "--truncation", "0.25"], ["--truncation", "GA only"]),
    ],
)
def test_bad_flags_are_one_line(tmp_path: Path, capsys, extra: list[str], words: list[str]):
    args = [a for a in TINY_ARGS if a not in ("--algorithm", "cmaes")]
    code, _, err = _run([*args, *extra, "--out", str(tmp_path / "r")], capsys)
    _usage_error(code, err, *words)
    assert not (tmp_path / "r").exists()
    with pytest.raises(ConfigError, match="elite"):
        _config(ga=GAConfig(population=4, elite=2))


# ---------------------------------------------------------------------- the sweep


def test_a_ga_sweep_records_no_algorithm_so_old_sweeps_resume():
    from evolve.core.config import SweepConfig
    from evolve.study.sweep import _ga_job, sweep_digest, sweep_settings

    ga = SweepConfig(scenario=TINY, levels=(0.6,), runs=1)
    cm = SweepConfig(scenario=TINY, levels=(0.6,), runs=1, algorithm="cmaes")
    assert "algorithm" not in sweep_settings(ga) and "algorithm" not in _ga_job(ga, 0.6, 0).spec
    assert sweep_settings(cm)["algorithm"] == "cmaes"
    assert _ga_job(cm, 0.6, 0).spec["algorithm"] == "cmaes"
    assert _ga_job(cm, 0.6, 0).payload.algorithm == "cmaes"
    assert sweep_digest(ga) != sweep_digest(cm)  # another folder, never resumed into


@pytest.mark.slow
def test_a_sweep_runs_cmaes(tmp_path: Path):
    from evolve.cli.sweep import main as sweep_main

    out = tmp_path / "sweep"
    args = ["--quick", "--algorithm", "cmaes", "--noise-levels", "0.6", "--runs", "1"]
    assert sweep_main([*args, "--workers", "1", "--out", str(out)]) == 0
    params, meta = read_policy_file(out / "best" / "noise-0.6.pt")
    job = json.loads((out / "jobs" / "ga" / "noise-0.6-run-0.json").read_text())
    assert meta["algorithm"] == "cmaes" and np.array_equal(params, job["result"]["best"]["weights"])
    assert json.loads((out / "sweep.json").read_text())["config"]["algorithm"] == "cmaes"
    assert sweep_main([*args, "--workers", "1", "--out", str(out), "--resume"]) == 0
