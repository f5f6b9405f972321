"""``--help`` a user can trust: every option explained with its default, every policy form
named, no option shown that the command always refuses, plain text throughout."""

from __future__ import annotations

import argparse
import re

import pytest

from policies import HEURISTICS
from policies.policy_file import shipped_levels
from shepherd2d.cli import build_parser, main
from shepherd2d.cli.common import default_text, shows_default

COMMANDS = ("episode", "render", "play", "calibrate", "teams", "bench")
"""The sub-commands with options whose help this file checks one by one (every
sub-command's description is checked too, whatever it is)."""

POLICY_OPTIONS = {
    "episode": "--policy",
    "render": "--policy",
    "play": "--policy",
    "calibrate": "--policy",
    "teams": "--policies",
}


def subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (action,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def parser_of(command: str) -> argparse.ArgumentParser:
    return subparsers()[command]


def options_of(command: str) -> list[argparse.Action]:
    """Every option ``--help`` shows, ``-h`` itself aside."""
    return [
        a
        for a in parser_of(command)._actions
        if a.option_strings
        and not isinstance(a, argparse._HelpAction)
        and a.help is not argparse.SUPPRESS
    ]


def help_of(command: str) -> str:
    return parser_of(command).format_help()


def flat(text: str) -> str:
    """``text`` with its line breaks and indents collapsed (help wraps at any space)."""
    return " ".join(text.split())


def option_help(command: str, flag: str) -> str:
    """What ``--help`` prints for ``flag``: its help with the default appended."""
    parser = parser_of(command)
    (action,) = (a for a in parser._actions if flag in a.option_strings)
    formatter = parser._get_formatter()
    return flat(formatter._expand_help(action))


def test_the_checked_commands_are_all_the_commands_with_options():
    with_options = {name for name, sub in subparsers().items() if len(sub._actions) > 1}
    assert with_options <= set(COMMANDS)


@pytest.mark.parametrize("command", sorted(subparsers()))
def test_every_command_says_what_it_does(command):
    description = flat(parser_of(command).description or "")
    assert len(description) > 40 and description.endswith("."), command


@pytest.mark.parametrize("command", COMMANDS)
def test_every_option_has_help(command):
    for action in options_of(command):
        assert action.help and action.help.strip(), f"{command} {action.option_strings}"


@pytest.mark.parametrize("command", COMMANDS)
def test_every_option_with_a_default_shows_it(command):
    for action in options_of(command):
        flag = action.option_strings[0]
        shown = option_help(command, flag)
        if shows_default(action):
            assert f"(default: {default_text(action.default)})" in shown, f"{command} {flag}"
        elif action.default is None and not action.required:
            assert "(default" in shown, f"{command} {flag}: say what no value means"


def test_defaults_are_spelled_as_a_user_types_them():
    assert "(default: 30)" in option_help("render", "--fps")
    assert "(default: 0)" in option_help("render", "--hold")
    assert "(default: 640x640)" in option_help("render", "--size")
    assert "(default: debie2021)" in option_help("episode", "--scenario")
    assert "(default: the scenario's)" in option_help("episode", "--sheep")
    assert "(default: strombom" in option_help("render", "--policy")


@pytest.mark.parametrize("command", sorted(POLICY_OPTIONS))
def test_the_policy_help_names_every_form(command):
    text = option_help(command, POLICY_OPTIONS[command])
    for name in HEURISTICS:
        assert name in text, f"{command}: {name}"
    assert "nn:PATH" in text and "module.path:Name" in text
    assert "nn:LEVEL" in text
    for level in shipped_levels():
        assert level in text


def shown_flags(command: str) -> set[str]:
    return {flag for action in options_of(command) for flag in action.option_strings}


def test_teams_and_calibrate_show_no_option_they_always_refuse():
    assert not {"--dogs", "--sheep"} & shown_flags("teams")
    assert not {"--noise", "--noise-model"} & shown_flags("calibrate")
    assert not re.search(r"^\s+--(dogs|sheep)\b|\[--(dogs|sheep)\b", help_of("teams"), re.M)
    assert not re.search(r"^\s+--noise\s|\[--noise\s", help_of("calibrate"), re.M)
    assert {"--noise-models", "--perception-noise"} <= shown_flags("calibrate")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["calibrate", "--noise", "0.5"],
            "error: --noise: calibrate runs every actuation noise level 0.0..1.0 itself; "
            "choose the readings with --noise-models\n",
        ),
        (
            ["teams", "--dogs", "2"],
            "error: --dogs/--sheep: teams sets them per cell (--team-sizes, --flock-sizes)\n",
        ),
        (
            ["teams", "--sheep", "30"],
            "error: --dogs/--sheep: teams sets them per cell (--team-sizes, --flock-sizes)\n",
        ),
    ],
)
def test_a_hidden_option_still_explains_its_refusal_in_one_line(argv, message, capsys):
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.err == message and captured.out == ""


def test_the_top_level_help_says_what_the_tool_is_and_lists_the_commands(capsys):
    assert main(["--help"]) == 0
    text = capsys.readouterr().out
    description = flat(text.split("\n\n")[1])
    assert description.startswith("shepherd2d simulates sheepdogs herding a flock of sheep")
    assert description.count(". ") == 0 and description.endswith(".")  # one sentence
    for command in subparsers():
        assert f"\n    {command}" in text


@pytest.mark.parametrize("argv", [[], *([c] for c in COMMANDS)])
def test_no_help_has_markup(argv, capsys):
    assert main([*argv, "--help"]) == 0
    text = capsys.readouterr().out
    assert "``" not in text and ":class:" not in text and ":func:" not in text


def test_the_episode_help_spells_out_the_table_header(capsys):
    assert main(["episode", "--help"]) == 0
    text = capsys.readouterr().out
    for column in ("gcm->goal", "sheep->goal", "dog path", "stalled", "switch"):
        assert f"\n  {column}" in text, column
    assert "global centre of mass" in text


def test_the_render_and_teams_help_spell_out_their_short_names():
    assert "global centre of mass" in flat(help_of("render"))
    text = flat(help_of("teams"))
    assert "N (the number of sheep)" in text and "M (the number of dogs)" in text


# ---------------------------------------------------------------------- help against behaviour

from test_fuzz_cli import BASE, ENTRY, Reached  # noqa: E402  (the fuzz's commands and runs)

SCENARIO_VALUES = {
    "--paddock": "500",
    "--goal-radius": "40",
    "--sheep": "20",
    "--dogs": "1",
    "--noise": "0.5",
    "--perception-noise": "0.2",
    "--max-steps": "2",
    "--noise-model": "heading",
}
"""A valid value for each scenario option whose default is the scenario's own."""
COMPANIONS = {
    "--perception-levels": (["--perception-levels", "0,0.5"], ["--noise-levels"]),
}
"""What an option's "only with X" in its help asks for: given alongside it, with the
options X excludes dropped."""
ALONE = {"--baselines": ["--out"]}
"""Options that run instead of the command's work, without the options listed."""
HELP_BASE = {**BASE, "remeasure": []}  # the shipped policies: a folder that is there
NOT_VALUES = {"--out", "--trace", "--plot", "--csv", "--dir", "--install-policies", "--ray",
              "--policy", "--policies", "--compare", "--learner", "--scenario", "--set",
              "--readings", "--long-budget", "--first", "--workers"}  # fmt: skip
"""Options whose value names a file, a policy, a place or work of its own: not typed here."""


def _shown_options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [
        a
        for a in parser._actions
        if a.option_strings
        and a.help is not argparse.SUPPRESS
        and not isinstance(a, argparse._HelpAction | argparse._SubParsersAction)
    ]


def _typed(action: argparse.Action) -> list[str] | None:
    """What a user would type for ``action`` taking the documented value: its default, or
    a valid value where the default is the scenario's; None if it takes none of those."""
    flag = action.option_strings[-1]
    if flag in NOT_VALUES:
        return None
    if action.nargs == 0:
        return [flag]
    if action.default is not None and action.default != []:
        value = action.default
        text = f"{value:g}" if isinstance(value, float) else str(value)
        return [flag, text]
    if flag in SCENARIO_VALUES:
        return [flag, SCENARIO_VALUES[flag]]
    return None


def _cases() -> list[tuple[str, str, tuple[str, ...], tuple[str, ...]]]:
    out = set()
    for command, (_, parser) in ENTRY.items():
        parsers = dict(subparsers()) if command == "shepherd2d" else {command: parser}
        for name, p in parsers.items():
            if name not in HELP_BASE or (name != command and command != "shepherd2d"):
                continue
            for action in _shown_options(p):
                typed = _typed(action)
                if typed is None or typed[0] in ("--resume", "--overwrite", "--sensitivity"):
                    continue
                drop = list(ALONE.get(typed[0], []))
                text = flat(action.help or "")
                for companion, (extra, excluded) in COMPANIONS.items():
                    if f"only with {companion}" in text:
                        typed, drop = [*typed, *extra], [*drop, *excluded]
                out.add((name, typed[0], tuple(typed), tuple(drop)))
    return sorted(out)


def _merge(base: list[str], given: list[str], drop: tuple[str, ...] = ()) -> list[str]:
    """``base`` without the options ``given`` sets again or ``drop`` excludes (each with its
    value), then ``given``."""
    remove = {a for a in given if a.startswith("--") and a != "--set"} | set(drop)
    kept, i = [], 0
    while i < len(base):
        takes = i + 1 < len(base) and not base[i + 1].startswith("--")
        if base[i] in remove:
            i += 2 if takes else 1
            continue
        kept.append(base[i])
        i += 1
    return [*kept, *given]


@pytest.fixture
def sentinel_world(monkeypatch):
    def reached(*args, **kwargs):
        raise Reached

    monkeypatch.setattr("shepherd2d.world.World.__init__", reached)


@pytest.mark.slow
@pytest.mark.parametrize(("command", "flag", "typed", "drop"), _cases())
def test_no_option_shown_is_refused_when_given_as_its_help_says(
    sentinel_world, capsys, tmp_path, command, flag, typed, drop
):
    """Every option ``--help`` lists, typed with the default it shows (or a valid value, and
    with what its "only with" names), passes every check: a command never lists an option
    it then refuses."""
    base = [a.format(tmp=tmp_path) for a in HELP_BASE[command]]
    main = ENTRY[command][0]
    try:
        code = main(_merge(base, list(typed), drop))
    except Reached:
        code = 0
    err = capsys.readouterr().err
    assert code == 0 and "error" not in err, (command, typed, err)


CONFLICTS = [
    ("calibrate", ["--noise-model", "heading", "--noise-models", "displacement"],
     ["--noise-model"]),
    ("calibrate", ["--fit-gain", "0.5", "--set", "calibrated_gain=0.3"],
     ["--fit-gain", "--set calibrated_gain"]),
    ("bench", ["--io", "--index"], ["--io", "--index"]),
    ("bench", ["--index", "--vector"], ["--index", "--vector"]),
    ("bench", ["--vector", "--plot", "{tmp}/p.png"], ["--plot", "--vector"]),
    ("episode", ["--noise-model", "heading", "--set", "noise_model=literal"],
     ["--set noise_model", "--noise-model"]),
    ("episode", ["--set", "noise_gain=1", "--set", "noise_gain=2"], ["--set noise_gain", "twice"]),
    ("render", ["--policy", "strombom", "--compare", "strombom,cadsheep"],
     ["--compare", "--policy"]),
    ("evolve", ["--resume", "--overwrite"], ["--resume", "--overwrite"]),
    ("evolve", ["--validation-candidates", "5"], ["--validation-candidates",
                                                  "--validation-episodes 0"]),
    ("evolve", ["--validation-scope", "final"], ["--validation-scope", "--validation-episodes 0"]),
    ("sweep", ["--noise", "0.5"], ["--noise", "per level"]),
    ("sweep", ["--perception-levels", "0,0.5", "--perception-noise", "0.2"],
     ["--perception-noise", "per level"]),
    ("sweep", ["--resume", "--overwrite"], ["--resume", "--overwrite"]),
    ("sweep", ["--noise-levels", "0", "--perception-levels", "0"],
     ["--noise-levels", "--perception-levels"]),
    ("learners", ["--noise", "0.5"], ["--noise"]),
    ("learners", ["--noise-model", "heading"], ["--noise-model"]),
    ("learners", ["--resume", "--overwrite"], ["--resume", "--overwrite"]),
    ("ppo", ["--baselines", "--bench"], ["--baselines", "--bench"]),
    ("ppo", ["--baselines", "--out", "{tmp}/o"], ["--baselines", "--out"]),
    ("ppo", ["--baselines", "--learning-rate", "0.01"], ["--learning-rate", "--baselines"]),
    ("ppo", ["--bench", "--heldout", "5"], ["--heldout", "--bench"]),
]  # fmt: skip
"""Pairs of options where one would silently override or void the other: each refused."""


@pytest.mark.parametrize(("command", "argv", "words"), CONFLICTS)
def test_options_that_would_override_each_other_are_refused_in_one_line(
    sentinel_world, capsys, tmp_path, command, argv, words
):
    base = [a.format(tmp=tmp_path) for a in HELP_BASE.get(command, [])]
    given = [a.format(tmp=tmp_path) for a in argv]
    drop = tuple(d for flag in given for d in ALONE.get(flag, []) if d not in given)
    drop += tuple(x for flag in given for x in COMPANIONS.get(flag, ([], []))[1])
    code = ENTRY[command][0](_merge(base, given, drop))
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, (argv, err)
    for word in words:
        assert word in err, (word, err)
