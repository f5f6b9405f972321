"""README.md and the documentation pages say what the code does.

* Every ```python block runs as written. A block may opt out with an HTML comment on the line
  above it, ``<!-- not-run: reason -->``; a block followed by a paragraph starting with
  "prints" and a plain block must print exactly that block.
* A console block marked ``<!-- check-output -->`` holds ``$ python -m ...`` commands, each
  followed by its output (stdout and stderr as one stream). Each command is re-run and its
  output compared; a line ``...`` in the expected output stands for any lines.
* The tables whose figures come from code (the rendered GIFs' outcomes, the model's parameter
  ranges) are re-computed and compared.

Figures that cannot be re-run here (timings, long studies) carry their command, machine and
date on the page instead.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from support import ROOT, load_tool

DOCS = ROOT / "docs"
PAGES = [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]
FENCE = re.compile(r"^```(\w*)\s*$")
CHECK_OUTPUT = "<!-- check-output -->"
NOT_RUN = re.compile(r"^<!-- not-run: .+ -->$")
COMMAND_TIMEOUT_S = 300


@dataclass(frozen=True)
class Block:
    """A fenced block of a page, with what surrounds it."""

    page: Path
    line: int  # of the opening fence, 1-based
    lang: str
    text: str
    marker: str  # the line above the fence when it is an HTML comment, else ""
    after: str  # the text between this block and the next one

    @property
    def where(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"


def page_blocks(page: Path) -> list[Block]:
    lines = page.read_text().splitlines()
    found: list[tuple[int, str, str, str]] = []
    ends: list[int] = []
    i = 0
    while i < len(lines):
        opening = FENCE.match(lines[i])
        if opening is None:
            i += 1
            continue
        above = next((line for line in reversed(lines[:i]) if line.strip()), "")
        marker = above.strip() if above.strip().startswith("<!--") else ""
        j = i + 1
        while j < len(lines) and lines[j].rstrip() != "```":
            j += 1
        found.append((i + 1, opening.group(1), "\n".join(lines[i + 1 : j]) + "\n", marker))
        ends.append(j + 1)
        i = j + 1
    blocks = []
    for k, (line, lang, text, marker) in enumerate(found):
        next_start = found[k + 1][0] - 1 if k + 1 < len(found) else len(lines)
        after = "\n".join(lines[ends[k] : next_start])
        blocks.append(Block(page, line, lang, text, marker, after))
    return blocks


ALL_BLOCKS = [block for page in PAGES for block in page_blocks(page)]


def _expected_print(block: Block) -> str | None:
    """The block that a "prints ..." paragraph after ``block`` announces, if any."""
    if not block.after.strip().startswith("prints"):
        return None
    index = ALL_BLOCKS.index(block)
    follower = ALL_BLOCKS[index + 1]
    assert follower.page == block.page and follower.lang in ("", "text"), block.where
    return follower.text


PYTHON_BLOCKS = [b for b in ALL_BLOCKS if b.lang == "python" and not NOT_RUN.match(b.marker)]
CONSOLE_BLOCKS = [b for b in ALL_BLOCKS if b.marker == CHECK_OUTPUT]


def test_the_pages_have_examples_to_check():
    assert len(PYTHON_BLOCKS) >= 8 and len(CONSOLE_BLOCKS) >= 6
    opted_out = [b.where for b in ALL_BLOCKS if NOT_RUN.match(b.marker)]
    assert len(opted_out) <= 2, f"keep opt-outs rare: {opted_out}"


@pytest.mark.parametrize("block", PYTHON_BLOCKS, ids=lambda b: b.where)
def test_python_block_runs_as_written(block: Block, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.chdir(ROOT)
    monkeypatch.syspath_prepend(str(ROOT))
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block.text, block.where, "exec"), {"__name__": "__docs__"})
    expected = _expected_print(block)
    if expected is not None:
        assert out.getvalue() == expected, block.where


def _commands(block: Block) -> list[tuple[str, str]]:
    """(command, expected output) pairs of a console block."""
    pairs: list[tuple[str, list[str]]] = []
    for line in block.text.splitlines():
        if line.startswith("$ "):
            pairs.append((line[2:], []))
        else:
            assert pairs, f"{block.where}: output before the first '$ ' command"
            pairs[-1][1].append(line)
    return [(command, "\n".join(out) + "\n") for command, out in pairs]


def output_matches(expected: str, actual: str) -> bool:
    """``expected`` equals ``actual``, a line ``...`` standing for any lines (or none)."""
    pattern = "".join(
        r"(?:.*\n)*?" if line == "..." else re.escape(line) + r"\n"
        for line in expected.splitlines()
    )
    return re.fullmatch(pattern, actual) is not None


def _run(command: str) -> str:
    argv = shlex.split(command)
    assert argv[0] == "python", f"only python commands are re-run: {command}"
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    env = {**os.environ, "PYTHONPATH": path}
    env.update(SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy", MPLBACKEND="Agg")
    # A page shows a command's output on a warm kernel cache (make setup warms it): the
    # first-run line of a cache that an edit of a kernel's source made cold is not part of it.
    # A tree token that names an existing file: its line counts as said (shepherd2d.firstrun).
    env["SHEPHERD2D_FIRST_RUN_TREE"] = os.devnull
    done = subprocess.run(
        [sys.executable, *argv[1:]],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=COMMAND_TIMEOUT_S,
    )
    return done.stdout


@pytest.mark.slow
@pytest.mark.parametrize("block", CONSOLE_BLOCKS, ids=lambda b: b.where)
def test_console_example_prints_what_the_page_says(block: Block):
    assert block.lang == "", f"{block.where}: a check-output block is a plain ``` block"
    for command, expected in _commands(block):
        actual = _run(command)
        assert output_matches(expected, actual), f"{block.where}: $ {command}\n{actual}"


def test_output_matching_elides_only_where_told():
    assert output_matches("a\n...\nd\n", "a\nb\nc\nd\n")
    assert output_matches("a\n...\nb\n", "a\nb\n")
    assert not output_matches("a\nd\n", "a\nb\nd\n")
    assert not output_matches("a\n...\nd\n", "a\nb\nc\n")


# ------------------------------------------------------------------ tables computed from code


def _episode_json(argv: list[str]) -> dict:
    from shepherd2d.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["episode", *argv, "--json", "--no-progress"]) == 0
    return json.loads(out.getvalue())


def _without(argv: list[str], *flags: str) -> list[str]:
    """``argv`` less the given flags and their values (options of drawing, not of the run)."""
    kept, skip = [], False
    for arg in argv:
        if skip:
            skip = False
        elif arg in flags:
            skip = True
        else:
            kept.append(arg)
    return kept


@pytest.mark.slow  # 1.0-1.8 s: make test-fast stays under 2 minutes (CI runs every test)
def test_the_rendered_gifs_outcomes_are_the_episodes():
    """rendering.md's table: each GIF's outcome is what `episode` gives for its arguments."""
    text = (DOCS / "rendering.md").read_text()
    rows = re.findall(r"^\| `([\w.]+\.gif)` \([^)]*\) \| `([^`]*)` \| ([^|]*) \|$", text, re.M)
    assert len(rows) == 6
    for name, arguments, outcome in rows:
        argv = _without(shlex.split(arguments), "--size", "--every")
        if "--compare" in argv:
            policies = argv[argv.index("--compare") + 1].split(",")
            argv = _without(argv, "--compare")
            steps = [
                _episode_json([*argv, "--policy", p])["episodes"][0]["steps"] for p in policies
            ]
            assert [int(s) for s in re.findall(r"\d+", outcome)] == steps, name
        else:
            episode = _episode_json(argv)["episodes"][0]
            assert episode["success"], name
            assert outcome.strip() == f"success at step {episode['steps']}", name


def test_the_model_pages_parameter_table_is_model_params():
    """MODEL.md's "Parameter ranges" table: every ModelParams field, default and range."""
    from dataclasses import fields

    from shepherd2d.params import NOISE_MODELS, RANGES, ModelParams

    def valid(name: str, default: object) -> str:
        if isinstance(default, bool):
            return "true or false"
        if name == "noise_model":
            return ", ".join(NOISE_MODELS)
        low, high, low_open = RANGES[name]
        text = f"{'(' if low_open else '['}{low:g}, {high:g}]"
        return text + ", and at most r_a / 2" if name == "sheep_radius" else text

    expected = ["| field | default | valid range |", "|---|---|---|"] + [
        f"| `{f.name}` | {f.default} | {valid(f.name, f.default)} |" for f in fields(ModelParams)
    ]
    model = (DOCS / "MODEL.md").read_text()
    section = model.split("## Parameter ranges", 1)[1].split("\n## ", 1)[0]
    table = [line for line in section.splitlines() if line.startswith("|")]
    assert table == expected


def test_the_custom_policy_example_is_the_shipped_file_and_rests():
    """envs.md shows examples/patient_dog.py as it is, and the dog does rest."""
    source = (ROOT / "examples" / "patient_dog.py").read_text()
    assert source in [b.text for b in PYTHON_BLOCKS if b.page.name == "envs.md"]
    sys.path.insert(0, str(ROOT))
    try:
        from examples.patient_dog import PatientDog
    finally:
        sys.path.remove(str(ROOT))
    from shepherd2d import load_scenario
    from shepherd2d.runner import run_episodes

    metrics, _ = run_episodes(load_scenario("debie2021"), PatientDog(), seeds=[3])
    assert metrics[0].success and metrics[0].rest > 0


# ------------------------------------------------------------------ the site and its pages


def _mkdocs_config() -> dict:
    """mkdocs.yml as data (its ``!!python`` tags, if any, read as plain strings)."""
    import yaml

    class Loader(yaml.SafeLoader):
        pass

    Loader.add_multi_constructor("", lambda loader, suffix, node: None)
    return yaml.load((ROOT / "mkdocs.yml").read_text(), Loader=Loader)


NOWRAP_CELLS = re.compile(
    # a rule whose selector ends at a cell or table (not at a code span inside one)
    r"(?:^|[\s,}>])(?:td|th|table)(?:[.:#\[][^\s{},>]*)*\s*(?:,[^{}]*)?\{[^}]*white-space\s*:\s*nowrap",
    re.S,
)


def test_the_site_theme_scrolls_wide_tables_instead_of_clipping_them():
    """The readthedocs theme's ``white-space: nowrap`` cut every wide table at its column's
    edge; Material wraps each table in a box that scrolls sideways. The browser check
    (tools/docs_browser_check.py) measures it on the built pages; this is its cheap half."""
    config = _mkdocs_config()
    assert config["theme"]["name"] == "material"
    assert config["theme"].get("font") is False  # no web fonts: the site reads offline
    for css in [*(DOCS / p for p in config.get("extra_css", [])), *DOCS.rglob("*.css")]:
        assert not NOWRAP_CELLS.search(css.read_text()), f"{css}: nowrap table cells"
    assert NOWRAP_CELLS.search(".wy-table td { white-space: nowrap; }")  # the rule it catches
    assert NOWRAP_CELLS.search("table:not([class]) th, p { white-space: nowrap }")
    assert not NOWRAP_CELLS.search(".md-typeset td code { white-space: nowrap; }")


def test_the_cli_reference_lists_every_console_script():
    import tomllib

    hooks = load_tool("docs_hooks")
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert sorted(title for title, _ in hooks.CLI_PARSERS) == sorted(scripts)
    for title, spec in hooks.CLI_PARSERS:
        assert scripts[title].replace(":main", ":build_parser") == spec, title


def test_the_cli_reference_shows_each_default_and_epilog_as_help_does():
    """The default column is the help's own ``(default: ...)``; an epilog of several lines
    is preformatted, with the line breaks ``--help`` prints."""
    hooks = load_tool("docs_hooks")
    page = hooks.cli_reference()
    defaults = 0
    for _, spec in hooks.CLI_PARSERS:
        parser = hooks.load_parser(spec)
        parsers = [parser, *(sub for _, sub, _ in hooks._subcommands(parser))]
        for one in parsers:
            # argparse may wrap a long default inside a word (at a hyphen): compare unspaced
            shown = "".join(one.format_help().split())
            for action in one._actions:
                if not action.option_strings or action.help in (None, argparse.SUPPRESS):
                    continue
                help_text = hooks._formatter(one)._expand_help(action)
                _, default = hooks.split_default(help_text)
                if default is None:
                    continue
                defaults += 1
                bare = "".join(default.split())
                assert f"(default:{bare})" in shown or f"(default{bare})" in shown, default
                row = hooks._option_row(one, action)
                assert row.endswith(f"| {hooks._cell(hooks._text(default))} |"), row
            if one.epilog and "\n" in one.epilog.strip():
                first = one.epilog.strip().splitlines()[0].strip()
                assert f"```text\n{first}" in page, first
    assert defaults > 50
    assert "| 0.3162 |" in page and "0.31622776601683794" not in page


def test_results_and_model_pages_stay_reference_sized():
    assert len((DOCS / "RESULTS.md").read_text().splitlines()) <= 300
    assert len((DOCS / "MODEL.md").read_text().splitlines()) <= 500


LINKED = [*PAGES, ROOT / "CHANGELOG.md", ROOT / "results" / "README.md"]


@pytest.mark.parametrize("page", LINKED, ids=lambda p: str(p.relative_to(ROOT)))
def test_pages_point_only_at_what_a_reader_can_open(page: Path):
    """No path outside the repository (the steering notes live elsewhere) and no bare issue
    number: say what the thing is instead."""
    text = page.read_text()
    assert "../shared" not in text and "MODEL_NOTES" not in text
    assert not re.search(r"\b[Ii]ssue\s*#?\d+", text), re.search(r"\b[Ii]ssue\s*#?\d+", text)
    assert not re.search(r"(?<![\w.&])#\d+\b", text.replace("#!", ""))


RESULTS_FOLDER = re.compile(r"^[a-z0-9]+(?:-[a-z0-9]+)*-20\d\d-\d\d-\d\d$")


def test_every_results_folder_is_named_by_the_scheme_and_listed():
    """results/GROUP/NAME[-vN][-VARIANT]-YYYY-MM-DD/, each a row of results/README.md."""
    readme = (ROOT / "results" / "README.md").read_text()
    groups = sorted(p.name for p in (ROOT / "results").iterdir() if p.is_dir())
    assert groups == ["diagnostics", "experiments", "studies"]
    for group in groups:
        for folder in sorted((ROOT / "results" / group).iterdir()):
            assert folder.is_dir() and RESULTS_FOLDER.match(folder.name), folder
            assert f"| `{group}/{folder.name}/`" in readme, folder
    assert not [
        p.name
        for p in (ROOT / "results").iterdir()
        if p.is_file() and p.name not in ("README.md", ".gitignore")
    ]


def test_the_browser_check_without_chromium_is_one_line_and_exit_2(capsys, tmp_path: Path):
    check = load_tool("docs_browser_check")
    code = check.main([str(tmp_path / "shots"), "--chromium", str(tmp_path / "no-chromium")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "no-chromium" in err[0]
    assert check.shot_name("reference/cli/index.html") == "reference-cli.png"
    assert check.shot_name("index.html") == "index.png"
