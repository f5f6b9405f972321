"""Random scenario files and random API calls: a clean result or a documented error, never
a traceback, a hang or a crash (seeded: hypothesis runs derandomized, bounded examples)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shepherd2d.cli import main
from shepherd2d.observation import Decision
from shepherd2d.obstacles import CircleObstacle, PolygonObstacle
from shepherd2d.params import MODEL_FIELDS
from shepherd2d.scenario import SCENARIO_FIELDS, Scenario, ScenarioError, parse_scenario
from shepherd2d.world import World

FUZZ = settings(
    max_examples=120,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

numbers = st.one_of(
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([0, 1, 2, 20, 0.5, 30.0, 500.0, -1.0, 1e300]),
)
scalars = st.one_of(numbers, st.booleans(), st.text(max_size=5))
points = st.lists(numbers, min_size=0, max_size=3)
values = st.one_of(scalars, points, st.lists(points, max_size=5))


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    return "[" + ", ".join(toml_value(x) for x in v) + "]"


@st.composite
def scenario_documents(draw: Any) -> str:
    lines = []
    if draw(st.booleans()):
        lines.append(
            f"preset = {toml_value(draw(st.sampled_from(['debie2021', 'strombom2014', 'x'])))}"
        )
    tables: dict[str, list[str]] = {}
    for spec in draw(st.lists(st.sampled_from(SCENARIO_FIELDS), max_size=5, unique=True)):
        table, key = spec.path.split(".")
        tables.setdefault(table, []).append(f"{key} = {toml_value(draw(values))}")
    if draw(st.booleans()):
        tables["bogus"] = ["x = 1"]
    for name in draw(st.lists(st.sampled_from(sorted(MODEL_FIELDS)), max_size=3, unique=True)):
        tables.setdefault("model", []).append(f"{name} = {toml_value(draw(values))}")
    for table, rows in tables.items():
        lines.append(f"[{table}]")
        lines.extend(rows)
    for _ in range(draw(st.integers(0, 3))):
        kind = draw(st.sampled_from(["circle", "polygon", "blob"]))
        lines.append("[[obstacles]]")
        lines.append(f'kind = "{kind}"')
        if kind == "circle" or draw(st.booleans()):
            lines.append(f"center = {toml_value(draw(points))}")
            lines.append(f"radius = {toml_value(draw(numbers))}")
        if kind == "polygon" or draw(st.booleans()):
            pts = draw(
                st.lists(
                    st.tuples(st.floats(-50, 550, width=32), st.floats(-50, 550, width=32)),
                    max_size=8,
                )
            )
            lines.append(f"points = {toml_value([list(p) for p in pts])}")
        if draw(st.booleans()):
            lines.append(f"appear_at = {toml_value(draw(numbers))}")
    if draw(st.booleans()):
        lines.append(draw(st.sampled_from(["[goal", "x = = 1", "[[flock]]\ncount = 1"])))
    return "\n".join(lines) + "\n"


@FUZZ
@given(scenario_documents())
def test_random_scenario_files_parse_or_fail_with_one_scenario_error(text):
    try:
        scenario = parse_scenario(text, source="fuzz.toml")
    except ScenarioError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("fuzz.toml: ")
    else:
        assert isinstance(scenario, Scenario)


@pytest.mark.slow
@FUZZ
@given(scenario_documents())
def test_random_scenario_files_on_the_command_line(tmp_path_factory, capsys, text):
    path = Path(tmp_path_factory.mktemp("fuzz")) / "s.toml"
    path.write_text(text)
    code = main(["episode", "--scenario", str(path), "--max-steps", "3", "--no-progress"])
    err = capsys.readouterr().err
    assert code in (0, 2)
    if code == 2:
        assert err.count("\n") == 1 and "Traceback" not in err


decision_arrays = st.one_of(
    st.integers(-3, 30),
    st.sampled_from([1.7, "1", None, 10**8, -(10**8), True]),
)


@st.composite
def api_calls(draw: Any) -> list[tuple[str, Any]]:
    calls = []
    for _ in range(draw(st.integers(1, 12))):
        kind = draw(st.sampled_from(["step", "step", "step", "add", "remove", "set_state"]))
        if kind == "step":
            shape = draw(st.sampled_from([(2, 1), (2, 1), (1, 1), (2, 2)]))
            behaviour = np.full(shape, draw(decision_arrays), dtype=object)
            collect = draw(st.one_of(st.none(), decision_arrays))
            calls.append(("step", (behaviour, collect, shape)))
        elif kind == "add":
            if draw(st.booleans()):
                center = (draw(numbers), draw(numbers))
                calls.append(("add", ("circle", center, draw(numbers))))
            else:
                x, y = draw(st.floats(-100, 600)), draw(st.floats(-100, 600))
                w, h = draw(st.floats(0, 300)), draw(st.floats(0, 300))
                calls.append(("add", ("polygon", (x, y), (w, h))))
        elif kind == "remove":
            calls.append(("remove", draw(st.integers(0, 3))))
        else:
            calls.append(("set_state", (draw(st.integers(-1, 2)), draw(numbers), draw(numbers))))
    return calls


def _decision(behaviour: np.ndarray, collect: Any, shape: tuple[int, int]) -> Decision:
    try:
        b = (
            behaviour.astype(np.int64)
            if all(isinstance(v, int) for v in behaviour.flat)
            else behaviour
        )
    except (TypeError, ValueError, OverflowError):
        b = behaviour
    c = None if collect is None else np.full(shape, collect, dtype=object)
    if c is not None and all(isinstance(v, int) and not isinstance(v, bool) for v in c.flat):
        c = c.astype(np.int64)
    return Decision(behaviour=b, collect_index=c)


@FUZZ
@given(api_calls())
def test_random_api_calls_never_corrupt_the_world(calls):
    world = World(Scenario().replace(n_sheep=5, max_steps=40), [0, 1])
    added: list[Any] = []
    size = world.scenario.paddock_size
    for kind, args in calls:
        try:
            if kind == "step":
                world.step(_decision(*args))
            elif kind == "add":
                if args[0] == "circle":
                    obstacle = CircleObstacle(center=args[1], radius=args[2])
                else:
                    (x, y), (w, h) = args[1], args[2]
                    obstacle = PolygonObstacle(
                        points=((x, y), (x + w, y), (x + w, y + h), (x, y + h))
                    )
                world.add_obstacle(obstacle)
                added.append(obstacle)
            elif kind == "remove":
                if args < len(added):
                    world.remove_obstacle(added.pop(args))
                else:
                    world.remove_obstacle(CircleObstacle(center=(250.0, 250.0), radius=5.0))
            else:
                episode, x, y = args
                world.set_state(episode, dogs=np.array([[x, y]]))
        except (ValueError, TypeError):  # ScenarioError is a ValueError
            pass
        r = world.scenario.model.sheep_radius
        assert np.all(np.isfinite(world.pos))
        assert np.all(world.pos >= r - 1e-6) and np.all(world.pos <= size - r + 1e-6)
        assert np.all((world.behaviour >= 0) & (world.behaviour <= 2))
