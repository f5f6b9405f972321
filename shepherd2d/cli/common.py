"""What every command line of the project shares: one-line errors, scenario options, help.

``python -m shepherd2d`` and ``python -m evolve`` build their scenarios with
:func:`add_scenario_args` and :func:`scenario_from_args`; bad input is one stderr line
and exit status 2.  :class:`CommandParser` (``python -m shepherd2d`` and its sub-commands)
adds every option's default to its help, so ``--help`` states what a run without the
option does.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
from collections.abc import Callable, Collection
from typing import Any

from ..params import MODEL_FIELDS, NOISE_MODELS, RANGES, Range, shown
from ..scenario import (
    EPISODES,
    FLAG_OF_FIELD,
    SCENARIO_FIELDS,
    Scenario,
    ScenarioError,
    batch_problem,
    default_dog_starts,
    load_scenario,
    range_problem,
    work_problem,
)

EXIT_USAGE = 2
"""Exit status for bad input (one line on stderr, nothing written)."""
EXIT_INTERRUPTED = 130
"""Exit status after Ctrl-C (128 + SIGINT)."""


def forget_unhandled_interrupt() -> None:
    """Call where a Ctrl-C has been handled, before returning an exit status.

    CPython marks a ``KeyboardInterrupt`` that escapes any ``exec`` of source text (every
    dataclass's generated methods at import, numba's generated code) as unhandled, however
    it is caught afterwards, and a ``python -m`` run so marked ends killed by SIGINT
    instead of with the status it returns.  Executing empty source text clears the mark.
    """
    exec("")


class UsageError(ValueError):
    """Bad input given on the command line."""


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one stderr line and exit status 2."""

    def error(self, message: str) -> None:  # no usage dump
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(EXIT_USAGE)


def default_text(value: Any) -> str:
    """How ``--help`` spells a default: floats without a trailing ``.0`` (``30``, ``0.5``),
    everything else as ``str`` gives it."""
    return f"{value:g}" if isinstance(value, float) else str(value)


def shows_default(action: argparse.Action) -> bool:
    """Whether ``--help`` appends ``(default: X)`` to this option: it has a value to show.

    ``None`` (the help says what that means), ``False`` (a flag that is off) and an empty
    list (an option given any number of times) have none."""
    default = action.default
    return (
        bool(action.option_strings)
        and default is not None
        and default is not False
        and default is not argparse.SUPPRESS
        and default != []
    )


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """``--help`` layout of the project's commands.

    Every option whose help does not already say ``(default ...`` gets ``(default: X)``
    (see :func:`shows_default`).  A description or epilog is wrapped paragraph by
    paragraph (paragraphs are separated by a blank line); a paragraph with an indented
    line is a table and is printed as written."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "(default" in text or not shows_default(action):
            return text
        shown = default_text(action.default).replace("%", "%%")  # help is %-formatted
        return f"{text} (default: {shown})"

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        paragraphs = []
        for paragraph in text.strip("\n").split("\n\n"):
            lines = paragraph.splitlines()
            if any(line.startswith(" ") for line in lines):
                paragraphs.append("\n".join(indent + line for line in lines))
            else:
                paragraphs.append(super()._fill_text(paragraph, width, indent))
        return "\n\n".join(paragraphs)


class CommandParser(OneLineParser):
    """The parser of ``python -m shepherd2d`` and its sub-commands: one-line errors, and
    :class:`HelpFormatter`'s help unless another ``formatter_class`` is given."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)


def _dest(flag: str) -> str:
    """argparse's attribute name for ``flag`` (``--max-steps`` -> ``max_steps``)."""
    return flag.removeprefix("--").replace("-", "_")


SET_FLAGS = {"noise_model": "--noise-model"}
"""Model parameters that have an option of their own, so ``--set`` does not take them
(``--noise-model X --set noise_model=Y`` would silently be Y; a command that sets the
reading itself refuses ``--noise-model`` and must not be undone through ``--set``)."""
SCENARIO_DEFAULT = "(default: the scenario's)"
"""What a scenario field's option means when it is not given."""


def add_scenario_args(parser: argparse.ArgumentParser, *, hidden: Collection[str] = ()) -> None:
    """Options shared by every command that builds a scenario: ``--scenario``, one flag
    per flagged field of :data:`SCENARIO_FIELDS`, ``--noise-model`` and ``--set``.

    ``hidden`` names flags (e.g. ``{"--noise"}``) a command always refuses: they are still
    parsed, so the command's own one-line error says why, but ``--help`` does not show
    them."""
    flags = {spec.flag for spec in SCENARIO_FIELDS if spec.flag is not None} | {"--noise-model"}
    unknown = set(hidden) - flags
    if unknown:
        raise ValueError(f"hidden: not scenario options: {sorted(unknown)}")
    parser.add_argument(
        "--scenario",
        default="debie2021",
        help="preset (debie2021, strombom2014), shipped example, or TOML file (default: debie2021)",
    )
    for spec in SCENARIO_FIELDS:
        if spec.flag is not None:
            shown = spec.help if "(default" in spec.help else f"{spec.help} {SCENARIO_DEFAULT}"
            parser.add_argument(
                spec.flag,
                dest=_dest(spec.flag),
                # the syntax here; the range (the same for a file) in scenario_from_args
                type=number_text_reader(spec.range, whole=spec.kind == "integer", check=False),
                default=None,
                metavar=spec.metavar,
                help=argparse.SUPPRESS if spec.flag in hidden else shown,
            )
    parser.add_argument(
        "--noise-model",
        choices=NOISE_MODELS,
        default=None,
        help=argparse.SUPPRESS
        if "--noise-model" in hidden
        else "how the actuation noise equations (Debie et al. 2021, equations 15-16) are "
        "read, see docs/MODEL.md (default: the scenario's, 'displacement' in the presets)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a model parameter, e.g. --set noise_gain=1.5; may be repeated "
        "(default: none)",
    )


def only_with(parser: argparse.ArgumentParser, flag: str, condition: str) -> None:
    """Say in ``flag``'s help when the command takes it (``condition``, e.g. "with
    --perception-levels"): an option a command refuses in some uses must not look as if it
    always applied (given otherwise, it is refused in one line saying why)."""
    for action in parser._actions:
        if flag in action.option_strings:
            text = action.help or ""
            head, sep, tail = text.partition(" (default")
            action.help = f"{head} (only {condition}){sep}{tail}"
            return
    raise ValueError(f"flag: {flag} is not an option of {parser.prog}")


def policy_forms() -> str:
    """Every form ``--policy`` takes, read from the policy registry and the shipped
    networks (so the help lists what :func:`policies.get_policy` accepts)."""
    from policies import HEURISTICS, ORACLE_NOTE, ORACLES
    from policies.learned import shipped_learned_levels
    from policies.policy_file import shipped_levels

    levels = shipped_levels()
    learned = shipped_learned_levels()
    shipped = (
        f", nn:LEVEL (the shipped network evolved at actuation noise LEVEL, one of "
        f"{', '.join(levels)}; e.g. nn:{levels[len(levels) // 2]})"
        if levels
        else ""
    )
    return (
        f"{', '.join(HEURISTICS)}, {', '.join(ORACLES)} (the lookahead oracle: it "
        f"{ORACLE_NOTE}), nn:PATH (a policy file, e.g. an evolved best.pt)"
        f"{shipped}, learned:PATH (a dog trained by evolve-distill)"
        + (
            f", learned:LEVEL (the shipped learned dog of actuation noise LEVEL, "
            f"READING-LEVEL if trained under another reading than displacement; one of "
            f"{', '.join(learned)})"
            if learned
            else ""
        )
        + ", sb3:PATH (a PPO actor trained by evolve-ppo, e.g. "
        "sb3:ppo-noise-0.5.pt) or module.path:Name (your own policy: a class or function "
        "in an importable module)"
    )


_OPTION = re.compile(r"\s*[A-Za-z_]\w*=")


def split_policy_names(text: str) -> list[str]:
    """A comma-separated list of policy names, where a policy's own options stay with it:
    ``strombom,lookahead:horizon=200,every=20`` is two names (a piece ``word=...`` after a
    name with options continues that name)."""
    names: list[str] = []
    for piece in text.split(","):
        if names and ":" in names[-1] and "=" in names[-1] and _OPTION.match(piece):
            names[-1] += "," + piece
        else:
            names.append(piece)
    return names


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The scenario the options describe; errors name the flag that set the bad value."""
    changes: dict[str, Any] = {}
    for spec in SCENARIO_FIELDS:
        value = None if spec.flag is None else getattr(args, _dest(spec.flag), None)
        if value is None:
            continue
        problem = range_problem(spec, value)  # first: a count sizes what is built from it
        if problem is not None:
            raise ScenarioError("command line", str(spec.flag), problem)
        changes[spec.attr] = value
    scenario = load_scenario(args.scenario)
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
        if name in SET_FLAGS:  # a field with an option of its own: one way to set it
            raise ScenarioError(
                "command line", f"--set {item}", f"use {SET_FLAGS[name]} for {name}"
            )
        if name in model_changes:
            raise ScenarioError(
                "command line", f"--set {name}", "given twice (the last would silently win)"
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
"""Which options fix a room error (the flock needs more m^2 than the field leaves free) of
a field that has no flag of its own to blame."""


def _flag_for(field: str) -> str:
    return FLAG_OF_FIELD.get(field, field)


def _hinted(exc: ScenarioError) -> str:
    fix = FIXED_BY.get(exc.field) if "m^2" in exc.message else None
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


def number_text_reader(
    bounds: Range | None, *, whole: bool, check: bool = True
) -> Callable[[str], Any]:
    """An argparse ``type`` reading a number the user typed: an int (``whole``; ``1e3``,
    ``2.0`` and ``0x10`` refused) or a float, and with ``check`` within ``bounds``.  Every
    refusal is one line stating the bound (``must be a whole number in [1, 100000], got
    '1e22'``); NaN and infinities lie in no range.  ``check=False`` reads only the syntax,
    for values whose range another checker judges (the scenario fields)."""
    kind = "a whole number" if whole else "a number"
    where = "" if bounds is None else f" in {bounds.text}"

    def read(text: str) -> Any:
        try:
            value = int(text) if whole else float(text)
        except ValueError:  # also an int of more than 4300 digits
            raise argparse.ArgumentTypeError(f"must be {kind}{where}, got {shown(text)}") from None
        if check and bounds is not None:
            problem = bounds.refusal(value)
            if problem is not None:
                raise argparse.ArgumentTypeError(problem)
        return value

    read.__name__ = "int" if whole else "float"  # how argparse names the type
    return read


episode_count = number_text_reader(EPISODES, whole=True)
"""argparse type of an episode count: a whole number in [1, MAX_EPISODES]."""


def check_budget(
    largest_batch: tuple[int, Scenario],
    total_body_steps: int,
    *,
    batch_flags: str,
    work_flags: str,
) -> None:
    """:class:`UsageError` unless a command's largest batch (episodes of a scenario run
    together) and its whole work (body-steps) stay within the bounds of
    :mod:`shepherd2d.scenario.budget`; the line names ``batch_flags`` or ``work_flags``
    (the options that set the size, with their values).  Checked before anything is
    built or written."""
    episodes, scenario = largest_batch
    problem = batch_problem(episodes, scenario.n_sheep, scenario.n_dogs)
    if problem is not None:
        raise UsageError(f"{batch_flags}: {problem}")
    problem = work_problem(total_body_steps)
    if problem is not None:
        raise UsageError(f"{work_flags}: {problem}")


def policy_load(name: str, policy: Any, episodes: int, scenario: Scenario) -> float:
    """Batched env-steps per env-step of driving ``episodes`` episodes of ``scenario`` with
    ``policy``: 1 for a policy that reads only its observation, more for one that runs a
    scratch world (the lookahead's branches, :func:`policies.policy_cost`), by which a
    command multiplies its work before :func:`check_budget`.  :class:`UsageError` naming
    ``--policy NAME`` when that scratch world is larger than a batch may be."""
    from policies import policy_cost

    scratch, per_step = policy_cost(policy, episodes, scenario.n_dogs)
    if scratch:
        problem = batch_problem(scratch, scenario.n_sheep, scenario.n_dogs)
        if problem is not None:
            raise UsageError(f"--policy {name}: its scratch world: {problem}")
    return 1.0 + per_step


def scenario_values(scenario: Scenario) -> str:
    """``--sheep 20 --dogs 1 --max-steps 2000``: the sizes of a scenario, as a work error
    names them."""
    return f"--sheep {scenario.n_sheep} --dogs {scenario.n_dogs} --max-steps {scenario.max_steps}"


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
    """A ``--set`` value read as the type of the parameter's default (its range is judged
    by :class:`ModelParams`)."""
    if isinstance(default, bool):
        if text not in ("true", "false"):
            raise ScenarioError(
                "command line", f"--set {name}", f"expected true or false, got {shown(text)}"
            )
        return text == "true"
    if isinstance(default, int | float):
        read = number_text_reader(RANGES.get(name), whole=isinstance(default, int), check=False)
        try:
            return read(text)
        except argparse.ArgumentTypeError as exc:
            raise ScenarioError("command line", f"--set {name}", str(exc)) from None
    return text
