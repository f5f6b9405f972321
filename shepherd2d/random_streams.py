"""Per-episode random streams for the compiled kernels (SplitMix64).

Each episode k owns one 64-bit state ``rng[k]``; every random number an episode uses
is drawn from it in a fixed order (perception, then dogs, then sheep), so an
episode's trajectory does not depend on which other episodes share its batch.
"""

from __future__ import annotations

import math

import numpy as np

from .compiled import jit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0


@jit(inline="always")
def uniform(rng: np.ndarray, k: int) -> float:
    """SplitMix64 step of stream k, as a double in [0, 1)."""
    rng[k] += _GOLDEN
    z = rng[k]
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    z = z ^ (z >> _S31)
    return float(z >> _S11) * _INV53


@jit(inline="always")
def normal_pair(rng: np.ndarray, k: int) -> tuple[float, float]:
    """Two independent standard normals (Box-Muller)."""
    u1 = 1.0 - uniform(rng, k)
    u2 = uniform(rng, k)
    radius = math.sqrt(-2.0 * math.log(u1))
    return radius * math.cos(2.0 * math.pi * u2), radius * math.sin(2.0 * math.pi * u2)


@jit(inline="always")
def unit_random(rng: np.ndarray, k: int) -> tuple[float, float]:
    """A uniformly random unit vector."""
    angle = 2.0 * math.pi * uniform(rng, k)
    return math.cos(angle), math.sin(angle)
