"""Scenario files: TOML text that starts from a preset and overrides it.

A file names a ``preset`` (default ``debie2021``), then sets any field of
:data:`~.fields.SCENARIO_FIELDS` in its table (``[flock] count = 30``), model parameters
in ``[model]`` and obstacles in ``[[obstacles]]``.  Every value is read by the readers of
:mod:`.fields`; errors are :class:`ScenarioError` lines naming the file and the field.
"""

from __future__ import annotations

import dataclasses
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from ..obstacles import CircleObstacle, Obstacle, PolygonObstacle, check_appear_at
from ..params import MODEL_FIELDS
from .data import PRESETS, Scenario, default_dog_starts, strombom_budget
from .fields import (
    FILE,
    SCENARIO_FIELDS,
    ScenarioError,
    range_problem,
    read_integer,
    read_number,
    read_parameter,
    read_point,
    read_points,
    read_value,
)
from .validation import MAX_OBSTACLES, validate

_SCHEMA: dict[str, set[str]] = {}
for _field in SCENARIO_FIELDS:
    _table, _key = _field.path.split(".")
    _SCHEMA.setdefault(_table, set()).add(_key)
_OBSTACLE_KEYS = {"kind", "center", "radius", "points", "appear_at"}


def example_names() -> list[str]:
    """Scenario files shipped in the package (usable by name)."""
    folder = resources.files("shepherd2d") / "scenarios"
    return sorted(
        p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
    )


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A preset name, a shipped example name, or a path to a TOML file."""
    text_name = str(name_or_path)
    if text_name in PRESETS:
        return PRESETS[text_name]()
    path = Path(text_name)
    if not path.suffix and text_name in example_names():
        resource = resources.files("shepherd2d") / "scenarios" / f"{text_name}.toml"
        return parse_scenario(resource.read_text(), source=text_name)
    if not path.exists():
        known = ", ".join([*PRESETS, *example_names()])
        raise ScenarioError(
            text_name, "scenario", f"no such preset or file (presets and examples: {known})"
        )
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(text_name, "scenario", f"cannot read file: {exc}") from None
    return parse_scenario(text, source=text_name)


def parse_scenario(text: str, *, source: str) -> Scenario:
    """Parse TOML text into a validated scenario."""
    try:
        data = tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an int of more than 4300 digits
        raise ScenarioError(source, "toml", f"not valid TOML: {exc}") from None
    preset = data.pop("preset", "debie2021")
    if preset not in PRESETS:
        raise ScenarioError(
            source, "preset", f"unknown preset {preset!r} (known: {', '.join(PRESETS)})"
        )
    base = PRESETS[preset]()
    changes: dict[str, Any] = {"name": Path(source).stem or source}
    obstacles_raw = data.pop("obstacles", [])
    model_raw = data.pop("model", {})
    for key, table in data.items():
        if key not in _SCHEMA:
            raise ScenarioError(source, key, "unknown key")
        if not isinstance(table, dict):
            raise ScenarioError(source, key, "expected a table")
        for sub in table:
            if sub not in _SCHEMA[key]:
                raise ScenarioError(source, f"{key}.{sub}", "unknown key")
    for spec in SCENARIO_FIELDS:
        table, key = spec.path.split(".")
        if key in data.get(table, {}):
            changes[spec.attr] = read_value(
                spec.kind, data[table][key], source=source, name=spec.path, notation=FILE
            )
            problem = range_problem(spec, changes[spec.attr])
            if problem is not None:  # now: a count sizes what is derived from it below
                raise ScenarioError(source, spec.path, problem)
    if "n_sheep" in changes and preset == "strombom2014" and "max_steps" not in changes:
        changes["max_steps"] = strombom_budget(changes["n_sheep"])
    if "n_dogs" in changes and "dog_start" not in changes:
        changes["dog_start"] = default_dog_starts(changes["n_dogs"], base.dog_start[0])
    if not isinstance(model_raw, dict):
        raise ScenarioError(source, "model", "expected a table")
    model_changes: dict[str, Any] = {}
    for key, value in model_raw.items():
        if key not in MODEL_FIELDS:
            raise ScenarioError(source, f"model.{key}", "unknown model parameter")
        model_changes[key] = read_parameter(
            getattr(base.model, key), value, source=source, name=f"model.{key}"
        )
    try:
        changes["model"] = dataclasses.replace(base.model, **model_changes)
    except ValueError as exc:
        name, _, message = str(exc).partition(": ")
        raise ScenarioError(source, f"model.{name}", message) from None
    if not isinstance(obstacles_raw, list):
        raise ScenarioError(source, "obstacles", "expected an array of tables [[obstacles]]")
    if len(obstacles_raw) > MAX_OBSTACLES:  # before reading them one by one
        raise ScenarioError(
            source,
            "obstacles",
            f"{len(obstacles_raw)} obstacles, the most allowed is {MAX_OBSTACLES}",
        )
    changes["obstacles"] = tuple(
        _parse_obstacle(source, i, raw) for i, raw in enumerate(obstacles_raw)
    )
    scenario = dataclasses.replace(base, **changes)
    validate(scenario, source=source)
    return scenario


def _parse_obstacle(source: str, index: int, raw: Any) -> Obstacle:
    where = f"obstacles[{index}]"
    if not isinstance(raw, dict):
        raise ScenarioError(source, where, "expected a table")
    for key in raw:
        if key not in _OBSTACLE_KEYS:
            raise ScenarioError(source, f"{where}.{key}", "unknown key")
    appear_at = read_integer(
        raw.get("appear_at", 0), source=source, name=f"{where}.appear_at", notation=FILE
    )
    try:  # the obstacles' own rule, so a file and the API accept the same steps
        appear_at = check_appear_at(appear_at)
    except ValueError as exc:
        raise ScenarioError(
            source, f"{where}.appear_at", str(exc).removeprefix("appear_at: ")
        ) from None
    kind = raw.get("kind")
    if kind == "circle":
        for key in ("points",):
            if key in raw:
                raise ScenarioError(source, f"{where}.{key}", "not used by a circle")
        if "center" not in raw or "radius" not in raw:
            raise ScenarioError(source, where, "a circle needs center and radius")
        center = read_point(raw["center"], source=source, name=f"{where}.center", notation=FILE)
        radius = read_number(raw["radius"], source=source, name=f"{where}.radius", notation=FILE)
        try:
            return CircleObstacle(center=center, radius=radius, appear_at=appear_at)
        except ValueError as exc:  # "radius: must lie in ..." names the key it refuses
            key, _, message = str(exc).partition(": ")
            raise ScenarioError(source, f"{where}.{key}", message) from None
    if kind == "polygon":
        for key in ("center", "radius"):
            if key in raw:
                raise ScenarioError(source, f"{where}.{key}", "not used by a polygon")
        if "points" not in raw:
            raise ScenarioError(source, where, "a polygon needs points")
        pts = read_points(raw["points"], source=source, name=f"{where}.points", notation=FILE)
        try:
            return PolygonObstacle(points=pts, appear_at=appear_at)
        except ValueError as exc:
            raise ScenarioError(
                source, f"{where}.points", str(exc).removeprefix("points: ")
            ) from None
    raise ScenarioError(source, f"{where}.kind", f"expected 'circle' or 'polygon', got {kind!r}")
