"""Which pymunk releases the engine room's private paths were verified on: the one table.

Two features reach past pymunk's public API, and each runs only on the releases listed for
it here (anything else gets the public path, or a one-line refusal, with the reason):

* ``fast_io``: bulk body I/O and the compiled physics step through pymunk's private cffi
  objects (:mod:`.bulk_io`), verified by running it against the public API bit for bit
  (``tests/shepherd2d/test_physics_io.py`` with that release first on ``PYTHONPATH``);
* ``snapshots``: exact snapshots, which read and write Chipmunk's structs at the offsets of
  :mod:`.layout`, verified by ``python -m shepherd2d._engine --check`` (every declared
  field against the binary's debug information) and the snapshot tests.

Adding a release is the upgrade checklist of docs/design.md ("Upgrading pymunk").
"""

from __future__ import annotations

FEATURES: dict[str, str] = {
    "fast_io": "the fast physics I/O path",
    "snapshots": "exact snapshots",
}
"""Each feature and how a message names it."""

PYMUNK_SUPPORT: dict[str, frozenset[str]] = {
    "7.1.0": frozenset({"fast_io"}),
    "7.2.0": frozenset({"fast_io"}),
    "7.3.1": frozenset({"fast_io"}),
    "7.4.0": frozenset({"fast_io", "snapshots"}),
}
"""pymunk version -> the features verified on it."""

PINNED_PYMUNK = "7.4.0"
"""The release the project installs (``constraints.txt``) and CI runs: every feature must
work on it, so the tests fail (never skip) when one does not."""


def verified(feature: str) -> tuple[str, ...]:
    """The pymunk versions ``feature`` was verified on, oldest first."""
    if feature not in FEATURES:
        raise KeyError(f"unknown engine feature {feature!r}; known: {', '.join(FEATURES)}")
    return tuple(v for v, features in PYMUNK_SUPPORT.items() if feature in features)


def allowed(feature: str, version: str) -> tuple[bool, str]:
    """Whether ``feature`` may run on pymunk ``version``, and why, in a few words.

    Pure, so that the rule can be tested for versions other than the installed one."""
    releases = verified(feature)
    if version in releases:
        return True, f"pymunk {version} verified"
    return False, (
        f"pymunk {version} is not verified for {FEATURES[feature]}; verified: {', '.join(releases)}"
    )
