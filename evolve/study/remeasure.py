"""The shipped policies on seeds no study used: does their recorded success hold?

:func:`remeasure` runs one policy file's network at its own noise level on new seeds
(from :data:`REMEASURE_BASE`) and compares its recorded held-out success with the new
figure by the z of the difference of two binomial proportions.  The command line is
:mod:`evolve.cli.remeasure` (``evolve-remeasure``, ``python -m evolve.remeasure``).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from shepherd2d.metrics import summarise
from shepherd2d.runner import run_episodes
from shepherd2d.scenario import load_scenario

REMEASURE_BASE = 5_000_000_000
"""First seed of the re-measurement (training < 1e9, held-out 1e9 + i, validation 2e9 + i,
the calibrated reading's gain 3e9 + i)."""


@dataclasses.dataclass(frozen=True)
class Remeasured:
    """One policy's recorded held-out success, the new figure and the z of the change."""

    recorded: float
    measured: float
    z: float


def policy_files(folder: Path) -> list[Path]:
    """The ``noise-*.pt`` files of ``folder``, by noise level."""
    return sorted(folder.glob("noise-*.pt"), key=lambda f: float(f.stem.split("-")[1]))


def remeasure(policy: Any, *, seed: int, episodes: int) -> Remeasured:
    """Run a loaded policy (:func:`policies.policy_file.load_policy`) on the scenario its
    metadata records, on ``episodes`` seeds from ``seed``."""
    meta = policy.metadata
    recorded = meta["sweep"]["heldout_success_rate"]
    sc = meta["scenario"]
    base = load_scenario(sc["name"])
    scenario = base.replace(
        n_sheep=sc["n_sheep"],
        max_steps=sc["max_steps"],
        actuation_noise=sc["actuation_noise"],
        perception_noise=sc["perception_noise"],
        model=dataclasses.replace(base.model, noise_model=sc["model"]["noise_model"]),
    )
    seeds = list(range(seed, seed + episodes))
    got = summarise(run_episodes(scenario, policy, seeds)[0])["success_rate"]
    se = math.sqrt((recorded * (1 - recorded) + got * (1 - got)) / episodes)
    z = (got - recorded) / se if se > 0 else 0.0
    return Remeasured(recorded=recorded, measured=got, z=z)


__all__ = ["REMEASURE_BASE", "Remeasured", "policy_files", "remeasure"]
