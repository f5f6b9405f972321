"""A first run that speaks: one stderr line before kernels compile on a cold cache, the
warm-up that compiles them all ahead, and silence once the cache is warm."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import pytest
from support import ROOT

from shepherd2d import _cache, firstrun


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty cache folder of this process's kernels, and no first-run line said yet."""
    monkeypatch.setattr(_cache, "CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(firstrun, "CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("SHEPHERD2D_FIRST_RUN_SAID", raising=False)
    monkeypatch.delenv("NUMBA_DISABLE_JIT", raising=False)
    return tmp_path


def test_an_empty_cache_is_announced_once_with_its_time(cache: Path):
    out = io.StringIO()
    assert firstrun.announce(out) == "empty"
    assert out.getvalue() == (
        f"compiling the simulator's kernels once for this machine, about "
        f"{firstrun.COLD_SECONDS} s (cached in {cache}; `python -m shepherd2d warmup` does it "
        "ahead)\n"
    )
    again = io.StringIO()
    firstrun.announce(again)  # the same process (or its workers): said already
    assert again.getvalue() == ""


def test_a_partly_filled_cache_says_so_and_a_warm_one_says_nothing(cache, monkeypatch):
    (cache / "shepherd2d_x").mkdir()
    (cache / "shepherd2d_x" / "sheep.kernel-40.py311.nbi").write_bytes(b"")
    out = io.StringIO()
    assert firstrun.announce(out) == "partial"
    assert out.getvalue().startswith("compiling the simulator's kernels not cached yet")
    monkeypatch.delenv("SHEPHERD2D_FIRST_RUN_SAID")
    (cache / _cache.WARM_MARKER).write_text("61.0\n")
    out = io.StringIO()
    assert firstrun.announce(out) == "warm" and out.getvalue() == ""


def test_without_numba_s_jit_nothing_compiles_and_nothing_is_said(cache, monkeypatch):
    monkeypatch.setenv("NUMBA_DISABLE_JIT", "1")
    out = io.StringIO()
    assert firstrun.announce(out) == "off" and out.getvalue() == ""


@pytest.mark.parametrize("command", [["-m", "shepherd2d", "episode"], ["-m", "evolve"]])
def test_a_cold_first_run_says_it_compiles_before_anything_else(tmp_path: Path, command):
    """The line comes first, from the command line's package before its heavy imports
    (0.2 s after the start on the project's machine: docs/install.md)."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path), "PYTHONPATH": str(ROOT)}
    env.pop("SHEPHERD2D_FIRST_RUN_SAID", None)
    proc = subprocess.Popen(
        [sys.executable, *command, "--no-progress", "--max-steps", "20", "--out", str(tmp_path)]
        if command[-1] == "evolve"
        else [sys.executable, *command, "--no-progress", "--max-steps", "20"],
        env=env,
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stderr.readline() if proc.stderr else ""
    finally:
        proc.kill()
        proc.wait()
    assert line.startswith("compiling the simulator's kernels once for this machine")


def test_the_warmup_compiles_everything_and_marks_the_cache_warm(capsys):
    from shepherd2d.cli import main

    assert main(["warmup"]) == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith("kernels compiled in ") and out.endswith(_cache.CACHE_DIR)
    assert _cache.cache_state() == "warm"
    assert float((Path(_cache.CACHE_DIR) / _cache.WARM_MARKER).read_text()) > 0
