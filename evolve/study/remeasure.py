"""The shipped policies on seeds no study used: does their recorded success hold?

:func:`remeasure` runs one policy file's network at its own noise level on new seeds
(from :data:`REMEASURE_BASE`) and compares its recorded held-out success with the new
figure by the z of the difference of two binomial proportions.  The command line is
:mod:`evolve.cli.remeasure` (``evolve-remeasure``, ``python -m evolve.remeasure``).
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import Any

from shepherd2d.metrics import summarise
from shepherd2d.runner import run_episodes
from shepherd2d.scenario import Scenario, load_scenario

REMEASURE_BASE = 5_000_000_000
"""First seed of the re-measurement (training < 1e9, held-out 1e9 + i, validation 2e9 + i,
the calibrated reading's gain 3e9 + i)."""


@dataclasses.dataclass(frozen=True)
class Remeasured:
    """One policy's recorded held-out success, the new figure and the z of the change."""

    recorded: float
    measured: float
    z: float


class RemeasureError(ValueError):
    """A folder or policy file cannot be re-measured; the message is one line naming it."""


_LEVEL_NAME = re.compile(r"^noise-([0-9]+(?:\.[0-9]+)?)\.pt$")
"""The name of a policy a sweep ships: ``noise-LEVEL.pt``."""


def policy_files(folder: Path) -> list[Path]:
    """The ``noise-*.pt`` files of ``folder``, by noise level; :class:`RemeasureError` for
    one whose name holds no level (``noise-abc.pt``) or that is not a file."""
    found = []
    for path in folder.glob("noise-*.pt"):
        match = _LEVEL_NAME.match(path.name)
        if match is None:
            raise RemeasureError(f"{path}: no noise level in the name (expected noise-LEVEL.pt)")
        if not path.is_file():
            raise RemeasureError(f"{path}: not a file")
        found.append((float(match[1]), path.name, path))
    return [path for _, _, path in sorted(found)]


def recorded_success(policy: Any, where: str) -> float:
    """The held-out success a sweep recorded in a policy's metadata."""
    sweep = policy.metadata.get("sweep")
    value = sweep.get("heldout_success_rate") if isinstance(sweep, dict) else None
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value <= 1:
        raise RemeasureError(
            f"{where}: records no held-out success in [0, 1] (metadata "
            f"sweep.heldout_success_rate: only a sweep's best/noise-*.pt has it)"
        )
    return float(value)


def recorded_scenario(policy: Any, where: str) -> Scenario:
    """The scenario a policy's metadata records (preset, flock, budget, noise, reading)."""
    sc = policy.metadata.get("scenario")
    try:
        base = load_scenario(sc["name"])
        return base.replace(
            n_sheep=sc["n_sheep"],
            max_steps=sc["max_steps"],
            actuation_noise=sc["actuation_noise"],
            perception_noise=sc["perception_noise"],
            model=dataclasses.replace(base.model, noise_model=sc["model"]["noise_model"]),
        )
    except (KeyError, TypeError, ValueError) as exc:  # ScenarioError is a ValueError
        detail = f"missing {exc}" if isinstance(exc, KeyError) else str(exc)
        raise RemeasureError(
            f"{where}: the scenario in its metadata cannot be rebuilt ({detail})"
        ) from None


def remeasure(policy: Any, *, seed: int, episodes: int, where: str = "policy") -> Remeasured:
    """Run a loaded policy (:func:`policies.policy_file.load_policy`) on the scenario its
    metadata records, on ``episodes`` seeds from ``seed``; :class:`RemeasureError` when
    the metadata lacks what is compared (check every file with :func:`recorded_success`
    and :func:`recorded_scenario` before running any)."""
    recorded = recorded_success(policy, where)
    scenario = recorded_scenario(policy, where)
    seeds = list(range(seed, seed + episodes))
    got = summarise(run_episodes(scenario, policy, seeds)[0])["success_rate"]
    se = math.sqrt((recorded * (1 - recorded) + got * (1 - got)) / episodes)
    z = (got - recorded) / se if se > 0 else 0.0
    return Remeasured(recorded=recorded, measured=got, z=z)


__all__ = [
    "REMEASURE_BASE",
    "RemeasureError",
    "Remeasured",
    "policy_files",
    "recorded_scenario",
    "recorded_success",
    "remeasure",
]
