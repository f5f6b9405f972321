"""Model parameters: Table I of the paper plus what the paper leaves implicit.

Every field is documented where it is declared; ``docs/MODEL.md`` explains the
choices behind the defaults (MODEL_NOTES points 1-9).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Literal

NoiseModel = Literal["influence", "literal", "heading", "displacement"]
NOISE_MODELS: tuple[str, ...] = ("influence", "literal", "heading", "displacement")


@dataclass(frozen=True)
class ModelParams:
    """Strombom sheep/dog rules, body sizes and noise interpretation."""

    r_s: float = 65.0
    """Dog detection distance: a sheep reacts to a dog closer than this (m)."""
    r_a: float = 2.0
    """Sheep-sheep interaction distance R^a_pipi (m)."""
    rho_a: float = 2.0
    """Relative strength of repulsion from other sheep closer than r_a."""
    c: float = 1.05
    """Relative strength of attraction to the centre of the n nearest neighbours."""
    rho_s: float = 1.0
    """Relative strength of repulsion from the dog."""
    h: float = 0.5
    """Relative strength of proceeding in the previous direction (inertia)."""
    e: float = 0.3
    """Relative strength of angular noise, for sheep and dog."""
    delta: float = 1.0
    """Sheep step length per time step (m)."""
    delta_s: float = 1.5
    """Dog step length per time step (m)."""
    p_graze: float = 0.05
    """Probability per step that a grazing sheep (no dog within r_s) takes a random step."""
    n_neighbours: int = 0
    """Neighbours in the attraction term; 0 means N-1 (every other sheep)."""
    graze_repulsion: bool = True
    """Whether r_a repulsion still acts on grazing sheep (MODEL_NOTES: not settled)."""
    stop_factor: float = 3.0
    """The dog holds still while any (perceived) sheep is within stop_factor * r_a of it."""
    collect_offset_factor: float = 1.0
    """Collecting point lies collect_offset_factor * r_a behind the straggler, away from the GCM."""
    drive_offset_factor: float = 1.0
    """Driving point lies drive_offset_factor * r_a * sqrt(N) behind the GCM, away from the goal."""
    f_n_factor: float = 1.0
    """Clustering threshold f_N = f_n_factor * r_a * N^(2/3) (Eq. 2/4, R1 in the paper)."""
    sheep_radius: float = 0.5
    """Physical radius of a sheep body (m); below r_a / 2 so repulsion acts before contact."""
    dog_radius: float = 0.75
    """Physical radius of a dog body (m)."""
    sheep_mass: float = 1.0
    """Mass of a sheep body (kg); only ratios matter in collisions."""
    dog_mass: float = 10.0
    """Mass of a dog body (kg); heavier than a sheep so a resting dog is hard to shove."""
    noise_model: NoiseModel = "displacement"
    """Reading of Eqs. 15-16 (MODEL_NOTES point 6): "displacement" (default), "literal",
    "heading" or "influence"; see docs/MODEL.md."""
    noise_gain: float = 1.0
    """Non-literal readings: noise sd = noise_gain * Act relative to a unit heading."""
    perception_scale: float = 1.0
    """Perception noise sd = level * perception_scale * f_N (m)."""
    max_substep_travel: float = 1.5
    """Physics sub-steps are added until no body travels further than this per sub-step (m);
    below half the thinnest obstacle (MIN_OBSTACLE_SIZE = 4 m), so nothing tunnels."""
    solver_iterations: int = 10
    """Chipmunk solver iterations per sub-step."""

    def __post_init__(self) -> None:
        for name in (
            "r_s",
            "r_a",
            "delta",
            "delta_s",
            "sheep_radius",
            "dog_radius",
            "sheep_mass",
            "dog_mass",
            "max_substep_travel",
            "f_n_factor",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: must be a positive number, got {value!r}")
        for name in (
            "rho_a",
            "c",
            "rho_s",
            "h",
            "e",
            "stop_factor",
            "collect_offset_factor",
            "drive_offset_factor",
            "perception_scale",
            "noise_gain",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}: must be a non-negative number, got {value!r}")
        if not 0.0 <= self.p_graze <= 1.0:
            raise ValueError(f"p_graze: must lie in [0, 1], got {self.p_graze!r}")
        if not isinstance(self.n_neighbours, int) or self.n_neighbours < 0:
            raise ValueError(f"n_neighbours: must be an integer >= 0, got {self.n_neighbours!r}")
        if self.noise_model not in NOISE_MODELS:
            raise ValueError(
                f"noise_model: must be one of {', '.join(NOISE_MODELS)}, got {self.noise_model!r}"
            )
        if not isinstance(self.solver_iterations, int) or self.solver_iterations < 1:
            raise ValueError(
                f"solver_iterations: must be an integer >= 1, got {self.solver_iterations!r}"
            )

    def f_n(self, n_sheep: int) -> float:
        """Clustering radius f_N = r_a * N^(2/3) (the paper's R1)."""
        return self.f_n_factor * self.r_a * n_sheep ** (2.0 / 3.0)

    def noise_lambda(self, level: float, n_sheep: int) -> float:
        """Eq. 16: lambda = Act * 3 * R1 with R1 = f_N."""
        return level * 3.0 * self.f_n(n_sheep)


MODEL_FIELDS: dict[str, type] = {f.name: f.type for f in fields(ModelParams)}  # type: ignore[misc]
