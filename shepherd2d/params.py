"""Model parameters: Table I of the paper plus what the paper leaves implicit.

Every field is documented where it is declared; ``docs/MODEL.md`` explains the
choices behind the defaults (MODEL_NOTES points 1-9).
"""

from __future__ import annotations

import math
import reprlib
from dataclasses import dataclass, fields
from typing import Any, Literal, NamedTuple

NoiseModel = Literal["influence", "literal", "heading", "displacement", "calibrated"]
NOISE_MODELS: tuple[str, ...] = ("influence", "literal", "heading", "displacement", "calibrated")
CALIBRATED_GAIN = 0.04
"""The gain of the "calibrated" reading, fitted on the calibration seeds 3e9 + i with
``python -m shepherd2d calibrate --fit-gain ...`` (docs/MODEL.md, "The calibrated reading")."""
MAX_SUBSTEP_TRAVEL = 2.0
"""Largest allowed ``max_substep_travel`` (m): half the thinnest obstacle accepted
(``obstacles.MIN_OBSTACLE_SIZE`` = 4 m), so no body crosses one within a sub-step."""


def number_text(value: float) -> str:
    """A bound as messages and docs write it: ints in full (``10000000``), floats by
    ``:g`` (``0.05``, ``1e+06``)."""
    return str(value) if isinstance(value, int) else f"{value:g}"


def shown(value: Any) -> str:
    """``value`` as a refusal shows it, short (:func:`reprlib.repr`), and never failing:
    an int of more than 4300 digits has no ``repr`` in Python 3.11+."""
    try:
        return reprlib.repr(value)
    except ValueError:
        return f"an integer of {value.bit_length()} bits"


class Range(NamedTuple):
    """The valid values of one number: ``[low, high]`` (``(low, high]`` when ``low_open``),
    always finite.  The one kind of bound every layer states its numbers with (the model
    parameters here, the scenario fields' table, the evolution settings, the command
    lines' own numbers), so a value is judged, and its refusal worded, the same way
    wherever it comes from."""

    low: float
    high: float
    low_open: bool = False

    @property
    def text(self) -> str:
        """``[1, 100000]`` or ``(0, 10]``."""
        opening = "(" if self.low_open else "["
        return f"{opening}{number_text(self.low)}, {number_text(self.high)}]"

    def holds(self, value: Any) -> bool:
        """Whether ``value`` (a real number) lies in the range; NaN and infinities never do."""
        try:
            number = float(value)
        except (TypeError, ValueError, OverflowError):  # OverflowError: an int beyond floats
            return False
        if not math.isfinite(number):
            return False
        # Whole numbers are compared exactly: 10**17 + 1 is not 10**17 as a float.
        v = value if isinstance(value, int) and not isinstance(value, bool) else number
        below = v <= self.low if self.low_open else v < self.low
        return not below and v <= self.high

    def refusal(self, value: Any) -> str | None:
        """Why ``value`` is refused (``must lie in [1, 100000], got 0``), or None."""
        if self.holds(value):
            return None
        return f"must lie in {self.text}, got {shown(value)}"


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
    "heading", "influence" or "calibrated"; see docs/MODEL.md."""
    noise_gain: float = 1.0
    """displacement, heading, influence: noise sd = noise_gain * Act relative to a unit heading."""
    calibrated_gain: float = CALIBRATED_GAIN
    """calibrated: lambda = calibrated_gain * Act * 3 * R1 metres, Eq. 15's literal form scaled
    down (docs/MODEL.md, "The calibrated reading")."""
    perception_scale: float = 1.0
    """Perception noise sd = level * perception_scale * f_N (m)."""
    max_substep_travel: float = 1.5
    """Physics sub-steps are added until no body travels further than this per sub-step (m);
    below half the thinnest obstacle (MIN_OBSTACLE_SIZE = 4 m), so nothing tunnels."""
    solver_iterations: int = 10
    """Chipmunk solver iterations per sub-step."""
    route: bool = True
    """Whether the dogs drive (and collect) along the flock's route around obstacles
    (:mod:`shepherd2d.route`); false: straight at the goal, as in open ground."""
    route_clearance_factor: float = 1.0
    """The route keeps c = route_clearance_factor * f_N from obstacles (the flock's radius)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "noise_model":
                if value not in NOISE_MODELS:
                    raise ValueError(
                        f"noise_model: must be one of {', '.join(NOISE_MODELS)}, got {value!r}"
                    )
                continue
            kind = type(f.default)
            if kind is bool:
                if not isinstance(value, bool):
                    raise ValueError(f"{f.name}: must be true or false, got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{f.name}: must be a number, got {value!r}")
            if kind is int and not isinstance(value, int):
                raise ValueError(f"{f.name}: must be a whole number, got {value!r}")
            problem = RANGES[f.name].refusal(value)
            if problem is not None:
                raise ValueError(f"{f.name}: {problem}")
        if self.sheep_radius > self.r_a / 2:
            raise ValueError(
                f"sheep_radius: must be at most r_a / 2 = {self.r_a / 2:g} (repulsion must act "
                f"before bodies touch), got {self.sheep_radius!r}"
            )

    def f_n(self, n_sheep: int) -> float:
        """Clustering radius f_N = r_a * N^(2/3) (the paper's R1)."""
        return self.f_n_factor * self.r_a * n_sheep ** (2.0 / 3.0)

    def noise_lambda(self, level: float, n_sheep: int) -> float:
        """Eq. 16: lambda = Act * 3 * R1 with R1 = f_N."""
        return level * 3.0 * self.f_n(n_sheep)


RANGES: dict[str, Range] = {
    # field: Range(low, high, low end open); every value must be finite
    "r_s": Range(0.0, 1e4, True),
    "r_a": Range(0.0, 100.0, True),
    "rho_a": Range(0.0, 100.0),
    "c": Range(0.0, 100.0),
    "rho_s": Range(0.0, 100.0),
    "h": Range(0.0, 100.0),
    "e": Range(0.0, 100.0),
    "delta": Range(0.0, 50.0, True),
    "delta_s": Range(0.0, 50.0, True),
    "p_graze": Range(0.0, 1.0),
    "n_neighbours": Range(0, 100_000),
    "stop_factor": Range(0.0, 100.0),
    "collect_offset_factor": Range(0.0, 100.0),
    "drive_offset_factor": Range(0.0, 100.0),
    "f_n_factor": Range(0.0, 100.0, True),
    "sheep_radius": Range(0.0, 50.0, True),
    "dog_radius": Range(0.0, 50.0, True),
    "sheep_mass": Range(0.0, 1e6, True),
    "dog_mass": Range(0.0, 1e6, True),
    "noise_gain": Range(0.0, 100.0),
    "calibrated_gain": Range(0.0, 1.0),
    "perception_scale": Range(0.0, 100.0),
    "max_substep_travel": Range(0.05, MAX_SUBSTEP_TRAVEL),
    "solver_iterations": Range(1, 100),
    "route_clearance_factor": Range(0.0, 100.0),
}
"""Valid range of every numeric field (docs/MODEL.md, "Parameter ranges").  The bounds
keep the simulation finite and physical: no more than ~1000 sub-steps per step, nothing
that tunnels through the thinnest obstacle, forces and sizes within a few orders of
magnitude of Table I."""

MODEL_FIELDS: dict[str, type] = {f.name: f.type for f in fields(ModelParams)}  # type: ignore[misc]
