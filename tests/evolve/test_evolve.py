"""The genetic algorithm, the fitness, the backends, checkpoints and ``python -m evolve``."""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from support import ROOT, load_tool

from evolve import (
    ConfigError,
    Evolution,
    GAConfig,
    GeneticAlgorithm,
    InProcess,
    Observer,
    ProcessPool,
    RunConfig,
    episode_fitness,
    episode_seeds,
    metrics_fitness,
    replay_chain,
)
from evolve.cli.evolve import main as evolve_main
from evolve.core.backends import Backend
from evolve.core.problem import HELDOUT_BASE, ChunkTask, evaluate_chunk, split
from evolve.watch.checkpoint import RunFiles
from evolve.watch.report import render_video
from policies.mlp import N_PARAMS, NeuralPolicy, init_params
from policies.policy_file import read_policy_file
from shepherd2d.metrics import EpisodeMetrics
from shepherd2d.runner import run_world
from shepherd2d.scenario import debie2021
from shepherd2d.world import World

SIGMA = math.sqrt(0.1)
TINY = debie2021().replace(actuation_noise=0.6, max_steps=100)
TINY_ARGS = [
    "--noise",
    "0.6",
    "--population",
    "4",
    "--generations",
    "2",
    "--episodes-per-eval",
    "2",
    "--max-steps",
    "100",
    "--heldout",
    "2",
    "--no-video",
    "--no-progress",
]


def tiny_config(**changes) -> RunConfig:
    base = {
        "scenario": TINY,
        "ga": GAConfig(population=4, seed=5),
        "generations": 2,
        "episodes_per_eval": 2,
        "heldout": 2,
    }
    base.update(changes)
    return RunConfig(**base)


# ---------------------------------------------------------------------- genomes and the GA


def test_seed_chain_rebuilds_identical_weights():
    chain = [12345, 678, 9]
    a, b = replay_chain(chain, SIGMA), replay_chain(list(chain), SIGMA)
    assert a.shape == (N_PARAMS,) and np.array_equal(a, b)
    manual = init_params(12345).copy()
    for s in (678, 9):
        manual += SIGMA * np.random.Generator(np.random.PCG64(s)).standard_normal(N_PARAMS)
    assert np.array_equal(a, manual)
    # Golden values: numpy's PCG64 stream and normal sampler are platform independent, so a
    # checkpoint's chains rebuild these exact weights on any machine.
    assert [repr(float(x)) for x in a[[0, 1, 24, 60, 134]]] == [
        "-20.098862565955038",
        "18.011938773601102",
        "0.03315511969849125",
        "0.1945437214404964",
        "0.6221217271422174",
    ]
    assert not np.array_equal(a, replay_chain([12345, 678, 10], SIGMA))


def test_ga_invariants_elite_unchanged_parents_from_top_t_size_constant():
    cfg = GAConfig(population=10, truncation=0.5, elite=2, seed=3)
    ga = GeneticAlgorithm(config=cfg)
    rng = np.random.default_rng(0)
    for generation in range(1, 6):
        pop = ga.ask()
        assert len(pop) == 10 and ga.generation == generation
        fitness = rng.random(10)
        ranked = [pop[i] for i in np.argsort(-fitness, kind="stable")]
        new = ga.tell(fitness)
        assert len(new) == 10
        assert new[:2] == ranked[:2]  # the E fittest, unchanged
        top = ranked[: cfg.parents]
        assert cfg.parents == 5
        for child, rank in zip(new[2:], ga.last_parents, strict=True):
            assert child[:-1] in top  # a parent from the top T plus one mutation seed
            assert child[:-1] == ranked[rank] and rank < 5
            assert len(child) == len(ranked[rank]) + 1


def test_ga_is_deterministic_and_tell_checks_its_input():
    a, b = GeneticAlgorithm(config=GAConfig(seed=9)), GeneticAlgorithm(config=GAConfig(seed=9))
    f = np.linspace(0, 1, 20)
    assert a.tell(f) == b.tell(f)
    assert (
        GeneticAlgorithm(config=GAConfig(seed=10)).ask()
        != GeneticAlgorithm(config=GAConfig(seed=9)).ask()
    )
    with pytest.raises(ValueError):
        a.tell([1.0, 2.0])
    with pytest.raises(ValueError):
        a.tell([float("nan")] * 20)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"population": 1}, "population"),
        ({"truncation": 0.01}, "truncation"),
        ({"elite": 20}, "elite"),
        ({"sigma": 0.0}, "sigma"),
        ({"seed": -1}, "seed"),
        ({"truncation": 1.5}, "truncation"),
    ],
)
def test_ga_config_refuses_impossible_settings(changes, field):
    with pytest.raises(ConfigError, match=f"^{field}: ") as info:
        GAConfig(**changes)
    assert info.value.field == field and "--" not in str(info.value)


def test_ga_improves_a_simple_known_fitness():
    """Maximise -||theta - target||^2 in 5 dimensions with the same searcher and genomes."""
    target = np.full(5, 2.0)

    def init(seed: int) -> np.ndarray:
        return np.random.Generator(np.random.PCG64(seed)).standard_normal(5)

    cfg = GAConfig(population=20, seed=1, sigma=0.3)
    ga = GeneticAlgorithm(config=cfg)
    best = []
    for _ in range(40):
        pop = ga.ask()
        fitness = [-float(np.sum((replay_chain(c, cfg.sigma, init) - target) ** 2)) for c in pop]
        best.append(max(fitness))
        ga.tell(fitness)
    assert best[0] < -5.0  # the random start is far (E||N(0, I) - 2||^2 = 25)
    assert best[-1] > -1.0  # and the GA closes in
    assert best[-1] > best[0] + 5.0


# ---------------------------------------------------------------------- fitness (Eq. 14)


def _metrics(final: float, mean: float, steps: int, success: bool) -> EpisodeMetrics:
    return EpisodeMetrics(
        seed=0,
        success=success,
        steps=steps,
        final_gcm_goal=final,
        mean_sheep_goal=final,
        mean_gcm_goal=mean,
        drive=0,
        collect=0,
        rest=0,
        switches=0,
        dog_path=0.0,
    )


def test_eq14_on_hand_computed_episodes():
    sc = debie2021()
    assert sc.diagonal == pytest.approx(707.1068, abs=1e-4) and sc.max_steps == 2000
    # success at step 800 with the GCM 10 m from the goal: 2 - 0.0141 - 0.4
    assert episode_fitness(10.0, 800, sc.diagonal, 2000) == pytest.approx(1.5859, abs=1e-4)
    win = _metrics(final=10.0, mean=150.0, steps=800, success=True)
    assert metrics_fitness(win, sc, "final") == pytest.approx(2 - 10 / 707.10678 - 0.4)
    assert metrics_fitness(win, sc, "mean") == pytest.approx(2 - 150 / 707.10678 - 0.4)
    # timed out 200 m away: 2 - 0.2828 - 1
    lose = _metrics(final=200.0, mean=250.0, steps=2000, success=False)
    assert metrics_fitness(lose, sc) == pytest.approx(0.71716, abs=1e-5)
    # fewer steps -> higher fitness (the sign the text means)
    assert episode_fitness(10, 700, 707.1, 2000) > episode_fitness(10, 900, 707.1, 2000)
    with pytest.raises(ValueError):
        metrics_fitness(win, sc, "median")


def test_chunk_fitness_is_the_mean_of_eq14_over_real_episodes():
    chains = ((1, 2), (3,))
    seeds = (7, 8, 9)
    out = evaluate_chunk(ChunkTask(TINY, SIGMA, chains, seeds, "final"))
    assert len(out) == 2
    for chain, ev in zip(chains, out, strict=True):
        world = World(TINY, list(seeds))
        run_world(world, NeuralPolicy(replay_chain(chain, SIGMA)))
        by_hand = [
            2 - m.final_gcm_goal / TINY.diagonal - m.steps / TINY.max_steps for m in world.metrics()
        ]
        assert [e.seed for e in ev.episodes] == list(seeds)
        assert [e.fitness for e in ev.episodes] == pytest.approx(by_hand, abs=1e-12)
        assert ev.fitness == pytest.approx(sum(by_hand) / 3, abs=1e-12)


def test_split_keeps_order_and_covers_everything():
    assert split(list(range(7)), 3) == [[0, 1, 2], [3, 4], [5, 6]]
    assert split([1, 2], 5) == [[1], [2]]


def test_episode_seeds_are_common_per_generation_and_disjoint_from_heldout():
    a = episode_seeds(0, 1, 10)
    assert a == episode_seeds(0, 1, 10) and len(set(a)) == 10
    assert a != episode_seeds(0, 2, 10) and a != episode_seeds(1, 1, 10)
    assert max(max(episode_seeds(s, g, 10)) for s in range(5) for g in range(1, 30)) < HELDOUT_BASE


# ---------------------------------------------------------------------- the loop and backends


def _history(evo: Evolution) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "seconds"} for r in evo.state.history]


def test_elite_is_remeasured_and_all_individuals_share_the_episode_seeds():
    """The paper's protocol (no racing, no validation): everyone runs all E episodes."""
    evo = Evolution(tiny_config(racing_stages=1, validation_episodes=0), InProcess())
    evo.run_generation()
    first = evo.last_evaluations
    elite = evo.state.ga.population[0]
    assert elite == evo.state.best["chain"]
    evo.run_generation()
    second = evo.last_evaluations
    for evaluations, g in ((first, 1), (second, 2)):
        for ev in evaluations:
            assert [e.seed for e in ev.episodes] == episode_seeds(5, g, 2)
    fresh = evaluate_chunk(
        ChunkTask(TINY, SIGMA, (tuple(elite),), tuple(episode_seeds(5, 2, 2)), "final")
    )[0]
    assert second[0].fitness == fresh.fitness  # scored anew on generation 2's seeds
    assert second[0].fitness != max(e.fitness for e in first)


@pytest.mark.slow
def test_one_and_two_workers_give_identical_histories():
    runs = []
    config = tiny_config(ga=GAConfig(population=6, seed=5))  # pool: 4 chunks of 2, 2, 1, 1
    for backend in (_OneWorld(), ProcessPool(2)):
        with backend:
            evo = Evolution(config, backend)
            evo.train()
            runs.append((_history(evo), evo.state.ga.population, evo.state.best))
    assert runs[0] == runs[1]


class _OneWorld(Backend):
    """In-process, with every individual in one batched world (another batch composition)."""

    def chunks_for(self, n: int) -> int:
        return 1

    def _run(self, fn, items):
        for i, item in enumerate(items):
            yield i, fn(item)


@pytest.mark.slow
def test_batch_composition_does_not_change_results():
    assert InProcess().chunks_for(4) == 4  # one individual per world, against all four in one
    a = Evolution(tiny_config(), InProcess())
    b = Evolution(tiny_config(), _OneWorld())
    a.train()
    b.train()
    assert _history(a) == _history(b)
    assert [e.fitness for e in a.last_evaluations] == [e.fitness for e in b.last_evaluations]


@pytest.mark.slow
def test_local_ray_gives_the_same_history_as_in_process():
    ray = pytest.importorskip("ray")
    from evolve import RayBackend

    reference = Evolution(tiny_config(), InProcess())
    reference.train()
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR")
    try:
        backend = RayBackend("auto")
        evo = Evolution(tiny_config(), backend)
        evo.train()
        backend.close()
        assert ray.is_initialized()  # it used the Ray we started and left it running
    finally:
        if started:
            ray.shutdown()
    assert _history(evo) == _history(reference)
    assert evo.state.ga.population == reference.state.ga.population


# ---------------------------------------------------------------------- the command line


def _rows(path: Path) -> list[dict]:
    with path.open() as f:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(f)]


def _run(argv: list[str], capsys) -> tuple[int, str, str]:
    code = evolve_main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.slow
def test_command_writes_its_files_and_compares_with_strombom(tmp_path: Path, capsys):
    out = tmp_path / "run"
    code, stdout, err = _run([*TINY_ARGS, "--workers", "1", "--out", str(out)], capsys)
    assert code == 0, err
    assert {p.name for p in out.iterdir()} >= {
        "best.pt",
        "history.csv",
        "checkpoint",
        "convergence.png",
        "heldout.json",
    }
    rows = _rows(out / "history.csv")
    assert [r["generation"] for r in rows] == ["1", "2"]
    with (out / "history.csv").open() as f:
        assert f.readline().strip() == (
            "generation,best,mean,median,worst,best_so_far,episodes,top_validation,"
            "top_validation_success,seconds"
        )
    for r in rows:  # best: the top-ranked (who ran all E episodes), not the highest mean
        assert float(r["worst"]) <= min(float(r["median"]), float(r["mean"]), float(r["best"]))
        assert int(r["episodes"]) > 0 and r["top_validation"] != ""
    assert float(rows[1]["best_so_far"]) == max(float(r["best"]) for r in rows)
    params, meta = read_policy_file(out / "best.pt")
    ckpt = json.loads((out / "checkpoint").read_text())
    assert ckpt["completed"] == 2 and len(ckpt["ga"]["population"]) == 4
    assert np.array_equal(params, replay_chain(ckpt["best"]["chain"], SIGMA))
    # the returned network is the validated choice (docs/MODEL.md), not the last "best"
    chosen = ckpt["best"]
    assert meta["fitness"] == chosen["fitness"] and meta["generation"] == chosen["generation"]
    assert meta["validation"]["fitness"] == chosen["validation_fitness"] and meta["seed"] == 0
    if not chosen.get("final_candidate"):
        assert chosen["fitness"] == float(rows[chosen["generation"] - 1]["best"])
    assert meta["noise"]["actuation"] == 0.6 and meta["scenario"]["max_steps"] == 100
    summary = [line for line in stdout.splitlines() if line.startswith("gen ")]
    assert len(summary) == 2 and "best" in summary[0] and "mean" in summary[0]
    assert "strombom" in stdout and "nn (best.pt)" in stdout
    report = json.loads((out / "heldout.json").read_text())
    assert report["seeds"] == [HELDOUT_BASE, HELDOUT_BASE + 1]
    assert set(report["policies"]) == {"nn", "strombom"}
    assert "Traceback" not in err


@pytest.mark.slow
def test_resume_after_an_interruption_equals_the_uninterrupted_run(tmp_path: Path, capsys):
    whole, split_run = tmp_path / "whole", tmp_path / "split"
    assert _run([*TINY_ARGS, "--workers", "2", "--out", str(whole)], capsys)[0] == 0
    first = list(TINY_ARGS)
    first[first.index("--generations") + 1] = "1"
    assert _run([*first, "--workers", "1", "--out", str(split_run)], capsys)[0] == 0
    assert json.loads((split_run / "checkpoint").read_text())["completed"] == 1
    code, stdout, _ = _run(
        [*TINY_ARGS, "--workers", "1", "--out", str(split_run), "--resume"], capsys
    )
    assert code == 0 and "resuming after generation 1" in stdout
    # Equal except the wall-clock 'seconds' column.
    assert _rows(split_run / "history.csv") == _rows(whole / "history.csv")
    assert (split_run / "best.pt").read_bytes() == (whole / "best.pt").read_bytes()
    a = json.loads((split_run / "checkpoint").read_text())
    b = json.loads((whole / "checkpoint").read_text())
    same = load_tool("same_outputs")
    assert same.without_timing(a) == same.without_timing(b)


class _Crashing(InProcess):
    """Fails on the n-th map call: an injected crash in the middle of a generation."""

    def __init__(self, fail_at: int) -> None:
        self.calls, self.fail_at = 0, fail_at

    def map(self, fn, items, on_result=None):
        self.calls += 1
        if self.calls == self.fail_at:
            raise KeyboardInterrupt
        return super().map(fn, items, on_result)


@pytest.mark.slow
def test_crash_mid_generation_then_resume_equals_uninterrupted(tmp_path: Path, capsys):
    whole, crashed = tmp_path / "whole", tmp_path / "crashed"
    assert _run([*TINY_ARGS, "--workers", "1", "--out", str(whole)], capsys)[0] == 0
    crashed.mkdir()
    config = tiny_config(ga=GAConfig(population=4, seed=0))
    # backend calls per generation: one per racing stage and one validation
    calls = len(config.racing_plan()) + 1
    evo = Evolution(config, _Crashing(calls + 2), observers=[RunFiles(crashed, config)])
    with pytest.raises(KeyboardInterrupt):
        evo.train()
    assert json.loads((crashed / "checkpoint").read_text())["completed"] == 1
    assert _run([*TINY_ARGS, "--workers", "1", "--out", str(crashed), "--resume"], capsys)[0] == 0
    assert _rows(crashed / "history.csv") == _rows(whole / "history.csv")
    assert (crashed / "best.pt").read_bytes() == (whole / "best.pt").read_bytes()


def _assert_usage_error(code: int, err: str, *words: str) -> None:
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0]


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--noise", "1.5"], ["--noise"]),
        (["--noise", "-0.1"], ["--noise"]),
        (["--population", "1"], ["--population"]),
        (["--truncation", "0.1"], ["--truncation", "no parent"]),
        (["--elite", "4"], ["--elite"]),
        (["--sigma", "-1"], ["--sigma"]),
        (["--episodes-per-eval", "0"], ["--episodes-per-eval"]),
        (["--generations", "0"], ["--generations"]),
        (["--workers", "0"], ["--workers"]),
        (["--population", "many"], ["--population"]),
        (["--distance", "median"], ["--distance"]),
        (["--scenario", "no-such-scenario"], ["no-such-scenario"]),
    ],
)
def test_bad_options_exit_2_with_one_line_and_write_nothing(tmp_path, capsys, extra, words):
    out = tmp_path / "run"
    code, _, err = _run([*TINY_ARGS, "--out", str(out), *extra], capsys)
    _assert_usage_error(code, err, *words)
    assert not out.exists()


def test_unwritable_output_folder_exits_2(tmp_path: Path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("keep me")
    code, _, err = _run([*TINY_ARGS, "--out", str(blocker / "run")], capsys)
    _assert_usage_error(code, err, str(blocker))
    code, _, err = _run([*TINY_ARGS, "--out", str(blocker)], capsys)
    _assert_usage_error(code, err, str(blocker))
    assert blocker.read_text() == "keep me"


def test_resume_refuses_corrupt_missing_or_foreign_checkpoints(tmp_path: Path, capsys):
    out = tmp_path / "run"
    code, _, err = _run([*TINY_ARGS, "--out", str(out), "--resume"], capsys)
    _assert_usage_error(code, err, "no checkpoint")
    assert _run([*TINY_ARGS, "--workers", "1", "--out", str(out)], capsys)[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    # a different run's settings
    code, _, err = _run([*TINY_ARGS, "--out", str(out), "--resume", "--sigma", "0.5"], capsys)
    _assert_usage_error(code, err, "sigma")
    code, _, err = _run([*TINY_ARGS, "--out", str(out), "--resume", "--noise", "0.3"], capsys)
    _assert_usage_error(code, err, "actuation_noise")
    # a fresh run over an existing one
    code, _, err = _run([*TINY_ARGS, "--out", str(out)], capsys)
    _assert_usage_error(code, err, "--resume", "--overwrite")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    text = (out / "checkpoint").read_text()
    data = json.loads(text)
    damaged = {
        "truncated": text[: len(text) // 2],
        "not-json": "\x00garbage",
        "bad-population": json.dumps({**data, "ga": {**data["ga"], "population": [[-1]] * 4}}),
        "wrong-size": json.dumps({**data, "ga": {**data["ga"], "population": [[1]]}}),
        "no-history": json.dumps({k: v for k, v in data.items() if k != "history"}),
        "bad-history": json.dumps({**data, "history": {**data["history"], "rows": 1}}),
        "foreign-history": json.dumps(
            {**data, "history": {**data["history"], "last": {"generation": 1}}}
        ),
        "not-a-checkpoint": json.dumps([1, 2, 3]),
    }
    for name, bad in damaged.items():
        (out / "checkpoint").write_text(bad)
        snapshot = {p.name: p.read_bytes() for p in out.iterdir()}
        code, _, err = _run([*TINY_ARGS, "--out", str(out), "--resume"], capsys)
        _assert_usage_error(code, err, "checkpoint")
        assert {p.name: p.read_bytes() for p in out.iterdir()} == snapshot, name


@pytest.mark.slow
def test_overwrite_starts_afresh(tmp_path: Path, capsys):
    out = tmp_path / "run"
    assert _run([*TINY_ARGS, "--workers", "1", "--out", str(out)], capsys)[0] == 0
    first = _rows(out / "history.csv")
    assert _run([*TINY_ARGS, "--workers", "1", "--out", str(out), "--overwrite"], capsys)[0] == 0
    assert _rows(out / "history.csv") == first  # same seed, same run


def test_missing_renderer_skips_the_video_with_a_warning(tmp_path: Path, monkeypatch):
    monkeypatch.setitem(sys.modules, "shepherd2d.render", None)  # import now fails
    config = tiny_config(generations=1)
    evo = Evolution(config, InProcess(), observers=[RunFiles(tmp_path, config)])
    evo.train()
    warnings: list[str] = []
    lines: list[str] = []
    assert (
        render_video(evo, tmp_path, progress=False, echo=lines.append, warn=warnings.append) is None
    )
    assert lines == []
    assert len(warnings) == 1 and "video skipped" in warnings[0]
    assert not (tmp_path / "best-vs-strombom.mp4").exists()


def test_bench_reports_evaluations_per_second():
    from evolve.study.bench import bench_evolve

    report = bench_evolve(quick=True, workers=1)
    assert report["episodes"] == 8 * 2 * 4
    assert report["evaluations_per_second"] > 0 and report["wall_seconds"] > 0
    assert report["evaluations_per_second"] == pytest.approx(
        report["episodes"] / report["wall_seconds"]
    )


# ---------------------------------------------------------------------- configs and observers


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"generations": 0}, "generations"),
        ({"episodes_per_eval": 0}, "episodes_per_eval"),
        ({"distance": "median"}, "distance"),
        ({"heldout": -1}, "heldout"),
    ],
)
def test_run_config_errors_name_the_field_not_a_flag(changes, field):
    with pytest.raises(ConfigError) as info:
        tiny_config(**changes)
    assert info.value.field == field
    assert str(info.value).startswith(f"{field}: ") and "--" not in str(info.value)


def test_configs_are_keyword_only_and_frozen():
    with pytest.raises(TypeError):
        GAConfig(20)  # type: ignore[misc]
    with pytest.raises(TypeError):
        GeneticAlgorithm(GAConfig())  # type: ignore[misc]
    with pytest.raises(AttributeError):
        tiny_config().generations = 3  # type: ignore[misc]


def test_backend_errors_name_the_setting_not_a_flag():
    from evolve.core.backends import BackendError, make_backend

    with pytest.raises(BackendError) as info:
        make_backend(0)
    assert info.value.field == "workers" and "--" not in str(info.value)


def test_cli_reports_a_field_error_under_its_flag(tmp_path, capsys):
    code, _, err = _run([*TINY_ARGS, "--out", str(tmp_path / "o"), "--elite", "9"], capsys)
    assert code == 2
    assert err == "error: --elite: must lie in [0, population - 1] = [0, 3], got 9\n"
    code, _, err = _run(
        [*TINY_ARGS, "--out", str(tmp_path / "o"), "--episodes-per-eval", "0"], capsys
    )
    assert code == 2 and err == "error: --episodes-per-eval: must lie in [1, 10000], got 0\n"
    assert not (tmp_path / "o").exists()


def test_cli_options_take_their_defaults_and_help_from_the_config_fields():
    from evolve.cli.evolve import build_parser
    from evolve.cli.sweep import build_parser as sweep_parser
    from evolve.core.config import EvolveConfig, field_docs

    for parser in (build_parser(), sweep_parser()):
        args = parser.parse_args([])
        assert args.episodes_per_eval == EvolveConfig().episodes_per_eval == 10
        assert args.population == GAConfig().population and args.seed == GAConfig().seed
        assert args.generations == EvolveConfig().generations
    args = build_parser().parse_args([])
    assert (args.truncation, args.elite, args.sigma) == (0.5, 1, SIGMA)
    assert args.distance == "final" and args.heldout == 100
    help_text = " ".join(build_parser().format_help().split())
    assert field_docs(GAConfig)["elite"].rstrip(".") + "; in [0, 9999] (default: 1)" in help_text


class _Recorder(Observer):
    def __init__(self) -> None:
        self.events: list[tuple] = []

    def on_generation_start(self, generation):
        self.events.append(("start", generation))

    def on_chunk(self, evaluations):
        self.events.append(("chunk", len(evaluations)))

    def on_evaluation_end(self):
        self.events.append(("end",))

    def on_generation(self, state, record):
        self.events.append(("generation", record["generation"], state.completed, record))


@pytest.mark.slow
def test_observers_see_every_generation_in_order():
    first, second = _Recorder(), _Recorder()
    evo = Evolution(tiny_config(generations=3), InProcess(), observers=[first, second])
    evo.train()
    assert first.events == second.events
    generations = [e for e in first.events if e[0] == "generation"]
    assert [(g, done) for _, g, done, _ in generations] == [(1, 1), (2, 2), (3, 3)]
    assert [record for *_, record in generations] == evo.state.history
    for g in (1, 2, 3):
        start = first.events.index(("start", g))
        end = first.events.index(("end",), start)
        chunks = [e for e in first.events[start:end] if e[0] == "chunk"]
        # every stage's survivors, chunk by chunk, then the top individual's validation
        racing = sum(alive for alive, _ in evo.config.racing_plan())
        assert sum(n for _, n in chunks) in (racing, racing + 1)
        assert first.events[end + 1][:2] == ("generation", g)


def test_the_generation_line_observer_prints_the_summary_line():
    from evolve.watch.observers import GenerationLines

    lines: list[str] = []
    evo = Evolution(
        tiny_config(), InProcess(), observers=[GenerationLines(generations=2, echo=lines.append)]
    )
    evo.train()
    assert [line.split()[:2] for line in lines] == [["gen", "1/2"], ["gen", "2/2"]]
    assert "(ETA" in lines[0] and "(ETA" not in lines[1]


def test_the_progress_bar_reports_each_racing_stage_apart():
    from evolve.core.problem import EpisodeScore, Evaluation
    from evolve.watch.observers import ProgressBar

    def evaluations(*fitness: float) -> list[Evaluation]:
        return [Evaluation(fitness=f, episodes=(EpisodeScore(0, f, False, 1),)) for f in fitness]

    bar = ProgressBar(plan=((4, 1), (2, 2)), generations=3)
    bar.on_generation_start(1)
    bar.on_chunk(evaluations(0.5, 0.7))
    bar.on_chunk(evaluations(0.1, 0.3))
    assert bar.postfix() == "stage 1/2, stage-max 0.7000, stage-mean 0.4000"
    bar.on_chunk(evaluations(0.6, 0.2))  # the survivors on the next episodes only
    assert bar.postfix() == "stage 2/2, stage-max 0.6000, stage-mean 0.4000"
    bar.on_evaluation_end()
    bar.on_generation_start(2)  # a new generation starts at stage 1 again
    bar.on_chunk(evaluations(0.9))
    assert bar.postfix() == "stage 1/2, stage-max 0.9000, stage-mean 0.9000"
    bar.on_evaluation_end()


def test_without_racing_the_bar_ends_on_the_generation_lines_best_and_mean():
    from evolve.watch.observers import GenerationLines, ProgressBar

    cfg = tiny_config(racing_stages=1, validation_episodes=0)
    bar = ProgressBar(plan=cfg.racing_plan(), generations=cfg.generations)
    lines: list[str] = []
    Evolution(
        cfg, InProcess(), observers=[bar, GenerationLines(generations=2, echo=lines.append)]
    ).run_generation()
    stage, best, mean = bar.postfix().split(", ")
    assert stage == "stage 1/1"
    assert f"best {best.split()[1]}  mean {mean.split()[1]}" in lines[0]


def test_every_evolve_command_documents_its_options_and_defaults():
    import argparse
    import importlib
    import tomllib

    from evolve.cli.common import HelpFormatter

    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())
    commands = {
        name: target
        for name, target in scripts["project"]["scripts"].items()
        if name.startswith("evolve")
    }
    assert set(commands) == {
        "evolve",
        "evolve-sweep",
        "evolve-sensitivity",
        "evolve-remeasure",
        "evolve-obstacles",
        "evolve-bench",
        "evolve-ppo",
        "evolve-learners",
        "evolve-distill",
    }
    for script, target in commands.items():
        module_name, function = target.split(":")
        assert function == "main"
        module = importlib.import_module(module_name)
        parser = module.build_parser()
        assert isinstance(parser, argparse.ArgumentParser) and parser.prog == script
        entry = "evolve" if script == "evolve" else f"evolve.{module_name.split('.')[-1]}"
        assert f"`python -m {entry}`" in (parser.description or ""), script
        formatter = HelpFormatter(script)
        for action in parser._actions:
            if isinstance(action, argparse._HelpAction) or action.help == argparse.SUPPRESS:
                continue  # a hidden option (refused with its reason): tests/test_help.py
            text = formatter._get_help_string(action) or ""
            assert text, f"{script} {action.dest}: no help"
            if action.option_strings and action.nargs != 0:
                assert "(default" in text, f"{script} {action.option_strings[0]}: no default"
        parser.format_help()  # every %(default)s expands


def test_the_run_help_explains_the_header_line():
    from evolve.cli.evolve import build_parser

    epilog = build_parser().epilog or ""
    for abbreviation in ("N ", "M ", "G ", "T ", "elite", "sigma", "episodes/eval", "racing"):
        assert f"\n  {abbreviation}" in epilog, abbreviation
    assert "  D " in epilog and "stage-max" in epilog


def test_the_searcher_imports_no_policy_network_nor_torch():
    import subprocess

    code = (
        "import evolve.core.ga, sys; "
        "assert 'policies' not in sys.modules and 'torch' not in sys.modules, "
        "sorted(m for m in sys.modules if m.startswith(('policies', 'torch')))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


# ---------------------------------------------------------------------- selection protocol


def test_racing_counts_and_plan_by_hand():
    """docs/MODEL.md: stage s runs up to ceil(E / 2^(S-1-s)) episodes; the better half
    (at least elite + 1) goes on; counts that repeat are merged."""
    cfg = tiny_config(ga=GAConfig(population=20, seed=0), episodes_per_eval=10)
    assert cfg.racing_counts() == (3, 5, 10)
    assert cfg.racing_plan() == ((20, 3), (10, 5), (5, 10))
    assert tiny_config(episodes_per_eval=2).racing_counts() == (1, 2)
    assert tiny_config(episodes_per_eval=1).racing_counts() == (1,)
    assert tiny_config(episodes_per_eval=10, racing_stages=1).racing_counts() == (10,)
    elite3 = tiny_config(ga=GAConfig(population=6, elite=3, seed=0), episodes_per_eval=8)
    assert elite3.racing_plan() == ((6, 2), (4, 4), (4, 8))
    with pytest.raises(ConfigError, match=r"^racing_stages:"):
        tiny_config(racing_stages=0)
    with pytest.raises(ConfigError, match=r"^validation_episodes:"):
        tiny_config(validation_episodes=-1)


def test_racing_gives_the_better_half_more_of_the_same_seeds():
    cfg = tiny_config(ga=GAConfig(population=8, seed=2), episodes_per_eval=8, validation_episodes=0)
    evo = Evolution(cfg, InProcess())
    chains = evo.state.ga.ask()
    evo.run_generation()
    evaluations = evo.last_evaluations
    seeds = episode_seeds(2, 1, 8)
    counts = sorted(len(e.episodes) for e in evaluations)
    assert counts == [2, 2, 2, 2, 4, 4, 8, 8]
    for e in evaluations:  # common random numbers: a prefix of the generation's seeds
        assert [ep.seed for ep in e.episodes] == seeds[: len(e.episodes)]
    # the survivors of stage 1 are the better half on the first two episodes
    first_two = [math.fsum(ep.fitness for ep in e.episodes[:2]) / 2 for e in evaluations]
    ranked = sorted(range(8), key=lambda i: (-first_two[i], i))
    assert {i for i, e in enumerate(evaluations) if len(e.episodes) >= 4} == set(ranked[:4])
    # the ranking puts the two that ran all 8 first, the fitter first
    full = [i for i, e in enumerate(evaluations) if len(e.episodes) == 8]
    top = max(full, key=lambda i: (evaluations[i].fitness, -i))
    assert evo.state.ga.last_ranking[0] == top and set(evo.state.ga.last_ranking[:2]) == set(full)
    assert evo.state.best["chain"] == chains[top]
    assert evo.state.history[0]["episodes"] == 4 * 2 + 2 * 4 + 2 * 8
    # each individual's fitness is the mean of its own episodes, as one chunk would give
    again = evaluate_chunk(ChunkTask(TINY, SIGMA, (tuple(chains[top]),), tuple(seeds), "final"))[0]
    assert again.fitness == evaluations[top].fitness


def test_the_returned_network_is_the_best_on_validation_episodes():
    from evolve.core.problem import VALIDATION_BASE, replay_chain, validation_seeds

    cfg = tiny_config(
        ga=GAConfig(population=6, seed=4),
        generations=3,
        episodes_per_eval=2,
        validation_episodes=3,
        validation_candidates=3,
    )
    evo = Evolution(cfg, InProcess())
    evo.train()
    st = evo.state
    assert validation_seeds(3) == [VALIDATION_BASE + i for i in range(3)]
    assert VALIDATION_BASE >= 2 * 10**9  # disjoint from training and held-out seeds
    candidates = [*st.archive, *st.final]
    assert 3 <= len(candidates) <= 3 + 2  # a top per generation (elites merge) + runners-up
    assert len({tuple(c["chain"]) for c in candidates}) == len(candidates)
    best = max(c["validation_fitness"] for c in candidates)
    assert st.best["validation_fitness"] == best
    assert st.best["flagged"] == (st.best["validation_success_rate"] == 0.0)
    # the figures are what the network does on the validation seeds
    check = evaluate_chunk(
        ChunkTask(TINY, SIGMA, (tuple(st.best["chain"]),), tuple(validation_seeds(3)), "final")
    )[0]
    assert check.fitness == st.best["validation_fitness"]
    assert check.success_rate == st.best["validation_success_rate"]
    rows = st.history
    assert all(r["top_validation"] is not None for r in rows)
    chosen = replay_chain(st.best["chain"], SIGMA)
    assert np.array_equal(evo.best_policy().params.reshape(-1), chosen)


def test_a_run_that_never_succeeds_on_validation_is_flagged(tmp_path: Path, capsys):
    out = tmp_path / "o"
    args = [*TINY_ARGS, "--workers", "1", "--out", str(out), "--validation-episodes", "2"]
    code, stdout, err = _run(args, capsys)
    assert code == 0, err
    _, meta = read_policy_file(out / "best.pt")
    assert meta["validation"]["episodes"] == 2
    assert meta["flagged"] == (meta["validation"]["success_rate"] == 0.0)
    assert ("never succeeds" in err) == meta["flagged"]
    assert "chosen: generation" in stdout
