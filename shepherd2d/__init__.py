"""shepherd2d: a physics-based 2D swarm-shepherding testbed on pymunk.

Data flows one way: scenario -> world -> observe -> policy decides -> behaviours ->
forces -> physics step -> metrics.
"""

from __future__ import annotations

import gymnasium as gym

from .observation import Decision, Observation
from .obstacles import CircleObstacle, PolygonObstacle
from .params import ModelParams
from .runner import Trace, run_episodes, run_world
from .scenario import Scenario, ScenarioError, load_scenario
from .world import BEHAVIOURS, EpisodeMetrics, World

__version__ = "0.1.0"

from .env import ShepherdEnv

if "Shepherd2D-v0" not in gym.registry:
    gym.register(id="Shepherd2D-v0", entry_point="shepherd2d.env:ShepherdEnv")

__all__ = [
    "BEHAVIOURS",
    "CircleObstacle",
    "Decision",
    "EpisodeMetrics",
    "ModelParams",
    "Observation",
    "PolygonObstacle",
    "Scenario",
    "ScenarioError",
    "ShepherdEnv",
    "Trace",
    "World",
    "load_scenario",
    "run_episodes",
    "run_world",
]
