"""What every command line of the project shares: one-line errors, scenario options.

``python -m shepherd2d`` and ``python -m evolve`` build their scenarios with
:func:`add_scenario_args` and :func:`scenario_from_args`; bad input is one stderr line
and exit status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from typing import Any

from ..params import MODEL_FIELDS, NOISE_MODELS
from ..scenario import (
    FLAG_OF_FIELD,
    SCENARIO_FIELDS,
    Scenario,
    ScenarioError,
    default_dog_starts,
    load_scenario,
)

EXIT_USAGE = 2
"""Exit status for bad input (one line on stderr, nothing written)."""
EXIT_INTERRUPTED = 130
"""Exit status after Ctrl-C (128 + SIGINT)."""


class UsageError(ValueError):
    """Bad input given on the command line."""


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one stderr line and exit status 2."""

    def error(self, message: str) -> None:  # no usage dump
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(EXIT_USAGE)


def _dest(flag: str) -> str:
    """argparse's attribute name for ``flag`` (``--max-steps`` -> ``max_steps``)."""
    return flag.removeprefix("--").replace("-", "_")


def add_scenario_args(parser: argparse.ArgumentParser) -> None:
    """Options shared by every command that builds a scenario: ``--scenario``, one flag
    per flagged field of :data:`SCENARIO_FIELDS`, ``--noise-model`` and ``--set``."""
    parser.add_argument(
        "--scenario",
        default="debie2021",
        help="preset (debie2021, strombom2014), shipped example, or TOML file",
    )
    for spec in SCENARIO_FIELDS:
        if spec.flag is not None:
            parser.add_argument(
                spec.flag,
                dest=_dest(spec.flag),
                type=float if spec.kind == "number" else int,
                default=None,
                metavar=spec.metavar,
                help=spec.help,
            )
    parser.add_argument(
        "--noise-model",
        choices=NOISE_MODELS,
        default=None,
        help="reading of Eqs. 15-16 (default: the scenario's, 'displacement')",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a model parameter, e.g. --set noise_gain=1.5",
    )


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The scenario the options describe; errors name the flag that set the bad value."""
    scenario = load_scenario(args.scenario)
    changes: dict[str, Any] = {
        spec.attr: getattr(args, _dest(spec.flag))
        for spec in SCENARIO_FIELDS
        if spec.flag is not None and getattr(args, _dest(spec.flag), None) is not None
    }
    if "n_dogs" in changes and changes["n_dogs"] != scenario.n_dogs and changes["n_dogs"] >= 1:
        changes["dog_start"] = default_dog_starts(changes["n_dogs"], scenario.dog_start[0])
    if "paddock_size" in changes:
        try:
            scenario = scenario.with_paddock(changes.pop("paddock_size"))
        except ScenarioError as exc:
            raise ScenarioError("command line", _flag_for(exc.field), _hinted(exc)) from None
    model_changes: dict[str, Any] = {}
    if args.noise_model is not None:
        model_changes["noise_model"] = args.noise_model
    for item in args.set:
        name, sep, text = item.partition("=")
        if not sep or name not in MODEL_FIELDS:
            raise ScenarioError(
                "command line", f"--set {item}", "expected FIELD=VALUE with a field of ModelParams"
            )
        model_changes[name] = _parse_model_value(name, text, getattr(scenario.model, name))
    if model_changes:
        try:
            changes["model"] = dataclasses.replace(scenario.model, **model_changes)
        except ValueError as exc:
            raise ScenarioError("command line", "--set", str(exc)) from None
    if not changes:
        return scenario
    try:
        return scenario.replace(**changes)
    except ScenarioError as exc:
        raise ScenarioError("command line", _flag_for(exc.field), _hinted(exc)) from None


FIXED_BY = {
    "goal.radius": "a larger --goal-radius or fewer --sheep",
    "flock.spawn": "a larger --paddock or fewer --sheep",
}
"""Which options fix a scenario error of a field that has no flag of its own to blame."""


def _flag_for(field: str) -> str:
    return FLAG_OF_FIELD.get(field, field)


def _hinted(exc: ScenarioError) -> str:
    fix = FIXED_BY.get(exc.field)
    return f"{exc.message} (try {fix})" if fix else exc.message


def seed_value(text: str) -> int:
    """argparse type of a seed: a whole number >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


MAX_EPISODES = 100_000
"""Most episodes one command runs in one batch."""


def episode_count(text: str) -> int:
    """argparse type of an episode count: a whole number in [1, MAX_EPISODES]."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if not 1 <= value <= MAX_EPISODES:
        raise argparse.ArgumentTypeError(f"must lie in [1, {MAX_EPISODES}], got {value}")
    return value


def progress_bar(total: int, *, enabled: bool, desc: str) -> Any:
    """A tqdm bar on stderr that appears only on a terminal and only for a run longer
    than two seconds, so short runs and piped output stay clean."""
    from tqdm import tqdm

    return tqdm(
        total=total,
        disable=None if enabled else True,
        delay=2.0,
        leave=False,
        unit="step",
        desc=desc,
    )


def _parse_model_value(name: str, text: str, default: Any) -> Any:
    try:
        if isinstance(default, bool):
            if text not in ("true", "false"):
                raise ValueError
            return text == "true"
        if isinstance(default, int):
            return int(text)
        if isinstance(default, float):
            return float(text)
    except ValueError:
        raise ScenarioError(
            "command line", f"--set {name}", f"expected a {type(default).__name__}, got {text!r}"
        ) from None
    return text
