"""The one table of verified pymunk releases, and that the pinned one has every feature.

On the pinned release a missing feature is a failure, never a skip: a run against it must
not go green with snapshots (or the fast path) quietly off."""

from __future__ import annotations

import subprocess
import sys

import pymunk
import pytest

from shepherd2d import physics
from shepherd2d._engine import support
from shepherd2d.snapshot import snapshot_support


def test_every_feature_is_verified_on_the_pinned_release():
    assert support.PINNED_PYMUNK in support.PYMUNK_SUPPORT
    assert support.PYMUNK_SUPPORT[support.PINNED_PYMUNK] == frozenset(support.FEATURES)


def test_the_installed_pymunk_is_in_the_table():
    assert pymunk.version in support.PYMUNK_SUPPORT, (
        f"pymunk {pymunk.version} is not in shepherd2d/_engine/support.py: run the upgrade "
        "checklist of docs/design.md (python -m shepherd2d._engine --check, then the tests)"
    )


def test_every_verified_feature_runs_on_the_installed_pymunk():
    features = support.PYMUNK_SUPPORT.get(pymunk.version, frozenset())
    if "snapshots" in features:
        assert snapshot_support() == (True, f"pymunk {pymunk.version} verified")
    if "fast_io" in features:
        assert physics.FAST_AVAILABLE and physics.FAST
        assert physics.io_path() == f"fast (pymunk {pymunk.version} verified)"


@pytest.mark.parametrize("feature", sorted(support.FEATURES))
def test_an_unlisted_release_is_refused_with_the_verified_ones(feature):
    newest = support.verified(feature)[-1]
    major = int(newest.split(".")[0])
    for version in (f"{major + 1}.0.0", f"{newest}rc1", f"{newest}+local", newest[:3], ""):
        ok, why = support.allowed(feature, version)
        assert not ok
        assert why == (
            f"pymunk {version} is not verified for {support.FEATURES[feature]}; "
            f"verified: {', '.join(support.verified(feature))}"
        )
    assert support.allowed(feature, newest) == (True, f"pymunk {newest} verified")


def test_an_unknown_feature_is_a_key_error():
    with pytest.raises(KeyError, match="unknown engine feature 'warp'"):
        support.verified("warp")


def test_snapshots_on_an_unlisted_release_are_refused(monkeypatch):
    monkeypatch.setattr(pymunk, "version", "7.9.9")
    snapshot_support.cache_clear()
    try:
        ok, why = snapshot_support()
    finally:
        monkeypatch.undo()
        snapshot_support.cache_clear()
    assert not ok and why.startswith("pymunk 7.9.9 is not verified for exact snapshots")


def test_without_numba_s_jit_snapshots_are_refused_in_one_line():
    code = (
        "from shepherd2d.snapshot import snapshot_support; ok, why = snapshot_support(); "
        "print(ok); print(why)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env={**__import__("os").environ, "NUMBA_DISABLE_JIT": "1"},
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [
        "False",
        "exact snapshots need numba's compiled kernels (NUMBA_DISABLE_JIT=1 is set)",
    ]
