"""The compiled kernels' cache is keyed by the sources of every kernel module."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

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
        p.stem for p in package.glob("*.py") if "@jit(" in p.read_text() and p.stem != "compiled"
    }
    assert with_kernels <= set(compiled.KERNEL_MODULES)


def test_kernels_cache_into_the_keyed_folder():
    key = compiled.sources_key(
        Path(compiled.__file__).parent / f"{m}.py" for m in compiled.KERNEL_MODULES
    )
    assert compiled.CACHE_DIR.endswith(key)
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
