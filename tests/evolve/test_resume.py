"""A resumed run is the run that never stopped: after a kill at any write, and when a
finished run is continued to more generations (GA and CMA-ES, both validation scopes);
and a generation's writes do not grow with the generations before it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from support import ROOT, load_tool

from evolve.cli.evolve import main as evolve_main
from evolve.core.backends import InProcess
from evolve.core.config import GAConfig, RunConfig
from evolve.core.run import Evolution, Observer
from evolve.watch.checkpoint import RunFiles
from shepherd2d.scenario import debie2021

SAME = load_tool("same_outputs")

COMBOS = [(a, s) for a in ("ga", "cmaes") for s in ("final", "generations")]


def _args(algorithm: str, scope: str, generations: int, out: Path) -> list[str]:
    return [
        "--algorithm",
        algorithm,
        "--validation-scope",
        scope,
        "--population",
        "4",
        "--generations",
        str(generations),
        "--episodes-per-eval",
        "1",
        "--validation-episodes",
        "2",
        "--validation-candidates",
        "2",
        "--max-steps",
        "60",
        "--heldout",
        "2",
        "--seed",
        "2",
        "--no-video",
        "--no-progress",
        "--workers",
        "1",
        "--out",
        str(out),
    ]


def _same(a: Path, b: Path) -> list[str]:
    lines, same = SAME.differences(a, b)
    assert same > 0
    return lines


def _quiet(argv: list[str], capsys) -> int:
    code = evolve_main(argv)
    err = capsys.readouterr().err
    assert code == 0, err
    return code


@pytest.mark.slow
@pytest.mark.parametrize(("algorithm", "scope"), COMBOS)
def test_a_finished_run_continued_to_more_generations_is_the_longer_run(
    tmp_path, capsys, algorithm, scope
):
    whole, split = tmp_path / "whole", tmp_path / "split"
    _quiet(_args(algorithm, scope, 4, whole), capsys)
    _quiet(_args(algorithm, scope, 2, split), capsys)
    first_end = json.loads((split / "checkpoint").read_text())
    assert first_end["completed"] == 2 and first_end["reopen"] is not None
    _quiet([*_args(algorithm, scope, 4, split), "--resume"], capsys)
    assert _same(whole, split) == []
    # and continued once more, by one generation at a time, from a run of one
    steps = tmp_path / "steps"
    for g in (1, 2, 3, 4):
        _quiet([*_args(algorithm, scope, g, steps), *(["--resume"] if g > 1 else [])], capsys)
    assert _same(whole, steps) == []


def test_a_resumed_finished_run_to_the_same_generations_keeps_its_end(tmp_path, capsys):
    out = tmp_path / "run"
    _quiet(_args("cmaes", "final", 2, out), capsys)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.name != "history.csv"}
    _quiet([*_args("cmaes", "final", 2, out), "--resume"], capsys)
    after = {p.name: p.read_bytes() for p in out.iterdir() if p.name != "history.csv"}
    assert after["best.pt"] == before["best.pt"] and after["cmaes.jsonl"] == before["cmaes.jsonl"]
    assert SAME.without_timing(json.loads(after["checkpoint"])) == SAME.without_timing(
        json.loads(before["checkpoint"])
    )


KILLER = """
import os, sys
n, count = int(sys.argv[1]), [0]
def dying(fn):
    def wrapped(*args, **kwargs):
        count[0] += 1
        if count[0] == n:
            os._exit(137)  # a kill: no clean-up, no finally
        return fn(*args, **kwargs)
    return wrapped
os.replace, os.fsync = dying(os.replace), dying(os.fsync)
from evolve.cli.evolve import main
code = main(sys.argv[2:])
print("operations", count[0])
sys.exit(code)
"""


def _kill_at(n: int, argv: list[str]) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    return subprocess.run(
        [sys.executable, "-c", KILLER, str(n), *argv],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        cwd=ROOT,
    )


@pytest.mark.slow
@pytest.mark.parametrize(("algorithm", "scope"), [("cmaes", "final"), ("ga", "generations")])
def test_a_run_killed_at_any_write_resumes_to_the_run_that_never_stopped(
    tmp_path, capsys, algorithm, scope
):
    whole = tmp_path / "whole"
    counted = _kill_at(10**9, _args(algorithm, scope, 2, whole))
    assert counted.returncode == 0, counted.stderr
    total = int(counted.stdout.split("operations")[-1])
    assert total >= 8  # every generation's appends and renames, and the end's files
    longer = tmp_path / "longer"
    _quiet(_args(algorithm, scope, 3, longer), capsys)
    for n in range(1, total + 1):
        out = tmp_path / f"killed-{n}"
        killed = _kill_at(n, _args(algorithm, scope, 2, out))
        assert killed.returncode == 137, (n, killed.stderr)
        if (out / "checkpoint").exists():
            _quiet([*_args(algorithm, scope, 2, out), "--resume"], capsys)
        else:  # killed before the first generation was saved: the same command again
            _quiet(_args(algorithm, scope, 2, out), capsys)
        assert _same(whole, out) == [], n
        assert not (out / ".claim").exists()
        # the same folder continued to a longer run, as if it had never stopped
        _quiet([*_args(algorithm, scope, 3, out), "--resume"], capsys)
        assert _same(longer, out) == [], n


class _Sizes(Observer):
    """The bytes each generation writes: the appended log lines plus the whole files."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.sizes: dict[str, int] = {}
        self.written: list[int] = []
        self.history: list[bytes] = []

    def on_generation(self, state, record) -> None:
        now = {p.name: p.stat().st_size for p in self.out.iterdir()}
        appended = sum(
            now[n] - self.sizes.get(n, 0) for n in ("history.csv", "cmaes.jsonl") if n in now
        )
        self.written.append(appended + now["checkpoint"] + now["best.pt"])
        self.sizes = now
        self.history.append((self.out / "history.csv").read_bytes())


@pytest.mark.slow  # 1.0-1.8 s: make test-fast stays under 2 minutes (CI runs every test)
def test_a_generations_writes_do_not_grow_with_the_generations_before_it(tmp_path):
    config = RunConfig(
        scenario=debie2021().replace(max_steps=30, actuation_noise=0.5),
        ga=GAConfig(population=4, seed=1),
        algorithm="cmaes",
        generations=40,
        episodes_per_eval=1,
        racing_stages=1,
        validation_episodes=1,
        heldout=0,
    )
    sizes = _Sizes(tmp_path)
    Evolution(config, InProcess(), observers=[RunFiles(tmp_path, config), sizes]).train()
    # every generation writes about the same: no history, no told values rewritten whole
    early, late = sizes.written[2], sizes.written[-2]
    assert late < 1.1 * early, (early, late)
    checkpoint = json.loads((tmp_path / "checkpoint").read_text())
    assert "told" not in checkpoint["ga"] and len(checkpoint["archive"]) <= 1
    # history.csv is only ever appended to
    for before, after in zip(sizes.history, sizes.history[1:], strict=False):
        assert after.startswith(before) and after.count(b"\n") == before.count(b"\n") + 1
