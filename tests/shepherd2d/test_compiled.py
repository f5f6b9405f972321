"""The compiled kernels' cache is keyed by the sources of every kernel module."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from shepherd2d import compiled, sheep
from shepherd2d.observation import DRIVE
from shepherd2d.scenario import load_scenario
from shepherd2d.world import World


def test_key_changes_with_any_kernel_source(tmp_path: Path):
    files = []
    for name in ("geometry.py", "sheep.py"):
        path = tmp_path / name
        path.write_text(f"# {name}\n")
        files.append(path)
    before = compiled.sources_key(files)
    assert compiled.sources_key(files) == before  # a pure function of the bytes
    files[0].write_text("# geometry.py, edited\n")  # a callee's file, not the caller's
    assert compiled.sources_key(files) != before


def test_every_module_with_a_kernel_is_part_of_the_key():
    package = Path(compiled.__file__).parent
    with_kernels = {
        p.relative_to(package).with_suffix("").as_posix()
        for p in package.rglob("*.py")
        if ("@jit(" in p.read_text() or "@intrinsic" in p.read_text()) and p.stem != "compiled"
    }
    assert "_engine/capture" in with_kernels and "render/sprites" in with_kernels
    assert with_kernels <= set(compiled.KERNEL_MODULES)


def _cache_dir_of(package: Path) -> str:
    """``compiled.CACHE_DIR`` as a fresh interpreter importing the package at ``package``
    sees it (its own numba cache folder, so that nothing here is touched)."""
    code = "from shepherd2d import compiled; print(compiled.CACHE_DIR)"
    env = {**os.environ, "PYTHONPATH": str(package.parent), "NUMBA_CACHE_DIR": str(package)}
    done = subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        cwd=package.parent,  # not the checkout, whose own package would come first
        capture_output=True,
        text=True,
        check=True,
    )
    return done.stdout.strip()


@pytest.mark.slow
def test_an_edit_to_any_kernel_module_selects_a_fresh_cache_and_others_do_not(tmp_path: Path):
    source = Path(compiled.__file__).parent
    copy = tmp_path / "shepherd2d"
    shutil.copytree(source, copy, ignore=shutil.ignore_patterns("__pycache__"))
    first = _cache_dir_of(copy)
    assert first.startswith(str(copy / "shepherd2d-"))
    assert _cache_dir_of(copy) == first  # the same bytes, the same folder
    with (copy / "_engine" / "restore.py").open("a") as f:  # a callee deep in a sub-package
        f.write("# edited\n")
    edited = _cache_dir_of(copy)
    assert edited != first
    with (copy / "cli" / "episode.py").open("a") as f:  # no kernel there
        f.write("# edited\n")
    assert _cache_dir_of(copy) == edited


def test_kernels_cache_into_the_keyed_folder():
    cache_path = sheep.sheep_displacements._cache._cache_path
    assert cache_path.startswith(compiled.CACHE_DIR)


def test_numba_cache_dir_is_respected(tmp_path: Path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    code = "from shepherd2d import compiled; print(compiled.CACHE_DIR)"
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip().startswith(str(tmp_path / "shepherd2d-"))


TERRAIN_KERNELS = (
    "shepherd2d.terrain._pack",
    "shepherd2d.perception.perceive",
    "shepherd2d.displacements.displace",
    "shepherd2d.physics.enforce_bounds",
)
"""The kernels that build or take a :class:`shepherd2d.terrain.Terrain`."""


@pytest.mark.slow
def test_kernels_taking_the_terrain_load_from_the_disk_cache():
    """A structref type can be pickled into numba's cache index (a jitclass type, named
    after its address, could not): a fresh process loads these kernels, compiles none."""
    World(load_scenario("rocks"), [0]).step(np.full((1, 1), DRIVE))  # compiled or loaded
    code = f"""
import importlib
import numpy as np
from shepherd2d.scenario import load_scenario
from shepherd2d.world import World
World(load_scenario("rocks"), [0]).step(np.full((1, 1), {DRIVE}))
for name in {TERRAIN_KERNELS!r}:
    module, _, kernel = name.rpartition(".")
    stats = getattr(importlib.import_module(module), kernel).stats
    print(name, sum(stats.cache_hits.values()), sum(stats.cache_misses.values()))
"""
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    rows = [out[i : i + 3] for i in range(0, len(out), 3)]
    assert [name for name, _, _ in rows] == list(TERRAIN_KERNELS)
    assert all(int(hits) >= 1 and int(misses) == 0 for _, hits, misses in rows), rows


def test_ctrl_c_while_numba_holds_its_lock_arrives_when_it_is_released():
    # Compiling or loading a kernel runs Python inside LLVM's C callbacks, which drop a
    # KeyboardInterrupt raised there; held, it is raised once the lock is released.
    from numba.core.compiler_lock import global_compiler_lock

    reached = []
    with pytest.raises(KeyboardInterrupt), global_compiler_lock:
        with global_compiler_lock:  # re-entrant: held until the outermost release
            signal.raise_signal(signal.SIGINT)
            for _ in range(1000):  # many chances for a handler to run here
                pass
        reached.append("inner released")
        for _ in range(1000):
            pass
        reached.append("outer about to release")
    assert reached == ["inner released", "outer about to release"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def test_the_lock_leaves_signal_handlers_alone_when_no_signal_came():
    from numba.core.compiler_lock import global_compiler_lock

    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    with global_compiler_lock:
        pass
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
