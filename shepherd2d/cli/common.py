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
from ..scenario import FLAG_OF_FIELD, SCENARIO_FIELDS, Scenario, ScenarioError, load_scenario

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
        flag = FLAG_OF_FIELD.get(exc.field, exc.field)
        raise ScenarioError("command line", flag, exc.message) from None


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
