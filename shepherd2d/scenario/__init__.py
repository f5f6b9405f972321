"""Scenarios: presets and TOML files that start from a preset and override it.

A scenario fixes everything about an episode except its seed: paddock, goal,
flock, dogs, noise levels, step budget, model parameters and obstacles.
Validation errors are :class:`ScenarioError` with the file and the field named.

- :mod:`.data`: the :class:`Scenario` data class, the scenarios derived from one, and
  the presets (``debie2021``, ``strombom2014``);
- :mod:`.fields`: the one table of fields (``SCENARIO_FIELDS``) and the one set of value
  readers, for files, ``Scenario.replace`` and the environments' keywords alike;
- :mod:`.reader`: scenario files (TOML) and the shipped examples;
- :mod:`.validation`: whether a scenario is possible (the geometry checks, on shapely).
"""

from __future__ import annotations

from .data import (
    FLOCK_DENSITY_N,
    PRESETS,
    Scenario,
    debie2021,
    default_dog_starts,
    strombom2014,
    strombom_budget,
)
from .fields import (
    FIELD_BY_PATH,
    FLAG_OF_FIELD,
    SCENARIO_FIELDS,
    SCENARIO_KEYWORDS,
    Point,
    ScenarioError,
    ScenarioField,
)
from .reader import example_names, load_scenario, parse_scenario
from .validation import MAX_STEPS, check_obstacle, cut_off, goal_room, too_narrow, validate

__all__ = [
    "FIELD_BY_PATH",
    "FLAG_OF_FIELD",
    "FLOCK_DENSITY_N",
    "MAX_STEPS",
    "PRESETS",
    "SCENARIO_FIELDS",
    "SCENARIO_KEYWORDS",
    "Point",
    "Scenario",
    "ScenarioError",
    "ScenarioField",
    "check_obstacle",
    "cut_off",
    "debie2021",
    "default_dog_starts",
    "example_names",
    "goal_room",
    "load_scenario",
    "parse_scenario",
    "strombom2014",
    "strombom_budget",
    "too_narrow",
    "validate",
]
