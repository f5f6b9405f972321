"""What one batch of episodes and one command may cost: the bounds on sizes multiplied.

The fields' own ranges (:data:`.fields.SCENARIO_FIELDS`) bound each size alone; these bound
their products, which is what memory and time grow with:

- a batch (one :class:`~shepherd2d.world.World`, K episodes advanced together) holds every
  episode's pymunk space, bodies and the dogs' views of the flock at once:
  :func:`batch_bytes` estimates it, :data:`MAX_BATCH_BYTES` bounds it;
- a command simulates at most :data:`MAX_BODY_STEPS` body-steps (episodes x step budget x
  bodies, every episode counted at its whole budget: the worst case, no early success).

The world refuses a batch above the bound (a ``ValueError`` naming ``seeds``); the command
lines check their largest batch and their whole work with :func:`batch_problem` and
:func:`work_problem` before anything is built or written.
"""

from __future__ import annotations

from ..params import Range

MAX_EPISODES = 100_000
"""Most episodes one command runs in one batch (and at most in one setting of a count of
episodes); :data:`MAX_BATCH_BYTES` may allow fewer for a large flock."""
EPISODES = Range(1, MAX_EPISODES)
"""Valid episode counts."""

EPISODE_BYTES = 256 * 1024
"""Memory of one episode besides its bodies (its pymunk space and per-episode arrays):
measured 215-300 KB."""
BODY_BYTES = 5 * 1024
"""Memory per body (sheep or dog) of one episode: measured 3.6-4.4 KB."""
PAIR_BYTES = 128
"""Memory per (dog, sheep) pair of one episode (each dog's noisy view of every sheep, its
copy in the observation, the kernels' scratch): measured ~105 B."""
MAX_BATCH_BYTES = 4 * 2**30
"""Largest estimated memory of one batch: 4 GiB, so a batch fits a 16 GB machine beside
the rest of it; about 11,000 episodes of 20 sheep, or 8 of the largest flock."""

MAX_BODY_STEPS = 10**12
"""Most body-steps (episodes x step budget x bodies) one command may simulate: about six
days of one core at the benchmark's 0.5 us per sheep-step, and some forty times the paper's
whole sweep (11 levels x 10 runs x ~5,000 episodes x 2,000 steps x 21 bodies, ~2.5e10), so
no experiment is refused, only sizes that could never finish."""


def batch_bytes(episodes: int, n_sheep: int, n_dogs: int) -> int:
    """Estimated memory (bytes) of a batch of ``episodes`` episodes of ``n_sheep`` sheep and
    ``n_dogs`` dogs (within some 20 % of what was measured)."""
    per_episode = EPISODE_BYTES + BODY_BYTES * (n_sheep + n_dogs) + PAIR_BYTES * n_dogs * n_sheep
    return episodes * per_episode


def _gb(n: float) -> str:
    return f"{n / 1e9:.3g} GB"


def batch_problem(episodes: int, n_sheep: int, n_dogs: int) -> str | None:
    """Why a batch is too large (one line, without a field name), or None."""
    need = batch_bytes(episodes, n_sheep, n_dogs)
    if need <= MAX_BATCH_BYTES:
        return None
    dogs = "1 dog" if n_dogs == 1 else f"{n_dogs} dogs"
    return (
        f"{episodes} episodes of {n_sheep} sheep and {dogs} in one batch need about "
        f"{_gb(need)}, more than the {_gb(MAX_BATCH_BYTES)} a batch may use"
    )


def body_steps(episodes: int, max_steps: int, n_sheep: int, n_dogs: int) -> int:
    """Body-steps of ``episodes`` episodes run to their whole step budget."""
    return episodes * max_steps * (n_sheep + n_dogs)


def work_problem(total: int) -> str | None:
    """Why ``total`` body-steps are too many for one command (one line), or None."""
    if total <= MAX_BODY_STEPS:
        return None
    return (
        f"up to {total:.3g} body-steps (episodes x step budget x bodies), more than the "
        f"{MAX_BODY_STEPS:.0e} one command may simulate (about six days of one core)"
    )


__all__ = [
    "BODY_BYTES",
    "EPISODES",
    "EPISODE_BYTES",
    "MAX_BATCH_BYTES",
    "MAX_BODY_STEPS",
    "MAX_EPISODES",
    "PAIR_BYTES",
    "batch_bytes",
    "batch_problem",
    "body_steps",
    "work_problem",
]
