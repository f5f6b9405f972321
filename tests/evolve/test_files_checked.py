"""Files that lie are refused before use, in one line: checkpoints, job files, a sweep
folder named as a rung of another kind; and settings whose validity or cost is known up
front (a CMA-ES step size pycma cannot use, a seeded start several dogs cannot take) are
refused before any work."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from evolve.cli.evolve import main as evolve_main
from evolve.cli.learners import main as learners_main
from evolve.cli.sweep import main as sweep_main
from evolve.core.cmaes import CMAES
from evolve.core.config import (
    MAX_POPULATION,
    MIN_CMA_SIGMA,
    ConfigError,
    GAConfig,
    RunConfig,
    cma_sigma_floor,
)
from evolve.core.run import cma_scales
from shepherd2d.scenario import debie2021

RUN = ["--population", "4", "--generations", "2", "--episodes-per-eval", "1",
       "--validation-episodes", "2", "--max-steps", "60", "--heldout", "0", "--no-video",
       "--no-progress", "--workers", "1"]  # fmt: skip


def _one_line(code: int, err: str, *words: str) -> str:
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> dict[str, Path]:
    """A finished GA run and a CMA-ES one (two generations of four, validated)."""
    root = tmp_path_factory.mktemp("runs")
    out = {}
    for algorithm in ("ga", "cmaes"):
        folder = root / algorithm
        assert evolve_main([*RUN, "--algorithm", algorithm, "--out", str(folder)]) == 0
        out[algorithm] = folder
    return out


def _entry(data: dict) -> dict:
    """The best individual as an archive entry (without the choice's own two keys)."""
    return {k: v for k, v in data["best"].items() if k not in ("validation_episodes", "flagged")}


def _edit_best(data: dict, **changes) -> dict:
    return {**data, "best": {**data["best"], **changes}}


CMAES_EDITS = {
    "archive of junk": (lambda d: {**d, "archive": [{"x": 1}]}, "archive[0]"),
    "3-weight entry": (
        lambda d: {**d, "archive": [{**_entry(d), "weights": [0.1, 0.2, 0.3]}]},
        "archive[0].weights",
    ),
    "3-weight best": (lambda d: _edit_best(d, weights=[0.1, 0.2, 0.3]), "best.weights"),
    "1e308 weights": (
        lambda d: _edit_best(d, weights=[1e308] * len(d["best"]["weights"])),
        "best.weights",
    ),
    "generation x": (lambda d: _edit_best(d, generation="x"), "best.generation"),
    "generation 9": (lambda d: _edit_best(d, generation=9), "best.generation"),
    "fitness 3": (lambda d: _edit_best(d, fitness=3.0), "best.fitness"),
    "success 2": (lambda d: _edit_best(d, success_rate=2.0), "best.success_rate"),
    "other seeds": (lambda d: _edit_best(d, episode_seeds=[1]), "best.episode_seeds"),
    "unknown key": (lambda d: _edit_best(d, note="hand"), "best.note"),
    "flag lies": (lambda d: _edit_best(d, flagged=not d["best"]["flagged"]), "best.flagged"),
    "final of junk": (lambda d: {**d, "final": [{"weights": []}]}, "final[0]"),
    "reopen gone": (lambda d: {**d, "reopen": None}, "reopen"),
}
GA_EDITS = {
    "negative seed": (lambda d: _edit_best(d, chain=[-1]), "best.chain"),
    "seed beyond 2**32": (lambda d: _edit_best(d, chain=[2**40]), "best.chain"),
    "chain too long": (lambda d: _edit_best(d, chain=[1, 2, 3, 4, 5]), "best.chain"),
    "population chain": (
        lambda d: {**d, "ga": {**d["ga"], "population": [["x"]] * 4}},
        "ga.population",
    ),
}


@pytest.mark.parametrize(
    ("algorithm", "name"),
    [("cmaes", n) for n in CMAES_EDITS] + [("ga", n) for n in GA_EDITS],
)
def test_a_hand_edited_checkpoint_is_refused_before_a_generation_runs(
    finished, tmp_path, capsys, algorithm, name
):
    import shutil

    out = tmp_path / "run"
    shutil.copytree(finished[algorithm], out)
    data = json.loads((out / "checkpoint").read_text())
    edit, field = {**CMAES_EDITS, **GA_EDITS}[name]
    (out / "checkpoint").write_text(json.dumps(edit(data)))
    before = _snapshot(out)
    argv = [*RUN, "--algorithm", algorithm, "--out", str(out), "--resume"]
    argv[argv.index("--generations") + 1] = "3"  # a generation would run, were it accepted
    line = _one_line(evolve_main(argv), capsys.readouterr().err, "corrupt checkpoint")
    assert field in line, line
    assert _snapshot(out) == before  # nothing written: best.pt keeps the real weights


def test_a_history_that_is_not_the_checkpoints_is_refused(finished, tmp_path, capsys):
    import shutil

    out = tmp_path / "run"
    shutil.copytree(finished["ga"], out)
    text = (out / "history.csv").read_text().replace(",4,", ",5,", 1)  # episodes of row 1
    (out / "history.csv").write_text(text)
    argv = [*RUN, "--out", str(out), "--resume"]
    _one_line(evolve_main(argv), capsys.readouterr().err, "history")


def test_a_tampered_job_file_is_refused_before_the_sweep_uses_it(tmp_path, capsys):
    out = tmp_path / "sweep"
    argv = ["--noise-levels", "0", "--runs", "1", "--population", "4", "--generations", "1",
            "--episodes-per-eval", "1", "--validation-episodes", "1", "--eval-episodes", "1",
            "--max-steps", "60", "--no-figures", "--workers", "1", "--out", str(out)]  # fmt: skip
    assert sweep_main(argv) == 0
    capsys.readouterr()
    job = out / "jobs" / "ga" / "noise-0.0-run-0.json"
    data = json.loads(job.read_text())
    for result, field in (
        ({**data["result"], "best": {**data["result"]["best"], "chain": [-1]}}, "best.chain"),
        ({**data["result"], "history": []}, "result.history"),
        ({**data["result"], "episodes": -3}, "result.episodes"),
    ):
        job.write_text(json.dumps({**data, "result": result}))
        line = _one_line(sweep_main([*argv, "--resume"]), capsys.readouterr().err, str(job))
        assert field in line and "corrupt job file" in line
    job.write_text(json.dumps(data))  # the real one back
    evaluation = out / "jobs" / "eval" / "strombom-noise-0.0.json"
    stored = json.loads(evaluation.read_text())
    stored["result"]["episodes"][0]["steps"] = 10**9  # beyond the step budget
    evaluation.write_text(json.dumps(stored))
    line = _one_line(sweep_main([*argv, "--resume"]), capsys.readouterr().err, str(evaluation))
    assert "episodes[0].steps" in line


def test_a_rung_refuses_a_sweep_of_another_kind(tmp_path, capsys):
    """A perception sweep's networks named as a rung of actuation-noise levels."""
    sweep = tmp_path / "perception"
    argv = ["--perception-levels", "0.5", "--runs", "1", "--population", "4",
            "--generations", "1", "--episodes-per-eval", "1", "--validation-episodes", "1",
            "--eval-episodes", "1", "--max-steps", "60", "--no-figures", "--workers", "1",
            "--out", str(sweep)]  # fmt: skip
    assert sweep_main(argv) == 0
    capsys.readouterr()
    ladder = ["--noise-levels", "0.5", "--readings", "displacement", "--episodes", "1",
              "--max-steps", "60", "--workers", "1", "--no-figure"]  # fmt: skip
    code = learners_main([*ladder, "--learner", f"a=sweep:{sweep}@1", "--out", str(tmp_path / "l")])
    line = _one_line(code, capsys.readouterr().err, "perception-noise network")
    assert "actuation noise 0.5" in line
    assert not (tmp_path / "l").exists()


def test_a_rung_refuses_a_policy_file_of_another_level_or_reading(tmp_path, capsys):
    from policies.mlp import threshold_params
    from policies.policy_file import save_policy

    folder = tmp_path / "nets"
    folder.mkdir()
    meta = {"noise": {"actuation": 0.0, "perception": 0.0, "model": "displacement"}}
    save_policy(folder / "noise-0.5.pt", threshold_params(0.02), meta)  # trained at 0, named 0.5
    ladder = ["--noise-levels", "0.5", "--readings", "heading", "--episodes", "1",
              "--max-steps", "60", "--workers", "1", "--no-figure"]  # fmt: skip
    code = learners_main(
        [*ladder, "--learner", f"a=nn:{folder}/noise-{{noise}}.pt", "--out", str(tmp_path / "l")]
    )
    _one_line(code, capsys.readouterr().err, "another actuation noise")
    meta["noise"]["actuation"] = 0.5
    save_policy(folder / "heading-0.5.pt", threshold_params(0.02), meta)
    code = learners_main(  # the right level, but trained under displacement, named heading
        [
            *ladder,
            "--learner",
            f"a=nn:{folder}/{{reading}}-{{noise}}.pt",
            "--out",
            str(tmp_path / "l"),
        ]
    )
    _one_line(code, capsys.readouterr().err, "displacement reading", "heading")
    meta["noise"]["model"] = "heading"
    save_policy(folder / "heading-0.5.pt", threshold_params(0.02), meta)
    code = learners_main(
        [
            *ladder,
            "--learner",
            f"a=nn:{folder}/{{reading}}-{{noise}}.pt",
            "--out",
            str(tmp_path / "l"),
        ]
    )
    assert code == 0, capsys.readouterr().err  # what the rung names, it is


def test_a_seeded_start_with_several_dogs_is_refused(tmp_path, capsys):
    argv = [*RUN, "--algorithm", "cmaes", "--start", "strombom", "--dogs", "2",
            "--out", str(tmp_path / "r")]  # fmt: skip
    _one_line(evolve_main(argv), capsys.readouterr().err, "--start", "coordinated")
    assert not (tmp_path / "r").exists()
    with pytest.raises(ConfigError, match="one dog's rule"):
        RunConfig(scenario=debie2021().with_dogs(3), algorithm="cmaes", start="strombom")
    RunConfig(scenario=debie2021().with_dogs(1), algorithm="cmaes", start="strombom")


@pytest.mark.parametrize("sigma", ["5e-324", "1e-310", "2e-308", "1e-301"])
def test_a_step_size_pycma_cannot_use_is_refused_before_a_generation(tmp_path, capsys, sigma):
    for main, extra in (
        (evolve_main, ["--out", str(tmp_path / "r")]),
        (
            sweep_main,
            [
                "--out",
                str(tmp_path / "s"),
                "--noise-levels",
                "0",
                "--runs",
                "1",
                "--eval-episodes",
                "1",
            ],
        ),
    ):
        argv = [a for a in RUN if a not in ("--heldout", "0", "--no-video", "--no-progress")]
        code = main([*argv, *extra, "--algorithm", "cmaes", "--sigma", sigma])
        _one_line(code, capsys.readouterr().err, "--sigma", "cmaes", "pycma")
    assert list(tmp_path.iterdir()) == []


def test_the_step_size_floor_is_pycmas_and_the_bound_lies_well_above_it():
    # by hand at M = 20: pycma's default weights give mueff = 5.9, sqrt(mueff) = 2.43
    assert cma_sigma_floor(20) == pytest.approx(2.4333 / 1.7976931348623157e308, rel=1e-3)
    assert cma_sigma_floor(MAX_POPULATION) * 1e6 < MIN_CMA_SIGMA
    import cma

    for popsize in (4, 20, 100):
        weights = cma.recombination_weights.RecombinationWeights(popsize)
        assert cma_sigma_floor(popsize) == pytest.approx(weights.mueff**0.5 / 1.797e308, rel=1e-3)


def test_a_step_size_that_falls_to_the_floor_during_a_run_stops_in_one_line(monkeypatch):
    es = CMAES(config=GAConfig(population=4, sigma=0.1), x0=np.zeros(135), scales=cma_scales())
    es.ask()
    # as if this generation's update had shrunk the step size to the floor
    monkeypatch.setattr(es.es, "tell", lambda *a, **k: setattr(es.es, "sigma", 1e-306))
    with pytest.raises(ConfigError, match="fell to") as info:
        es.tell([1.0, 2.0, 3.0, 4.0])
    assert info.value.field == "sigma" and "\n" not in str(info.value)

    def fails(*args, **kwargs):
        raise AssertionError  # pycma's own check of a norm that overflowed

    monkeypatch.setattr(es.es, "tell", fails)
    with pytest.raises(ConfigError, match="could not update"):
        es.tell([1.0, 2.0, 3.0, 4.0])


def test_a_sweep_whose_jobs_fail_alike_twice_advises_no_resume(tmp_path, capsys, monkeypatch):
    import evolve.study.sweep as sweep

    def deterministic(job):
        raise ConfigError("sigma", "CMA-ES's step size fell to 1e-309 in generation 2")

    monkeypatch.setattr(sweep, "execute_job", deterministic)
    argv = ["--noise-levels", "0", "--runs", "1", "--population", "4", "--generations", "1",
            "--episodes-per-eval", "1", "--validation-episodes", "1", "--eval-episodes", "1",
            "--max-steps", "60", "--no-figures", "--workers", "1",
            "--out", str(tmp_path / "s")]  # fmt: skip
    assert sweep_main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "twice the same way" in err[0] and "--resume" not in err[0]
    flaky = iter([RuntimeError("a lost worker")] * 3)

    def transient(job):
        raise next(flaky, RuntimeError(f"another failure {id(job)}"))

    monkeypatch.setattr(sweep, "execute_job", transient)
    assert sweep_main([*argv[:-1], str(tmp_path / "t")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--resume" in err[0]
