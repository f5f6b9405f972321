"""Scenarios: presets and TOML files that start from a preset and override it.

A scenario fixes everything about an episode except its seed: paddock, goal,
flock, dogs, noise levels, step budget, model parameters and obstacles.
Validation errors are :class:`ScenarioError` with the file and the field named.

- :mod:`.data`: the :class:`Scenario` data class, the scenarios derived from one, and
  the presets (``debie2021``, ``strombom2014``);
- :mod:`.fields`: the one table of fields (``SCENARIO_FIELDS``, each number with its
  range) and the one set of value readers, for files, ``Scenario.replace`` and the
  environments' keywords alike;
- :mod:`.budget`: what a batch of episodes and a command may cost (the sizes multiplied);
- :mod:`.reader`: scenario files (TOML) and the shipped examples;
- :mod:`.validation`: whether a scenario is possible (the geometry checks, on shapely).
"""

from __future__ import annotations

from .budget import (
    EPISODES,
    MAX_BATCH_BYTES,
    MAX_BODY_STEPS,
    MAX_EPISODES,
    batch_bytes,
    batch_problem,
    body_steps,
    work_problem,
)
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
    MAX_DOGS,
    MAX_PADDOCK,
    MAX_SHEEP,
    MAX_STEPS,
    MIN_PADDOCK,
    RANGE_OF_ATTR,
    SCENARIO_FIELDS,
    SCENARIO_KEYWORDS,
    Point,
    ScenarioError,
    ScenarioField,
    range_problem,
)
from .reader import example_names, load_scenario, parse_scenario
from .validation import (
    OBSTACLE_MARGIN,
    check_fields,
    check_obstacle,
    cut_off,
    goal_room,
    too_narrow,
    validate,
)

__all__ = [
    "EPISODES",
    "FIELD_BY_PATH",
    "FLAG_OF_FIELD",
    "FLOCK_DENSITY_N",
    "MAX_BATCH_BYTES",
    "MAX_BODY_STEPS",
    "MAX_DOGS",
    "MAX_EPISODES",
    "MAX_PADDOCK",
    "MAX_SHEEP",
    "MAX_STEPS",
    "MIN_PADDOCK",
    "OBSTACLE_MARGIN",
    "PRESETS",
    "RANGE_OF_ATTR",
    "SCENARIO_FIELDS",
    "SCENARIO_KEYWORDS",
    "Point",
    "Scenario",
    "ScenarioError",
    "ScenarioField",
    "batch_bytes",
    "batch_problem",
    "body_steps",
    "check_fields",
    "check_obstacle",
    "cut_off",
    "debie2021",
    "default_dog_starts",
    "example_names",
    "goal_room",
    "load_scenario",
    "parse_scenario",
    "range_problem",
    "strombom2014",
    "strombom_budget",
    "too_narrow",
    "validate",
    "work_problem",
]
