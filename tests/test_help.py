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

COMMANDS = ("episode", "render", "play", "calibrate", "teams")
"""The sub-commands whose help this file checks (``bench`` has its own owner and tests)."""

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


def test_the_checked_commands_are_all_the_commands_but_bench():
    assert set(subparsers()) == {*COMMANDS, "bench"}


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


@pytest.mark.parametrize("command", COMMANDS)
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
    assert "--noise" not in shown_flags("calibrate")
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
    for command in (*COMMANDS, "bench"):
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
