"""Bad input on the command line: one stderr line, exit 2, nothing simulated, nothing written."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shepherd2d.cli import main


@pytest.fixture
def no_simulation(monkeypatch):
    """Fail the test if a command builds a world: every check must come first."""

    def refuse(*args, **kwargs):
        raise AssertionError("a world was built before the input was checked")

    monkeypatch.setattr("shepherd2d.world.World.__init__", refuse)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["episode", "--seed", "-1"], "--seed: must be >= 0"),
        (["render", "--seed", "-1", "--out", "x.gif"], "--seed: must be >= 0"),
        (["calibrate", "--seed", "-1"], "--seed: must be >= 0"),
        (["calibrate", "--episodes", "0"], "--episodes: must lie in [1, 100000]"),
        (["episode", "--episodes", "1000001"], "--episodes: must lie in [1, 100000]"),
        (["calibrate", "--noise", "0.5"], "--noise: calibrate runs every actuation noise"),
        (["calibrate", "--noise-models", "loud"], "unknown model 'loud'"),
        (["render", "--out", "/proc/x.gif"], "/proc/x.gif: cannot write"),
        (["episode", "--trace", "/proc/t.npz"], "/proc/t.npz: cannot write"),
        (["calibrate", "--plot", "/proc/c.png"], "/proc/c.png: cannot write"),
        (["episode", "--max-steps", "99999999999999999999999"], "--max-steps: must lie in"),
        (["episode", "--sheep", "300"], "--goal-radius: the goal region"),
        (
            ["episode", "--paddock", "40", "--goal-radius", "40", "--sheep", "200"],
            "larger --paddock",
        ),
        (["episode", "--goal-radius", "-1"], "--goal-radius: must lie in (0, 100000], got -1.0"),
    ],
)
def test_refused_before_anything_runs(capsys, no_simulation, args, needle):
    code = main(args)
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and needle in err, err


def test_trace_into_a_folder_is_refused_first(capsys, no_simulation, tmp_path):
    folder = tmp_path / "t.npz"
    folder.mkdir()
    assert main(["episode", "--trace", str(folder)]) == 2
    assert "is a folder" in capsys.readouterr().err


def test_the_flags_that_fix_a_large_flock_work(capsys):
    code = main(["episode", "--sheep", "300", "--goal-radius", "60", "--max-steps", "3"])
    assert code == 0, capsys.readouterr().err


def test_paddock_scales_the_layout(capsys):
    code = main(["episode", "--paddock", "1000", "--max-steps", "2", "--json"])
    out = capsys.readouterr().out
    assert code == 0
    import json

    scenario = json.loads(out)["config"]["scenario"]
    assert scenario["paddock_size"] == 1000.0
    assert scenario["spawn"] == [[250.0, 250.0], [750.0, 750.0]]  # [L/4, 3L/4]^2 as in debie2021


@pytest.mark.slow  # 1.3-1.9 s: make test-fast stays under 2 minutes (CI runs every test)
def test_ctrl_c_that_ended_an_exec_still_exits_130(tmp_path):
    # CPython marks a KeyboardInterrupt escaping any exec of source text (a dataclass's
    # methods at import, numba's generated code) as unhandled and, under `python -m`,
    # ends the process killed by SIGINT however it was handled; the CLI clears the mark.
    (tmp_path / "interrupted_policy.py").write_text('exec("raise KeyboardInterrupt")\n')
    proc = subprocess.run(
        [sys.executable, "-m", "shepherd2d", "episode", "--policy", "interrupted_policy:X"],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(tmp_path)},
        timeout=120,
    )
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr.strip().splitlines() == ["interrupted"]


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.2, 0.4, 0.6, 0.8, 1.0, 1.3])
def test_ctrl_c_during_start_up_is_one_line_exit_130(delay):
    # Imports, loading the kernels from the cache, building the world: any moment is clean.
    proc = subprocess.Popen(
        [sys.executable, "-m", "shepherd2d", "episode", "--policy", "rest", "--max-steps", "99999"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "interrupted" and "Traceback" not in err
    assert "Exception ignored" not in err


@pytest.mark.slow
@pytest.mark.parametrize("command", ["episode", "render", "calibrate"])
def test_ctrl_c_is_one_line_exit_130_and_no_partial_file(tmp_path, command):
    out = {
        "episode": ["--trace", str(tmp_path / "t.npz"), "--episodes", "200"],
        "render": ["--out", str(tmp_path / "v.gif"), "--size", "64x64"],
        "calibrate": ["--plot", str(tmp_path / "c.png"), "--episodes", "200"],
    }[command]
    base = [sys.executable, "-m", "shepherd2d", command, "--policy", "rest"]
    proc = subprocess.Popen(
        [*base, "--max-steps", "100000", *out],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(2.5)  # imports, kernels from the cache, some steps (any phase must be clean)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "interrupted" and "Traceback" not in err
    assert list(Path(tmp_path).iterdir()) == []  # no output, no temporary file
