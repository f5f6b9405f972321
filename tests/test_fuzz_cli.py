"""Every number of every command line, fuzzed: a run, or one stderr line and exit status 2.

The options are read from the parsers themselves (``shepherd2d.cli.build_parser`` and every
``evolve.cli.*.build_parser``), so a new numeric option is fuzzed without being listed; an
option that takes text must be classified below (:data:`LIST_OPTIONS` or
:data:`TEXT_OPTIONS`), which a test enforces.  Most calls run ``main(argv)`` in this
process with the world replaced by a sentinel: input that passes every check reaches the
world (:class:`Reached`), which is where a run's work begins; ``episode`` also runs for real
(two steps), and a sample runs in a subprocess, as a user would.
"""

from __future__ import annotations

import argparse
import importlib
import itertools
import json
import pkgutil
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import ROOT

import evolve.cli
from shepherd2d.cli import build_parser as shepherd_parser
from shepherd2d.cli import main as shepherd_main
from shepherd2d.params import RANGES

NASTY = [
    "1e308",
    "-1e308",
    "-0.0",
    "0",
    "-1",
    "nan",
    "inf",
    "-inf",
    "1e-300",
    "1e22",
    "0x10",
    "",
    "2.5",
    "99999999999999999999999",
    "9" * 5000,
    "3",
]
"""What a hostile or careless user types for a number (issue 19's list and a few more)."""

SKIPPED = {"--workers"}
"""Process counts: bounded by ``evolve.core.backends.check_workers`` and fuzzed with it;
a valid large value here would start processes."""
LIST_OPTIONS = {
    "--team-sizes": "1,{}",
    "--flock-sizes": "20,{}",
    "--fit-gain": "0.5,{}",
    "--noise-levels": "{}:1:0.5",
    "--perception-levels": "0,{}",
    "--size": "{}x64",
    "--hidden": "{},64",
}
"""Text options that hold numbers, and where the fuzzed number goes in them."""
TEXT_OPTIONS = {
    "--scenario",
    "--noise-model",
    "--set",  # fuzzed per model parameter: test_every_model_parameter_from_the_command_line
    "--policy",
    "--policies",
    "--compare",
    "--noise-models",
    "--readings",
    "--distance",
    "--ray",
    "--out",
    "--trace",
    "--plot",
    "--csv",
    "--dir",
    "--install-policies",
    "--install",  # evolve-distill's folder for the finished network
    "--algorithm",
    "--start",
    "--validation-scope",
    "--reward",
    "--observation",
    "--action",
    "--teacher",  # a lookahead policy name: its horizon and step are lookahead's to check
    # NAME=POLICY[@RUNS]: its run count is parsed by parse_learner, whose bad counts
    # (0, 101, x, 1e308, -1) tests/evolve/test_learners.py checks one by one
    "--learner",
}
"""Text options that hold no number (names, paths, choices)."""

TINY = ["--max-steps", "2"]
BASE: dict[str, list[str]] = {
    "episode": [*TINY, "--episodes", "1", "--no-progress"],
    "calibrate": [*TINY, "--episodes", "1", "--noise-models", "displacement", "--no-progress"],
    "teams": [*TINY, "--episodes", "1", "--team-sizes", "1", "--flock-sizes", "20", "--policies",
              "rest", "--no-progress"],
    "render": [*TINY, "--size", "64x64", "--out", "{tmp}/v.gif", "--no-progress"],
    "play": [*TINY, "--frames", "1"],
    "bench": [],
    "evolve": [*TINY, "--population", "2", "--generations", "1", "--episodes-per-eval", "1",
               "--validation-episodes", "0", "--heldout", "0", "--workers", "1", "--no-video",
               "--no-progress", "--out", "{tmp}/run"],
    "sweep": [*TINY, "--noise-levels", "0", "--runs", "1", "--population", "2",
              "--generations", "1", "--episodes-per-eval", "1", "--validation-episodes", "0",
              "--eval-episodes", "1", "--workers", "1", "--no-figures", "--out", "{tmp}/sweep"],
    "remeasure": ["--dir", "{tmp}/none"],
    "ppo": ["--out", "{tmp}/ppo"],  # not the default folder runs/ in the current one
    "distill": ["--out", "{tmp}/distill"],
    # in-process (--workers 1), so that the sentinel world stops a valid ladder
    "learners": [*TINY, "--learner", "s=strombom", "--noise-levels", "0", "--readings",
                 "displacement", "--episodes", "1", "--workers", "1", "--no-figure",
                 "--out", "{tmp}/ladder"],
}  # fmt: skip
"""Arguments that keep a valid run tiny; a fuzzed option replaces its own value here."""


class Reached(BaseException):
    """Raised where a world would be built: the input passed every check (a BaseException,
    so that no job runner takes it for a failed job)."""


def _walk(parser: argparse.ArgumentParser, command: str) -> Iterator[tuple[str, argparse.Action]]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _walk(sub, name)
        elif action.option_strings and action.nargs != 0:
            yield command, action


def _entry_points() -> dict[str, tuple[Callable[[list[str]], int], argparse.ArgumentParser]]:
    """Command name -> (its main, its parser), for shepherd2d's sub-commands and every
    evolve command line."""
    out: dict[str, tuple[Callable[[list[str]], int], argparse.ArgumentParser]] = {}
    for command, _ in _walk(shepherd_parser(), "shepherd2d"):
        out[command] = (lambda argv, c=command: shepherd_main([c, *argv]), shepherd_parser())
    for info in pkgutil.iter_modules(evolve.cli.__path__):
        module = importlib.import_module(f"evolve.cli.{info.name}")
        if hasattr(module, "build_parser") and hasattr(module, "main"):
            out[info.name] = (module.main, module.build_parser())
    return out


ENTRY = _entry_points()


def _is_numeric(action: argparse.Action) -> bool:
    """An option whose type reads "1" as a number."""
    if action.type is None:
        return False
    try:
        return type(action.type("1")) in (int, float)
    except (argparse.ArgumentTypeError, ValueError, TypeError):
        return True  # a number type whose range leaves out 1


def _options() -> list[tuple[str, str, str]]:
    """(command, flag, template) of every numeric option and every number list."""
    found = []
    for command, (_, parser) in ENTRY.items():
        for owner, action in _walk(parser, command):
            if owner != command and command != "shepherd2d":
                continue
            flag = action.option_strings[-1]
            if flag in SKIPPED:
                continue
            if _is_numeric(action):
                found.append((owner, flag, "{}"))
            elif flag in LIST_OPTIONS:
                found.append((owner, flag, LIST_OPTIONS[flag]))
    return sorted(set(found))


OPTIONS = _options()


def test_every_option_of_every_command_is_fuzzed_or_holds_no_number():
    unclassified = set()
    for command, (_, parser) in ENTRY.items():
        for _, action in _walk(parser, command):
            flag = action.option_strings[-1]
            if not (_is_numeric(action) or flag in LIST_OPTIONS or flag in TEXT_OPTIONS | SKIPPED):
                unclassified.add(flag)
    assert not unclassified, f"classify in LIST_OPTIONS or TEXT_OPTIONS: {sorted(unclassified)}"
    fuzzed = {flag for _, flag, _ in OPTIONS}
    assert {"--paddock", "--fps", "--sigma", "--flock-sizes", "--noise-levels"} <= fuzzed


@pytest.fixture
def sentinel_world(monkeypatch):
    def reached(*args, **kwargs):
        raise Reached

    monkeypatch.setattr("shepherd2d.world.World.__init__", reached)


def _argv(command: str, flag: str, value: str, tmp: Path) -> list[str]:
    base = [a.format(tmp=tmp) for a in BASE.get(command, [])]
    if flag in base:
        i = base.index(flag)
        del base[i : i + 2]
    return [*base, flag, value]


def _judge(command: str, argv: list[str], capsys) -> str:
    """Run ``argv``: "reached" (valid: the world was about to be built), "ran" (exit 0) or
    "refused" (exit 2 with one stderr line); anything else fails the test."""
    main, _ = ENTRY[command]
    try:
        code = main(argv)
    except Reached:
        capsys.readouterr()
        return "reached"
    err = capsys.readouterr().err
    assert "Traceback" not in err, (argv, err)
    assert code in (0, 2), (argv, code, err)
    if code == 2:
        assert err.count("\n") == 1 and err.strip(), (argv, err)
        return "refused"
    return "ran"


_counter = itertools.count()


def _fresh(tmp_path: Path) -> Path:
    folder = tmp_path / f"t{next(_counter)}"
    folder.mkdir()
    return folder


@pytest.mark.parametrize(("command", "flag", "template"), OPTIONS)
def test_every_number_of_every_command(sentinel_world, capsys, tmp_path, command, flag, template):
    outcomes = {}
    for value in NASTY:
        argv = _argv(command, flag, template.format(value), _fresh(tmp_path))
        outcomes[value] = _judge(command, argv, capsys)
    for value in ("1e308", "-1e308", "nan", "inf", "-inf", "1e22", "0x10", "", "9" * 5000):
        assert outcomes[value] == "refused", (command, flag, value)


@settings(
    max_examples=150,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    st.sampled_from(OPTIONS),
    st.one_of(
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.integers(-(10**40), 10**40).map(str),
        st.sampled_from(NASTY),
        st.text(alphabet="0123456789.eE+-_x ", max_size=12),
    ),
)
def test_random_numbers_anywhere(sentinel_world, capsys, tmp_path, option, value):
    command, flag, template = option
    _judge(command, _argv(command, flag, template.format(value), _fresh(tmp_path)), capsys)


def _run_real(argv: list[str], capsys) -> tuple[int, str, str]:
    """``episode`` for real: exit 0 with strict JSON on stdout, or exit 2 with one line."""
    code = ENTRY["episode"][0]([*argv, "--json"])
    captured = capsys.readouterr()
    assert code in (0, 2) and "Traceback" not in captured.err, (argv, captured.err)
    if code == 0:
        json.loads(captured.out, parse_constant=_not_json)
    else:
        assert captured.err.count("\n") == 1, (argv, captured.err)
    return code, captured.out, captured.err


def _not_json(name: str) -> None:
    raise AssertionError(f"not JSON: {name}")


SCENARIO_FLAGS = [flag for command, flag, _ in OPTIONS if command == "episode"]


@pytest.mark.parametrize("flag", SCENARIO_FLAGS)
def test_episode_numbers_run_for_real(capsys, flag):
    """Without the sentinel: every value either runs its two steps, printing strict JSON,
    or is refused in one line; at least one of the values runs."""
    values = [*NASTY, "30", "100"]  # 30 and 100 are valid for every one of them
    codes = [_run_real(_argv("episode", flag, value, Path(".")), capsys)[0] for value in values]
    assert 0 in codes and 2 in codes


@pytest.mark.parametrize("name", sorted(RANGES))
def test_every_model_parameter_from_the_command_line(capsys, name):
    bounds = RANGES[name]
    codes = []
    for value in [*NASTY, str(bounds.low), str(bounds.high)]:
        code, _, _ = _run_real([*BASE["episode"], "--set", f"{name}={value}"], capsys)
        if value in ("1e308", "nan", "inf", "1e22", "0x10", ""):
            assert code == 2, (name, value)
        codes.append(code)
    assert 0 in codes, name  # some value ran (the ends may break another rule, r_a >= 2 r)


SAMPLE = [
    ["-m", "shepherd2d", "teams", "--flock-sizes", "20,1e22"],
    ["-m", "shepherd2d", "episode", "--paddock", "1e308", "--json"],
    ["-m", "shepherd2d", "render", "--fps", "1e-300", "--out", "{tmp}/v.mp4"],
    ["-m", "evolve.sweep", "--noise-levels", "0:1:1e-9", "--out", "{tmp}/s"],
    ["-m", "evolve", "--sigma", "1e308", "--out", "{tmp}/e"],
]


@pytest.mark.slow
@pytest.mark.parametrize("argv", SAMPLE, ids=lambda a: " ".join(a[1:4]))
def test_a_sample_in_a_real_interpreter(tmp_path, argv):
    proc = subprocess.run(
        [sys.executable, *[a.format(tmp=tmp_path) for a in argv]],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stdout == ""
    assert list(tmp_path.iterdir()) == []
