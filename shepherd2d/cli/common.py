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
from ..scenario import Scenario, ScenarioError, load_scenario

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


def add_scenario_args(parser: argparse.ArgumentParser, *, sheep: bool = True) -> None:
    """Options shared by every command that builds a scenario."""
    parser.add_argument(
        "--scenario",
        default="debie2021",
        help="preset (debie2021, strombom2014), shipped example, or TOML file",
    )
    parser.add_argument(
        "--noise",
        type=float,
        default=None,
        help="actuation noise level in [0, 1] (default: the scenario's)",
    )
    parser.add_argument(
        "--perception-noise",
        type=float,
        default=None,
        help="perception noise level in [0, 1] (default: the scenario's)",
    )
    parser.add_argument(
        "--noise-model",
        choices=NOISE_MODELS,
        default=None,
        help="reading of Eqs. 15-16 (default: the scenario's, 'displacement')",
    )
    if sheep:
        parser.add_argument("--sheep", type=int, default=None, help="number of sheep N")
    parser.add_argument("--max-steps", type=int, default=None, help="step budget")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a model parameter, e.g. --set noise_gain=1.5",
    )


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    scenario = load_scenario(args.scenario)
    changes: dict[str, Any] = {}
    if args.noise is not None:
        changes["actuation_noise"] = args.noise
    if args.perception_noise is not None:
        changes["perception_noise"] = args.perception_noise
    if getattr(args, "sheep", None) is not None:
        changes["n_sheep"] = args.sheep
    if args.max_steps is not None:
        changes["max_steps"] = args.max_steps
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
        flag = {
            "noise.actuation": "--noise",
            "noise.perception": "--perception-noise",
            "flock.count": "--sheep",
            "episode.max_steps": "--max-steps",
        }.get(exc.field, exc.field)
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
