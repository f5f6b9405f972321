"""MkDocs hooks for the documentation site (``hooks:`` in mkdocs.yml).

Four jobs, all done at build time so that nothing in the site can drift from the repo:

* **Repo images.** ``media/`` and ``results/`` sit beside ``docs/``, not inside it, and
  their GIFs weigh megabytes, so they are not copied into ``docs/``. :func:`on_files` adds
  each one a page links to to the site at the same path, and :func:`on_page_markdown`
  rewrites a page's links that climb out of ``docs/`` into the repo (``../media/x.gif``
  from ``docs/episodes.md``, right when the page is read on GitHub) to the site's copy.
  Strict mode then checks them like any other link.
* **CLI reference.** :data:`CLI_PARSERS` names each command's parser factory; the page
  ``reference/cli.md`` is generated from those parsers (usage, description, every option
  with its help and default, every sub-command), so it always says what ``--help`` says:
  each parser's own help formatter renders the texts, the default column is the help's own
  ``(default: …)``, and a description or epilog of several lines keeps its line breaks.
* **Changelog.** ``CHANGELOG.md`` sits at the repository root, where readers of the code
  look for it; :func:`on_files` adds it to the site as ``changelog.md``.
* **API reference.** mkdocstrings renders the docstrings, which use reStructuredText roles
  (``:func:`x```); :func:`on_page_content` drops the role names so a reader sees ``x``.
"""

from __future__ import annotations

import argparse
import importlib
import posixpath
import re
import sys
from pathlib import Path

from mkdocs.config.defaults import MkDocsConfig
from mkdocs.structure.files import File, Files
from mkdocs.structure.pages import Page

# The one list of commands whose reference page is generated: (title, "module:function").
# A factory returns an ArgumentParser, or a tuple whose first item is one.  Every console
# script of pyproject.toml's [project.scripts] is here (tests/test_docs.py checks it); the
# `python -m` entry modules (python -m evolve.sweep, python -m evolve.sensitivity, ...) call
# the same parsers, so they need no row of their own.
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
    ("evolve-distill", "evolve.cli.distill:build_parser"),
]

CLI_PAGE = "reference/cli.md"
CHANGELOG = "CHANGELOG.md"  # at the repository root
CHANGELOG_PAGE = "changelog.md"
RESULTS_README = "results/README.md"  # a page at the same path in the site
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
    """Add the repo images the pages link to (only those: results/ holds many more), and
    the pages generated from the repo: the CLI reference, the changelog, results/README.md."""
    root = _repo_root(config)
    wanted: set[str] = set()
    for page in files.documentation_pages():
        for _, target in LINK_TARGET.findall(page.content_string):
            asset = _repo_asset(page.src_uri, target)
            if asset is not None and asset != RESULTS_README and (root / asset).is_file():
                wanted.add(asset)  # a missing one: strict mode reports the link
    for asset in sorted(wanted):
        files.append(File.generated(config, asset, abs_src_path=str(root / asset)))
    files.append(File.generated(config, CLI_PAGE, content=cli_reference()))
    changelog = root / CHANGELOG
    files.append(File.generated(config, CHANGELOG_PAGE, content=changelog.read_text()))
    # results/README.md says what every results folder is: a page of the site too.
    readme = root / RESULTS_README
    files.append(File.generated(config, RESULTS_README, content=readme.read_text()))
    return files


# A reStructuredText role in a docstring, as mkdocstrings renders it: :func:<code>x</code>.
RST_ROLE = re.compile(r":(?:py:)?(?:func|class|meth|attr|data|mod|exc|obj|const):(?=<code>)")


def on_page_content(html: str, page: Page, config: MkDocsConfig, files: Files) -> str:
    """Drop the names of reStructuredText roles from rendered docstrings (``:func:`x```
    reads as ``x``): the docstrings are written for ``help()`` and Sphinx-style readers."""
    return RST_ROLE.sub("", html)


def on_page_markdown(markdown: str, page: Page, config: MkDocsConfig, files: Files) -> str:
    """Point links that leave docs/ for media/ or results/ at the site's copies, and the
    links of a page generated from outside docs/ (results/README.md, right on GitHub as
    ``../docs/RESULTS.md``) at the site's pages."""
    page_dir = posixpath.dirname(page.file.src_uri)
    outside = page.file.src_uri == RESULTS_README

    def rewrite(match: re.Match[str]) -> str:
        target = match.group(2)
        if outside and target.startswith("../docs/"):
            return match.group(1) + "../" + target[len("../docs/") :]
        asset = _repo_asset(page.file.src_uri, target)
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
    """The parser's own help formatter (the class ``--help`` uses), at a fixed width."""
    return parser.formatter_class(prog=parser.prog, width=USAGE_WIDTH)


def _block(parser: argparse.ArgumentParser, text: str) -> list[str]:
    """A description or epilog as ``--help`` shows it: one paragraph as a Markdown
    paragraph; several lines (a key, an example) as preformatted text, with the line
    breaks the parser's formatter keeps."""
    if "\n" not in text.strip():
        return [_text(text), ""]
    formatter = _formatter(parser)
    formatter.add_text(text)
    return ["```text", formatter.format_help().strip("\n"), "```", ""]


def _parser_section(
    parser: argparse.ArgumentParser, title: str, *, level: int, summary: str | None = None
) -> list[str]:
    formatter = _formatter(parser)
    formatter.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups)
    lines = [f"{'#' * level} `{title}`", ""]
    # The listing's one-line help, then the description (often the same line: once).
    for text in dict.fromkeys(text for text in (summary, parser.description) if text):
        lines += _block(parser, text)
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
        lines += _block(parser, parser.epilog)
    for name, sub, summary in _subcommands(parser):
        lines += _parser_section(sub, f"{title} {name}", level=level + 1, summary=summary)
    return lines


def _option_row(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    formatter = _formatter(parser)
    invocation = formatter._format_action_invocation(action)
    # The help as --help prints it, "(default: ...)" included when the formatter adds one.
    meaning = formatter._expand_help(action) if action.help else ""
    meaning, default = split_default(meaning)
    if action.choices is not None and not action.option_strings:
        meaning = meaning or "one of " + ", ".join(map(str, action.choices))
    if action.required:
        default = "required"
    elif default is None:
        default = "—"
    else:
        default = _text(default)
    # Pipes inside a code span do not split a table cell; in plain text they must be escaped.
    return f"| `{invocation}` | {_cell(_text(meaning))} | {_cell(default)} |"


def split_default(help_text: str) -> tuple[str, str | None]:
    """``help_text`` without its last ``(default: X)`` (or ``(default X)``) and that X, as
    ``--help`` shows it; ``None`` when the help states no default (an on/off flag, or a
    default its help describes in words)."""
    start = help_text.rfind("(default")
    if start < 0:
        return help_text, None
    depth = 0
    for end in range(start, len(help_text)):
        depth += {"(": 1, ")": -1}.get(help_text[end], 0)
        if depth == 0:
            break
    else:
        return help_text, None  # unbalanced: leave the help as it is
    inner = help_text[start + len("(default") : end].lstrip(":").strip()
    rest = (help_text[:start].rstrip() + " " + help_text[end + 1 :].lstrip()).strip()
    return rest, inner


def _cell(text: str) -> str:
    """A table cell of help text: pipes escaped, and brackets, so that a name pattern such
    as ``ppo-[ACTION-][READING-]noise-X`` is not read as a reference-style link."""
    for char in "|[]":
        text = text.replace(char, chr(92) + char)
    return text


def _text(text: str) -> str:
    """Help text as one Markdown paragraph: no accidental emphasis or HTML."""
    text = " ".join(text.split())
    return text.replace("&", "&amp;").replace("<", "&lt;").replace("*", r"\*")
