"""shepherd2d: a physics-based 2D swarm-shepherding testbed on pymunk.

Data flows one way: scenario -> world -> observe -> policy decides -> behaviours ->
forces -> physics step -> metrics.

The names below are loaded on first use, so ``import shepherd2d`` (and the
``policies`` package, which needs only :mod:`shepherd2d.observation`) stays cheap:
no numba, pymunk or gymnasium until a world or environment is built.
``Shepherd2D-v0`` is registered with Gymnasium when Gymnasium is already imported,
on ``gymnasium.make("shepherd2d:Shepherd2D-v0")``, and when :mod:`shepherd2d.env`
is imported.
"""

from __future__ import annotations

import importlib
import sys
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_EXPORTS = {
    "BEHAVIOURS": "observation",
    "COLLECT": "observation",
    "DRIVE": "observation",
    "REST": "observation",
    "Decision": "observation",
    "Observation": "observation",
    "Policy": "observation",
    "CircleObstacle": "obstacles",
    "PolygonObstacle": "obstacles",
    "ModelParams": "params",
    "Scenario": "scenario",
    "ScenarioError": "scenario",
    "load_scenario": "scenario",
    "EpisodeMetrics": "metrics",
    "summarise": "metrics",
    "World": "world",
    "Trace": "runner",
    "run_episodes": "runner",
    "run_world": "runner",
    "ShepherdEnv": "env",
}

__all__ = [
    "BEHAVIOURS",
    "COLLECT",
    "DRIVE",
    "REST",
    "CircleObstacle",
    "Decision",
    "EpisodeMetrics",
    "ModelParams",
    "Observation",
    "Policy",
    "PolygonObstacle",
    "Scenario",
    "ScenarioError",
    "ShepherdEnv",
    "Trace",
    "World",
    "load_scenario",
    "register_env",
    "run_episodes",
    "run_world",
    "summarise",
]

if TYPE_CHECKING:
    from .env import ShepherdEnv
    from .metrics import EpisodeMetrics, summarise
    from .observation import BEHAVIOURS, COLLECT, DRIVE, REST, Decision, Observation, Policy
    from .obstacles import CircleObstacle, PolygonObstacle
    from .params import ModelParams
    from .runner import Trace, run_episodes, run_world
    from .scenario import Scenario, ScenarioError, load_scenario
    from .world import World


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'shepherd2d' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])


def register_env() -> None:
    """Register ``Shepherd2D-v0`` with Gymnasium (idempotent)."""
    import gymnasium as gym

    if "Shepherd2D-v0" not in gym.registry:
        gym.register(id="Shepherd2D-v0", entry_point="shepherd2d.env:ShepherdEnv")


if "gymnasium" in sys.modules:
    register_env()
