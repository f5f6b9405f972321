"""MkDocs hooks for the documentation site (``hooks:`` in mkdocs.yml).

Two jobs, both done at build time so that nothing in the site can drift from the repo:

* **Repo images.** ``media/`` and ``results/`` sit beside ``docs/``, not inside it, and
  their GIFs weigh megabytes, so they are not copied into ``docs/``. :func:`on_files` adds
  each one a page links to to the site at the same path, and :func:`on_page_markdown`
  rewrites a page's links that climb out of ``docs/`` into the repo (``../media/x.gif``
  from ``docs/episodes.md``, right when the page is read on GitHub) to the site's copy.
  Strict mode then checks them like any other link.
* **CLI reference.** :data:`CLI_PARSERS` names each command's parser factory; the page
  ``reference/cli.md`` is generated from those parsers (usage, description, every option
  with its help and default, every sub-command), so it always says what ``--help`` says.
"""

from __future__ import annotations

import argparse
import importlib
import posixpath
import re
import sys
from pathlib import Path
from typing import Any

from mkdocs.config.defaults import MkDocsConfig
from mkdocs.structure.files import File, Files
from mkdocs.structure.pages import Page

# The one list of commands whose reference page is generated: (title, "module:function").
# A factory returns an ArgumentParser, or a tuple whose first item is one.
# Not listed because they build their parser inside main(), with no factory to import:
# python -m evolve.sensitivity, python -m evolve.remeasure, python -m evolve.bench,
# python -m evolve.obstacle_report.
CLI_PARSERS: list[tuple[str, str]] = [
    ("shepherd2d", "shepherd2d.cli:build_parser"),
    ("evolve", "evolve.cli.evolve:build_parser"),
    ("evolve-sweep", "evolve.cli.sweep:build_parser"),
    ("evolve-sensitivity", "evolve.cli.sensitivity:build_parser"),
    ("evolve-remeasure", "evolve.cli.remeasure:build_parser"),
    ("evolve-learners", "evolve.cli.learners:build_parser"),
    ("evolve-obstacles", "evolve.cli.obstacle_report:build_parser"),
    ("evolve-bench", "evolve.cli.bench:build_parser"),
    ("evolve-ppo", "evolve.cli.ppo:build_parser"),
]

CLI_PAGE = "reference/cli.md"
REPO_ASSET_DIRS = ("media", "results")
USAGE_WIDTH = 100  # fixed, so the page does not depend on the terminal that builds it

# A Markdown link or image target: ](target) or ](target "title").
LINK_TARGET = re.compile(r"(\]\()([^)\s]+)")


def _repo_root(config: MkDocsConfig) -> Path:
    return Path(config.config_file_path).resolve().parent


def on_config(config: MkDocsConfig) -> MkDocsConfig:
    # The reference is generated from the checkout being built, not from whatever copy of
    # the packages happens to be installed.
    root = str(_repo_root(config))
    if root not in sys.path:
        sys.path.insert(0, root)
    return config


def _repo_asset(page_src_uri: str, target: str) -> str | None:
    """The repo path (``media/x.gif``) a page's link points at, if it is a repo asset."""
    if "://" in target or target.startswith(("#", "/")):
        return None
    page_dir = posixpath.dirname(page_src_uri)
    # Links climb out of docs/ (../media/x.gif, right on GitHub) or name the site's copy.
    for base in (posixpath.join("docs", page_dir), page_dir):
        in_repo = posixpath.normpath(posixpath.join(base, target))
        if in_repo.split("/", 1)[0] in REPO_ASSET_DIRS:
            return in_repo
    return None


def on_files(files: Files, config: MkDocsConfig) -> Files:
    """Add the repo images the pages link to (only those: results/ holds many more)."""
    root = _repo_root(config)
    wanted: set[str] = set()
    for page in files.documentation_pages():
        for _, target in LINK_TARGET.findall(page.content_string):
            asset = _repo_asset(page.src_uri, target)
            if asset is not None and (root / asset).is_file():  # else strict mode reports it
                wanted.add(asset)
    for asset in sorted(wanted):
        files.append(File.generated(config, asset, abs_src_path=str(root / asset)))
    files.append(File.generated(config, CLI_PAGE, content=cli_reference()))
    return files


def on_page_markdown(markdown: str, page: Page, config: MkDocsConfig, files: Files) -> str:
    """Point links that leave docs/ for media/ or results/ at the site's copies."""
    page_dir = posixpath.dirname(page.file.src_uri)

    def rewrite(match: re.Match[str]) -> str:
        asset = _repo_asset(page.file.src_uri, match.group(2))
        if asset is None:
            return match.group(0)
        return match.group(1) + posixpath.relpath(asset, page_dir or ".")

    return LINK_TARGET.sub(rewrite, markdown)


# ---------------------------------------------------------------------- CLI reference


def load_parser(spec: str) -> argparse.ArgumentParser:
    """The parser that ``module:function`` builds."""
    module_name, function_name = spec.split(":")
    made = getattr(importlib.import_module(module_name), function_name)()
    parser = made[0] if isinstance(made, tuple) else made
    if not isinstance(parser, argparse.ArgumentParser):
        raise TypeError(f"{spec} returned {type(parser).__name__}, not an ArgumentParser")
    return parser


def cli_reference() -> str:
    lines = [
        "# Command-line reference",
        "",
        "Generated from the commands' own argument parsers when the site is built, so it",
        "says exactly what `--help` says.",
        "",
    ]
    for title, spec in CLI_PARSERS:
        lines += _parser_section(load_parser(spec), title, level=2)
    return "\n".join(lines) + "\n"


def _subcommands(
    parser: argparse.ArgumentParser,
) -> list[tuple[str, argparse.ArgumentParser, str | None]]:
    """(name, parser, its one-line help in the parent's listing) per sub-command."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {choice.dest: choice.help for choice in action._choices_actions}
            return [(name, sub, helps.get(name)) for name, sub in action.choices.items()]
    return []


def _formatter(parser: argparse.ArgumentParser) -> argparse.HelpFormatter:
    return argparse.HelpFormatter(prog=parser.prog, width=USAGE_WIDTH)


def _parser_section(
    parser: argparse.ArgumentParser, title: str, *, level: int, summary: str | None = None
) -> list[str]:
    formatter = _formatter(parser)
    formatter.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups)
    lines = [f"{'#' * level} `{title}`", ""]
    # The listing's one-line help, then the description (often the same line: once).
    for text in dict.fromkeys(text for text in (summary, parser.description) if text):
        lines += [_text(text), ""]
    lines += ["```text", formatter.format_help().strip(), "```", ""]
    for group in parser._action_groups:
        rows = [
            _option_row(parser, action)
            for action in group._group_actions
            if not isinstance(action, argparse._HelpAction | argparse._SubParsersAction)
            and action.help is not argparse.SUPPRESS
        ]
        if not rows:
            continue
        lines += [f"**{group.title}**", ""] if group.title else []
        lines += ["| option | meaning | default |", "|---|---|---|", *rows, ""]
    if parser.epilog:
        lines += [_text(parser.epilog), ""]
    for name, sub, summary in _subcommands(parser):
        lines += _parser_section(sub, f"{title} {name}", level=level + 1, summary=summary)
    return lines


def _option_row(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    formatter = _formatter(parser)
    invocation = formatter._format_action_invocation(action)
    meaning = formatter._expand_help(action) if action.help else ""
    if action.choices is not None and not action.option_strings:
        meaning = meaning or "one of " + ", ".join(map(str, action.choices))
    # Pipes inside a code span do not split a table cell; in plain text they must be escaped.
    return f"| `{invocation}` | {_text(meaning).replace('|', chr(92) + '|')} | {_default(action)} |"


def _default(action: argparse.Action) -> str:
    value: Any = action.default
    if action.required:
        return "required"
    if value is None or value is argparse.SUPPRESS:
        return "—"
    return f"`{value}`"


def _text(text: str) -> str:
    """Help text as one Markdown paragraph: no accidental emphasis or HTML."""
    text = " ".join(text.split())
    return text.replace("&", "&amp;").replace("<", "&lt;").replace("*", r"\*")
