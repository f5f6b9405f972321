"""shepherd2d: a physics-based 2D swarm-shepherding testbed on pymunk.

Data flows one way: scenario -> world -> observe -> policy decides -> behaviours ->
forces -> physics step -> metrics.

The names below are loaded on first use, so ``import shepherd2d`` (and the
``policies`` package, which needs only :mod:`shepherd2d.observation`) stays cheap:
no numba, pymunk or gymnasium until a world or environment is built.
``Shepherd2D-v0`` is registered with Gymnasium as soon as both are imported, in either
order: at once if Gymnasium is already loaded, otherwise right after Gymnasium's own
import (a one-shot import hook), so ``import shepherd2d`` alone never loads Gymnasium.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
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
    "ShepherdEnv": "envs.single",
    "ShepherdVectorEnv": "envs.vector",
    "ShepherdParallelEnv": "envs.parallel",
    "parallel_env": "envs.parallel",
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
    "ShepherdParallelEnv",
    "ShepherdVectorEnv",
    "Trace",
    "World",
    "load_scenario",
    "parallel_env",
    "register_env",
    "run_episodes",
    "run_world",
    "summarise",
]

if TYPE_CHECKING:
    from .envs.parallel import ShepherdParallelEnv, parallel_env
    from .envs.single import ShepherdEnv
    from .envs.vector import ShepherdVectorEnv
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
    """Register ``Shepherd2D-v0`` with Gymnasium (idempotent).  The one registration:
    called below, at once or by the import hook, and never by the env modules."""
    import gymnasium as gym

    if "Shepherd2D-v0" not in gym.registry:
        # The package root's public names, not the modules behind them (shepherd2d.envs),
        # so the registration does not depend on where the classes live.
        gym.register(
            id="Shepherd2D-v0",
            entry_point="shepherd2d:ShepherdEnv",
            vector_entry_point="shepherd2d:ShepherdVectorEnv",
        )


class _ThenRegister(importlib.abc.Loader):
    """Gymnasium's own loader, registering ``Shepherd2D-v0`` once the module has run."""

    def __init__(self, loader: importlib.abc.Loader) -> None:
        self._loader = loader

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> Any:
        return self._loader.create_module(spec)

    def exec_module(self, module: Any) -> None:
        self._loader.exec_module(module)
        register_env()

    def __getattr__(self, name: str) -> Any:  # resource readers and the like
        return getattr(self._loader, name)


class _RegisterWhenGymnasiumLoads(importlib.abc.MetaPathFinder):
    """Finds nothing itself: wraps the loader of the first ``import gymnasium``."""

    def find_spec(self, name: str, path: Any, target: Any = None) -> Any:
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)  # one shot, and no recursion below
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is not None and spec.loader is not None:
            spec.loader = _ThenRegister(spec.loader)
        return spec


if "gymnasium" in sys.modules:
    register_env()
elif not any(isinstance(f, _RegisterWhenGymnasiumLoads) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterWhenGymnasiumLoads())
