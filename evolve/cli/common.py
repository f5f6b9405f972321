"""What the evolve command lines share: options made from config fields, the help
formatter, output folders, stops and the one way a command reports bad input.

Options from fields.  The GA, run and sweep options are made from the fields of
:mod:`evolve.core.config` (flag = field name with dashes, help = the field's docstring,
default = the field's default, :func:`add_field_options`); an error that names a field is
reported under its flag (:func:`field_message`).

Output folders (the rule of every command of the project): a command creates at most the
last component of an output path; everything above it must exist and be writable.  The
folder is checked with a probe file before any work starts (:func:`check_out`,
:func:`prepare_out`), then claimed for the run's life (:func:`claimed_out`): a second
run into a folder another one holds is refused in one line naming the holder.

Stops.  Ctrl-C (SIGINT) or SIGTERM stop a command as cleanly as it can; one stderr line
says so (:func:`write_stop_line`) and the exit status is 130 (Ctrl-C) or 143 (SIGTERM).
Bad input prints one line on stderr and exits with status 2 (:func:`run_guarded`).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import re
import signal
import sys
import tempfile
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

from shepherd2d.cli.common import (
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    UsageError,
    forget_unhandled_interrupt,
    number_text_reader,
)
from shepherd2d.fileio import (
    FolderClaim,
    OutputError,
    claim_folder,
    describe_os_error,
    stdout_checked,
)
from shepherd2d.scenario import ScenarioError

from ..core.backends import WORKERS_PER_CORE
from ..core.config import BudgetError, FieldError, field_docs

Option = tuple[type, str]
"""A config class and one of its fields, offered as a command-line option."""
BACKEND_FLAGS = {"workers": "--workers", "ray": "--ray"}
"""Backend settings (:class:`evolve.core.backends.BackendError` fields) and their flags."""

# ---------------------------------------------------------------------- help


class HelpFormatter(argparse.HelpFormatter):
    """Every option's help ends with its default: ``(default: X)`` is added to an option
    whose help does not state its default already.

    On/off flags state none (they are off unless given), and neither do options whose
    default is None or empty: such a default stands for something ("all cores", "the
    scenario's"), which their help says itself.  A description or epilog of one paragraph
    is wrapped (never inside a `quoted command`); one of several lines keeps its line
    breaks (a key, an example).
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            "(default" in text
            or not action.option_strings
            or action.nargs == 0
            or default is None
            or default is argparse.SUPPRESS
            or default == []
        ):
            return text
        return f"{text} (default: %(default)s)"

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if "\n" not in text.strip():
            glued = re.sub(r"`[^`]*`", lambda m: m.group(0).replace(" ", "\0"), text)
            return super()._fill_text(glued, width, indent).replace("\0", " ")
        return "".join(indent + line for line in text.splitlines(keepends=True))


def describe_scenario_defaults(parser: argparse.ArgumentParser) -> None:
    """Say what the defaults of the scenario options mean where their help does not (they
    are None: the scenario's own value; ``--set``: no override)."""
    for action in parser._actions:
        text = action.help or ""
        if not action.option_strings or "(default" in text or action.help is None:
            continue
        if action.default is None:
            action.help = f"{text} (default: the scenario's)"
        elif action.default == []:
            action.help = f"{text} (default: none)"


def add_backend_options(group: Any) -> None:
    """``--workers`` and ``--ray`` (:func:`evolve.core.backends.make_backend`)."""
    group.add_argument(
        "--workers",
        type=int,
        default=None,
        help=f"processes (default: all cores; 1 = in this process; at most "
        f"{WORKERS_PER_CORE} per core)",
    )
    group.add_argument(
        "--ray",
        default=None,
        metavar="auto|local|ADDRESS",
        help="run on Ray instead, with the 'cluster' extra (default: not used)",
    )


# ---------------------------------------------------------------------- options from fields


def flag_of(name: str) -> str:
    """The command-line flag of a config field (``episodes_per_eval`` ->
    ``--episodes-per-eval``)."""
    return "--" + name.replace("_", "-")


def option_flags(options: Iterable[Option]) -> dict[str, str]:
    """``field -> flag`` for the options :func:`add_field_options` makes."""
    return {name: flag_of(name) for _, name in options}


def _show(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def add_field_options(group: Any, options: Iterable[Option]) -> None:
    """One option per (config class, field), typed, defaulted and documented by the field:
    its docstring, its range (``in [1, 100000]``) and its default."""
    for cls, name in options:
        f = {f.name: f for f in dataclasses.fields(cls)}[name]
        default = f.default
        choices = f.metadata.get("choices")
        bounds = f.metadata.get("range")
        group.add_argument(
            flag_of(name),
            # the syntax here, stating the range; the range itself when the config is made
            type=None
            if choices
            else number_text_reader(bounds, whole=isinstance(default, int), check=False),
            choices=choices,
            default=default,
            help=(
                f"{field_docs(cls)[name].rstrip('.')}"
                + ("" if bounds is None else f"; in {bounds.text}")
                + f" (default: {_show(default)})"
            ).replace("%", "%%"),
        )


def field_values(args: argparse.Namespace, cls: type, options: Iterable[Option]) -> dict[str, Any]:
    """The parsed values of the options that are fields of ``cls`` (others keep the
    field defaults when ``cls`` is built from them)."""
    return {name: getattr(args, name) for owner, name in options if owner is cls}


def field_message(exc: FieldError, flags: dict[str, str]) -> str:
    """``exc`` with its field replaced by the flag that sets it (if one does); a product
    of settings (:class:`BudgetError`) names each one's flag."""
    if isinstance(exc, BudgetError):
        return " x ".join(flags.get(f, f) for f in exc.factors) + f": {exc.detail}"
    flag = flags.get(exc.field)
    return str(exc) if flag is None else f"{flag}: {exc.detail}"


# ---------------------------------------------------------------------- stops


EXIT_TERMINATED = 128 + signal.SIGTERM
"""Exit status after SIGTERM (143)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that a command stops as after Ctrl-C (the
    same clean-up and resume hint), but exits with :data:`EXIT_TERMINATED`."""


def stop_word(exc: KeyboardInterrupt) -> str:
    """``terminated`` (SIGTERM) or ``interrupted`` (Ctrl-C), to start the stop line."""
    return "terminated" if isinstance(exc, Terminated) else "interrupted"


def stop_status(exc: KeyboardInterrupt) -> int:
    """The exit status of a stop: 143 after SIGTERM, 130 after Ctrl-C."""
    forget_unhandled_interrupt()
    return EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED


def write_stop_line(exc: KeyboardInterrupt, text: str) -> None:
    """The one stderr line of a stop: ``interrupted``/``terminated`` then ``text`` (after
    Ctrl-C on a fresh line, as the terminal has echoed ``^C``)."""
    lead = "" if isinstance(exc, Terminated) else "\n"
    sys.stderr.write(f"{lead}{stop_word(exc)}{text}\n")


def _ignore_signal(signum: int, frame: Any) -> None:
    """A second SIGTERM while the first one is being handled: the command is already
    stopping (a Python-level handler, so child processes start with the default)."""


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """While inside, SIGTERM raises :class:`Terminated` in the main thread (once), so a
    command shuts its workers down and keeps its finished work as after Ctrl-C."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminate(signum: int, frame: Any) -> None:
        signal.signal(signal.SIGTERM, _ignore_signal)
        raise Terminated

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


# ---------------------------------------------------------------------- running a command


def run_guarded(
    command: Callable[[], int],
    flags: dict[str, str],
    errors: tuple[type[Exception], ...] = (),
    *,
    hint: str = "",
) -> int:
    """Run ``command``; bad input (the usual kinds plus ``errors``) becomes one stderr line
    and :data:`EXIT_USAGE`; Ctrl-C or SIGTERM the line ``interrupted`` or ``terminated``
    followed by ``hint``, and :data:`EXIT_INTERRUPTED` or :data:`EXIT_TERMINATED`.

    A write that fails (a full disk, stdout to ``/dev/full``) is bad output, not a crash:
    one line (``error: stdout: No space left on device``) and :data:`EXIT_USAGE`, with
    every file written atomically left as it was."""
    from policies import PolicyError

    try:
        with sigterm_as_interrupt(), stdout_checked():
            return command()
    except FieldError as exc:
        sys.stderr.write(f"error: {field_message(exc, flags)}\n")
        return EXIT_USAGE
    except (ScenarioError, PolicyError, OutputError, UsageError, *errors) as exc:
        sys.stderr.write(f"error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt as exc:
        write_stop_line(exc, hint)
        return stop_status(exc)
    except BrokenPipeError:
        return 0
    except OSError as exc:  # any other failed read or write: one line, never a traceback
        sys.stderr.write(f"error: {describe_os_error(exc)}\n")
        return EXIT_USAGE


def parse_args(
    parser: argparse.ArgumentParser, argv: Sequence[str] | None
) -> argparse.Namespace | int:
    """The parsed options, or the exit status when there are none to run with: ``--help``
    (0, the help printed) or bad options (already reported by the parser)."""
    try:
        with stdout_checked():  # --help into a full stdout
            try:
                return parser.parse_args(argv)
            except SystemExit as exc:
                return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    except OutputError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return EXIT_USAGE
    except BrokenPipeError:
        return 0


def command_main(
    argv: Sequence[str] | None,
    parser: argparse.ArgumentParser,
    command: Callable[[argparse.Namespace], int],
    *,
    flags: dict[str, str],
    errors: tuple[type[Exception], ...] = (),
    hint: str = "",
    more_flags: Callable[[argparse.Namespace], dict[str, str]] | None = None,
) -> int:
    """A whole command line: parse ``argv`` with ``parser``, run ``command`` under
    :func:`run_guarded`; an error about a config field is reported under its flag in
    ``flags`` (``field -> flag``), to which ``more_flags`` may add flags that depend on
    the options given."""
    args = parse_args(parser, argv)
    if isinstance(args, int):
        return args
    flags = dict(flags)
    if more_flags is not None:
        flags.update(more_flags(args))
    return run_guarded(lambda: command(args), flags, errors, hint=hint)


# ---------------------------------------------------------------------- output folders


OUT_RULE = (
    "a command creates at most the last folder of this path; everything above it must "
    "exist and be writable"
)
"""The output-folder rule, as the ``--out`` help texts state it."""


def _probe(folder: Path) -> None:
    """Create and remove a temporary file in ``folder`` (OSError if that fails)."""
    fd, probe = tempfile.mkstemp(prefix=".write-test.", dir=folder)
    os.close(fd)
    os.unlink(probe)


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def check_out(out: Path, flag: str = "--out") -> None:
    """:class:`OutputError` unless ``out`` may be used as an output folder, without
    creating anything: an existing writable folder, or a new name in an existing
    writable folder (the rule of :data:`OUT_RULE`)."""
    where = f"{flag} {out}"
    if out.exists() or out.is_symlink():
        if not out.is_dir():
            raise OutputError(f"{where}: exists and is not a folder")
        folder = out
    else:
        folder = out.parent if str(out.parent) else Path(".")
        if not folder.exists():
            raise OutputError(
                f"{where}: folder {folder} does not exist (create it first: a command "
                f"creates only the last folder of an output path)"
            )
        if not folder.is_dir():
            raise OutputError(f"{where}: {folder} is not a folder")
    try:
        _probe(folder)
    except OSError as exc:
        raise OutputError(f"{where}: cannot write in {folder} ({_reason(exc)})") from None


def prepare_out(out: Path, flag: str = "--out", *, default: bool = False) -> None:
    """Check ``out`` (:func:`check_out`) and create it: only its last component, or also
    its parent when ``out`` is a command's default (``runs/NAME``)."""
    if default and not out.parent.exists():
        try:
            out.parent.mkdir(parents=True)
        except OSError as exc:
            raise OutputError(
                f"{flag} {out}: cannot create {out.parent} ({_reason(exc)})"
            ) from None
    check_out(out, flag)
    try:
        out.mkdir(exist_ok=True)
        _probe(out)
    except OSError as exc:
        raise OutputError(f"{flag} {out}: cannot write there ({_reason(exc)})") from None


def command_text(prog: str) -> str:
    """How a claim file names the command that holds a folder (``evolve --seed 1 ...``)."""
    import shlex

    return shlex.join([prog, *sys.argv[1:]])


@contextlib.contextmanager
def claimed_out(
    out: Path, flag: str = "--out", *, default: bool = False, prog: str = "", part: str = ""
) -> Iterator[FolderClaim]:
    """Create ``out`` (:func:`prepare_out`) and claim it for the block
    (:func:`shepherd2d.fileio.claim_folder`): a second run into the same folder is refused
    in one line naming it and the holder, before it reads anything there.  Everything a
    command checks about the folder's contents (a run to resume, results not to overwrite)
    is checked inside, under the claim.  A folder this call created and the block left
    empty (a refusal) is removed again.  With ``part``, only that part's files are claimed
    (:func:`shepherd2d.fileio.claim_folder`)."""
    created = not (out.exists() or out.is_symlink())
    prepare_out(out, flag, default=default)
    claim = claim_folder(out, flag=flag, command=command_text(prog) if prog else "", part=part)
    try:
        yield claim
    finally:
        claim.release()
        if created:
            with contextlib.suppress(OSError):
                out.rmdir()  # only if empty: a refused run leaves no folder behind


@contextlib.contextmanager
def claimed_folders(
    folders: Sequence[Path], flag: str = "--out", *, prog: str = ""
) -> Iterator[None]:
    """:func:`claimed_out` for several folders at once (a study and its sweeps)."""
    with contextlib.ExitStack() as stack:
        for folder in folders:
            stack.enter_context(claimed_out(folder, flag, prog=prog))
        yield


# ---------------------------------------------------------------------- settings that do nothing


def check_unused_settings(config: Any, flags: dict[str, str]) -> None:
    """:class:`UsageError` for a setting given a value that another setting makes void (an
    option silently overridden): the validation's candidates or scope without validation
    episodes."""
    from ..core.config import EvolveConfig

    defaults = EvolveConfig()
    if config.validation_episodes == 0:
        for name in ("validation_candidates", "validation_scope"):
            if getattr(config, name) != getattr(defaults, name):
                raise UsageError(
                    f"{flags.get(name, name)}: has no effect with "
                    f"{flags.get('validation_episodes', 'validation_episodes')} 0 (nothing "
                    "is validated); drop it or validate"
                )


def stderr_is_terminal() -> bool:
    """Whether standard error is a terminal: progress bars are drawn only there (in a log
    their carriage returns would be noise), every command prints plain lines otherwise."""
    stream = sys.stderr
    try:
        return stream is not None and stream.isatty()
    except (AttributeError, ValueError, OSError):
        return False


def check_video_tools(skip_flag: str) -> None:
    """:class:`UsageError` in one line, before any work, when the comparison video could not
    be made: ffmpeg (imageio-ffmpeg's) is missing; ``skip_flag`` is how to do without."""
    try:
        from shepherd2d.render.video import ffmpeg_problem
    except ImportError:  # no renderer at all: the run warns and skips the video itself
        return
    problem = ffmpeg_problem()
    if problem is not None:
        raise UsageError(f"{problem}; the comparison video needs it ({skip_flag} to skip it)")


def remove_stale_temporaries(out: Path, names: Iterable[str]) -> None:
    """Remove what a killed writer left in ``out`` (the folder is this run's now): the
    temporary files ``.NAME.*`` that atomic writes of ``names`` make and rename."""
    for name in names:
        for path in out.glob(f".{name}.*"):
            if path.is_file() and not path.is_symlink():
                with contextlib.suppress(OSError):
                    path.unlink()


# ---------------------------------------------------------------------- the tools' scripts


def run_tool(name: str, body: Callable[[], int]) -> int:
    """Run a script of ``tools/`` as the command lines run: output that fails (a full
    disk, an unwritable folder, bad input) is one line ``NAME: ...`` and exit status 2, a
    reader that leaves early (``| head``) ends the script quietly with status 0, Ctrl-C
    is one line and 130.  A script's own refusals (``SystemExit(2)``) pass through."""
    from policies import PolicyError

    try:
        with sigterm_as_interrupt(), stdout_checked():
            return body()
    except BrokenPipeError:
        return 0
    except FieldError as exc:
        sys.stderr.write(f"{name}: {exc}\n")
        return EXIT_USAGE
    except (ScenarioError, PolicyError, OutputError, UsageError) as exc:
        sys.stderr.write(f"{name}: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt as exc:
        write_stop_line(exc, "")
        return stop_status(exc)
    except OSError as exc:
        sys.stderr.write(f"{name}: {describe_os_error(exc)}\n")
        return EXIT_USAGE
