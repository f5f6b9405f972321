"""The run folder's files that a resume rebuilds the run from, written each generation.

Files in the run folder, each generation's writes O(1) in the number of generations:

- ``history.csv`` -- generation, best, mean, median, worst, best_so_far (training fitness),
  episodes (training episodes run), top_validation, top_validation_success (the generation's
  top individual on the validation episodes; empty without validation), seconds.  One row
  is *appended* per generation (and flushed to disk) before the checkpoint is written.
- ``cmaes.jsonl`` (CMA-ES only) -- one line per generation, appended likewise: the values
  pycma was told, a SHA-256 of the generation's solutions and the step size after the
  tell.  A resume rebuilds pycma's ES by replaying them (:class:`evolve.core.cmaes.CMAES`),
  nothing is pickled.
- ``best.pt`` -- the network the run returns now, with metadata.
- ``checkpoint`` -- JSON: the run's settings, the searcher's state (the GA's next
  chains; for CMA-ES the number of lines of ``cmaes.jsonl`` it has told and their
  SHA-256), the number of generations done, the best individual, the validated candidate
  the run would return so far, the run's end (:attr:`evolve.core.run.RunState.final`,
  :attr:`~evolve.core.run.RunState.reopen`) and ``history.csv``'s last row.  It holds
  nothing that grows with the history: the GA's chains are the only part that grows, one
  seed per generation of descent (the genome itself, :mod:`evolve.core.ga`).  No random
  generator state needs saving: every draw comes from ``SeedSequence([seed, generation,
  stream])``.

Kill safety.  Each generation, the checkpoint -- the resume point, which also holds the
generation's history row and CMA-ES line -- and ``best.pt`` are written to temporary
files and renamed into place, the checkpoint first; then the row and the line are
appended to the logs and synced to disk.  A run killed at any instant leaves a folder
that resumes: the logs may lack the checkpoint's last generation (taken from the
checkpoint) or hold half a line after it (dropped), and ``best.pt`` may still be the
previous generation's; the resume rewrites the logs and ``best.pt`` before it goes on.

(:mod:`evolve.watch.report` adds ``convergence.png``, ``heldout.json`` and the video at the end.)

Resuming gives the same files as the run that never stopped, also with a larger
``--generations`` (the run's end is undone first, :meth:`evolve.core.run.RunState.continue_to`),
except for the ``seconds`` column (wall time of each generation), which is kept from the run
that measured it.  A checkpoint is validated field by field against what this module writes
before anything is resumed from it (:func:`load_checkpoint`).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from policies.mlp import MAX_WEIGHT, N_PARAMS
from policies.policy_file import policy_bytes
from shepherd2d.fileio import (
    OutputError,
    format_problem,
    signals_deferred,
    write_failure,
    write_files_atomic,
)

from ..core.cmaes import ReplayError
from ..core.config import RunConfig
from ..core.ga import SEED_LIMIT
from ..core.problem import ENCODINGS, entry_weights, episode_seeds
from ..core.run import Observer, RunState, make_searcher

CHECKPOINT_FORMAT = "shepherd2d-evolve-checkpoint"
CHECKPOINT_VERSION = 3
"""Version 3: the history and CMA-ES's told values live in append-only files beside the
checkpoint; version 2 (everything in the checkpoint) is still read."""
READ_VERSIONS = (2, 3)
HISTORY_COLUMNS = (
    "generation",
    "best",
    "mean",
    "median",
    "worst",
    "best_so_far",
    "episodes",
    "top_validation",
    "top_validation_success",
    "seconds",
)
OPTIONAL_COLUMNS = ("top_validation", "top_validation_success")
"""History values that are empty (None) when the run validates nothing."""
HISTORY_NAME = "history.csv"
CMAES_LOG = "cmaes.jsonl"
"""CMA-ES's append-only log of told generations."""
MAX_CHECKPOINT_BYTES = 2**30
"""Largest checkpoint read (a GA's chains grow by one seed per generation: 100,000
generations of 10,000 individuals would be some 10 GB, which no resume reads)."""
ENTRY_KEYS = ("fitness", "generation", "success_rate", "mean_steps", "episode_seeds")
VALIDATION_KEYS = ("validation_fitness", "validation_success_rate", "validation_mean_steps")


class CheckpointError(ValueError):
    """A checkpoint cannot be resumed (missing, corrupt, or from other settings); the
    message is one line naming the file."""


def first_difference(old: Any, new: Any, path: str = "") -> str | None:
    """The dotted path of the first field where two JSON-like values differ, or None."""
    if isinstance(old, dict) and isinstance(new, dict):
        for key in sorted(set(old) | set(new), key=str):
            sub = f"{path}.{key}" if path else str(key)
            if key not in old or key not in new:
                return sub
            found = first_difference(old[key], new[key], sub)
            if found:
                return found
        return None
    return None if old == new else (path or "value")


def lookup_path(data: Any, path: str) -> Any:
    """The value at a dotted path of :func:`first_difference` (``"(absent)"`` if none)."""
    for key in path.split("."):
        if not isinstance(data, dict) or key not in data:
            return "(absent)"
        data = data[key]
    return data


# ---------------------------------------------------------------------- writing


def history_line(row: dict[str, Any]) -> str:
    """One row of ``history.csv`` (floats as ``repr``: every bit is kept)."""

    def cell(column: str, value: Any) -> str:
        if value is None:
            return ""
        return str(int(value)) if column in ("generation", "episodes") else repr(value)

    return ",".join(cell(c, row[c]) for c in HISTORY_COLUMNS) + "\n"


def history_digest(rows: Sequence[dict[str, Any]], digest: Any = None) -> Any:
    """SHA-256 (a hashlib object, updated in place if given) of history rows without their
    ``seconds``: what the checkpoint records of ``history.csv``, the same whether or not a
    run was resumed, so a row changed by hand is found."""
    digest = digest if digest is not None else hashlib.sha256()
    for row in rows:
        digest.update(history_line({**row, "seconds": None}).encode())
    return digest


def history_csv(history: Sequence[dict[str, Any]]) -> str:
    """``history.csv`` as a whole: the header, then one :func:`history_line` per row."""
    return ",".join(HISTORY_COLUMNS) + "\n" + "".join(history_line(row) for row in history)


def cmaes_line(told: Sequence[float], asked: str, sigma: float) -> str:
    """One line of ``cmaes.jsonl``: a generation's told values, digest and step size."""
    line = {"told": list(told), "asked_sha256": asked, "sigma": sigma}
    return json.dumps(line, allow_nan=False) + "\n"


def cmaes_lines(ga: Any) -> list[str]:
    """Every told generation of a CMA-ES searcher as :func:`cmaes_line` lines."""
    return [cmaes_line(t, a, s) for t, a, s in zip(ga.told, ga.asked, ga.sigmas, strict=True)]


def _searcher_state(
    config: RunConfig, state: RunState, log_digest: str | None, last: Sequence[str]
) -> dict:
    if config.algorithm == "ga":
        return state.ga.state_dict()
    import cma

    ga = state.ga
    return {
        "generation": ga.generation,
        "log": CMAES_LOG,
        "log_sha256": log_digest,
        # the last told generation, also here: the log is appended after the checkpoint
        "last": json.loads(last[-1])
        if last
        else (
            json.loads(cmaes_line(ga.told[-1], ga.asked[-1], ga.sigmas[-1])) if ga.told else None
        ),
        "cma_version": cma.__version__,
    }


def compact_archive(config: RunConfig, state: RunState) -> list[dict[str, Any]]:
    """What a resume needs of the archive: the candidate the run would return so far (the
    earliest of the best validated), as :meth:`evolve.core.run.Evolution._chosen` picks
    it.  Every later choice compares with that one alone (the others lie below it or tie
    it later), so a run resumed from it chooses as the run that kept them all."""
    if not state.archive:
        return []
    best = max(enumerate(state.archive), key=lambda p: (p[1]["validation_fitness"], -p[0]))[1]
    return [best]


def checkpoint_text(
    config: RunConfig,
    state: RunState,
    log_digest: str | None = None,
    last: Sequence[str] = (),
    rows_digest: str | None = None,
) -> str:
    """The checkpoint file's text: the state and the settings a resume must repeat
    (``log_digest``: the SHA-256 of ``cmaes.jsonl``'s lines, CMA-ES only; ``last``: the
    generation's line of it, if at hand)."""
    from shepherd2d import __version__

    data = {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_VERSION,
        "shepherd2d_version": __version__,
        "config": config.identity(),
        "generations": config.generations,
        "completed": state.completed,
        "ga": _searcher_state(config, state, log_digest, last),
        "rng": {
            "scheme": "numpy Generator(PCG64(SeedSequence([seed, generation, stream]))); "
            + (
                "streams: 0 initial population, 1 episode seeds, 2 offspring"
                if config.algorithm == "ga"
                else "streams: 0 initial mean (the GA's first individual), 1 episode seeds, "
                "2 pycma's normal samples of the generation"
            ),
            "seed": config.ga.seed,
            "next_generation": state.ga.generation,
        },
        "best": state.best,
        "archive": compact_archive(config, state),
        "final": state.final,
        "reopen": state.reopen,
        "history": {
            "file": HISTORY_NAME,
            "rows": len(state.history),
            "last": state.history[-1] if state.history else None,
            "sha256": rows_digest or history_digest(state.history).hexdigest(),
        },
    }
    return json.dumps(data, indent=1, allow_nan=False) + "\n"


def _append_synced(path: Path, lines: Sequence[str], *, header: str = "") -> None:
    """Append ``lines`` to ``path`` (created with ``header`` if missing) and sync them to
    disk; an OSError is an :class:`OutputError` naming the file."""
    created = not path.exists()
    try:
        with path.open("a") as f:
            if created:
                f.write(header)
            f.write("".join(lines))
            f.flush()
            os.fsync(f.fileno())
        if created:  # the new name itself, before the checkpoint that vouches for it
            _sync_folder(path.parent)
    except OSError as exc:
        raise write_failure(path, exc) from None


def _sync_folder(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - a folder that cannot be opened (Windows)
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some file systems cannot sync a folder
        pass
    finally:
        os.close(fd)


RUN_FILES = ("best.pt", HISTORY_NAME, "checkpoint", CMAES_LOG)
"""The files :class:`RunFiles` writes after every generation (``cmaes.jsonl``: CMA-ES)."""


class RunFiles(Observer):
    """Writes the run folder's files after every generation (the module docstring's
    order: the logs appended and synced, then ``best.pt`` and ``checkpoint`` together),
    so an interrupted run loses at most the generation it was in.

    :attr:`saved` is the number of generations the checkpoint holds, so a stop reports
    only what is on disk.  A run that starts from a loaded state calls :meth:`rewrite`
    first, which makes both logs hold exactly the state's generations."""

    def __init__(self, out_dir: Path, config: RunConfig, *, saved: int = 0) -> None:
        self.out_dir = out_dir
        self.config = config
        self.saved = saved
        """Generations finished and on disk."""
        self._rows = saved
        """History rows (and CMA-ES lines) on disk."""
        self._digest = hashlib.sha256()
        """SHA-256 of the CMA-ES lines on disk so far."""
        self._rows_digest = hashlib.sha256()
        """:func:`history_digest` of the history rows on disk so far."""

    def rewrite(self, state: RunState) -> None:
        """Make the logs hold exactly ``state``'s generations, each file written
        atomically: a resume adds the generation a killed run checkpointed but had not
        logged yet, drops anything after it, and writes the last row as
        :meth:`~evolve.core.run.RunState.continue_to` left it."""
        files: dict[Path, str | bytes] = {self.out_dir / HISTORY_NAME: history_csv(state.history)}
        self._rows_digest = history_digest(state.history)
        self._digest = hashlib.sha256()
        if self.config.algorithm == "cmaes":
            lines = cmaes_lines(state.ga)
            for line in lines:
                self._digest.update(line.encode())
            files[self.out_dir / CMAES_LOG] = "".join(lines)
        with signals_deferred():
            write_files_atomic(files)
            self._rows = len(state.history)

    def on_generation(self, state: RunState, record: dict[str, float]) -> None:
        self.write(state)

    def write(self, state: RunState) -> None:
        """The generation's files from ``state`` (whose best individual must exist).  A
        failed write (a full disk) or a stop leaves the previous generation's checkpoint
        and ``best.pt``, and the logs of the generations that checkpoint holds (or one
        fewer, which the checkpoint itself records)."""
        assert state.best is not None
        weights = entry_weights(state.best, self.config.ga.sigma)
        cmaes = self.config.algorithm == "cmaes"
        k = self._rows
        lines: list[str] = []
        if cmaes:
            ga = state.ga
            lines = [
                cmaes_line(t, a, s)
                for t, a, s in zip(ga.told[k:], ga.asked[k:], ga.sigmas[k:], strict=True)
            ]
        digest = self._digest.copy()
        for line in lines:
            digest.update(line.encode())
        rows_digest = history_digest(state.history[k:], self._rows_digest.copy())
        with signals_deferred():  # the checkpoint is the resume point: written first
            files: dict[Path, str | bytes] = {
                self.out_dir / "checkpoint": checkpoint_text(
                    self.config,
                    state,
                    digest.hexdigest() if cmaes else None,
                    lines[-1:],
                    rows_digest.hexdigest(),
                ),
                self.out_dir / "best.pt": policy_bytes(
                    weights, best_metadata(self.config, state.best)
                ),
            }
            write_files_atomic(files)
            self.saved = state.completed  # inside: a held Ctrl-C lands after this
            new = state.history[k:]
            if new or not (self.out_dir / HISTORY_NAME).exists():
                _append_synced(
                    self.out_dir / HISTORY_NAME,
                    [history_line(row) for row in new],
                    header=",".join(HISTORY_COLUMNS) + "\n",
                )
            if lines:
                _append_synced(self.out_dir / CMAES_LOG, lines)
            self._digest, self._rows_digest = digest, rows_digest
            self._rows = len(state.history)


def save_checkpoint(path: Path, config: RunConfig, state: RunState) -> None:
    """Write the run's files for ``state`` into ``path``'s folder (the logs whole, then
    ``best.pt`` and the checkpoint)."""
    files = RunFiles(path.parent, config)
    files.rewrite(state)
    files.write(state)


# ---------------------------------------------------------------------- reading


def _bad(field: str) -> ValueError:
    return ValueError(field)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _number(value: Any) -> bool:
    """A finite number (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _seed(value: Any) -> bool:
    """A chain seed: a whole number in [0, 2**32), as :mod:`evolve.core.ga` draws them."""
    return _is_int(value) and 0 <= value < SEED_LIMIT


def _weight(value: Any) -> bool:
    """A weight a network can compute with (:data:`policies.mlp.MAX_WEIGHT`)."""
    return _number(value) and abs(value) <= MAX_WEIGHT


def _in(value: Any, low: float, high: float) -> bool:
    return _number(value) and low <= value <= high


def check_genome(config: RunConfig, genome: Any, generation: int, field: str) -> None:
    """ValueError naming ``field`` unless ``genome`` is what the searcher writes for an
    individual of ``generation``: a GA chain of at most ``generation`` seeds, or CMA-ES's
    135 weights."""
    if config.algorithm == "ga":
        if not (
            isinstance(genome, list)
            and 1 <= len(genome) <= generation
            and all(_seed(s) for s in genome)
        ):
            raise _bad(f"{field}.chain")
    elif not (
        isinstance(genome, list) and len(genome) == N_PARAMS and all(_weight(w) for w in genome)
    ):
        raise _bad(f"{field}.weights")


def check_entry(
    config: RunConfig,
    entry: Any,
    completed: int,
    field: str,
    *,
    validated: bool,
    chosen: bool = False,
) -> None:
    """ValueError naming the first bad field of a record of an individual, checked against
    what :meth:`evolve.core.run.Evolution.run_generation` writes: its genome, training
    figures and episode seeds (the generation's own), validation figures (``validated``)
    and, for the returned choice (``chosen``), the validation's size and flag."""
    cfg, sc = config, config.scenario
    key = ENCODINGS[cfg.algorithm]
    if not isinstance(entry, dict):
        raise _bad(field)
    allowed = {key, *ENTRY_KEYS}
    if cfg.validation_episodes > 0:
        allowed |= {*VALIDATION_KEYS, "start", "final_candidate"}
        if chosen:
            allowed |= {"validation_episodes", "flagged"}
    unknown = sorted(set(entry) - allowed)
    if unknown:
        raise _bad(f"{field}.{unknown[0]}")
    for name in (key, *ENTRY_KEYS):
        if name not in entry:
            raise _bad(f"{field}.{name}")
    g = entry["generation"]
    if not (_is_int(g) and 1 <= g <= completed):
        raise _bad(f"{field}.generation")
    check_genome(cfg, entry[key], g, field)
    if not (_number(entry["fitness"]) and entry["fitness"] <= 2.0):
        raise _bad(f"{field}.fitness")
    if not _in(entry["success_rate"], 0.0, 1.0):
        raise _bad(f"{field}.success_rate")
    if not _in(entry["mean_steps"], 0.0, sc.max_steps):
        raise _bad(f"{field}.mean_steps")
    seeds = entry["episode_seeds"]
    expected = episode_seeds(cfg.ga.seed, g, cfg.episodes_per_eval)
    if not (isinstance(seeds, list) and len(seeds) >= 1 and seeds == expected[: len(seeds)]):
        raise _bad(f"{field}.episode_seeds")
    if "start" in entry and (entry["start"] != cfg.start or cfg.start == "random" or g != 1):
        raise _bad(f"{field}.start")
    if "final_candidate" in entry and entry["final_candidate"] is not True:
        raise _bad(f"{field}.final_candidate")
    has = [name in entry for name in VALIDATION_KEYS]
    if validated and not all(has):
        raise _bad(f"{field}.validation_fitness")
    if any(has):
        if not all(has):
            raise _bad(f"{field}.{VALIDATION_KEYS[has.index(False)]}")
        if not (_number(entry["validation_fitness"]) and entry["validation_fitness"] <= 2.0):
            raise _bad(f"{field}.validation_fitness")
        if not _in(entry["validation_success_rate"], 0.0, 1.0):
            raise _bad(f"{field}.validation_success_rate")
        if not _in(entry["validation_mean_steps"], 0.0, sc.max_steps):
            raise _bad(f"{field}.validation_mean_steps")
        if chosen:
            if entry.get("validation_episodes") != cfg.validation_episodes:
                raise _bad(f"{field}.validation_episodes")
            if entry.get("flagged") is not (entry["validation_success_rate"] == 0.0):
                raise _bad(f"{field}.flagged")
    elif chosen and ("validation_episodes" in entry or "flagged" in entry):
        raise _bad(f"{field}.validation_episodes")


def check_row(row: Any, generation: int, previous: dict[str, Any] | None, field: str) -> None:
    """ValueError naming the first bad value of a history row of ``generation``."""
    if not isinstance(row, dict) or set(row) != set(HISTORY_COLUMNS):
        raise _bad(field)
    for column in HISTORY_COLUMNS:
        value = row[column]
        if value is None and column in OPTIONAL_COLUMNS:
            continue
        if not _number(value):
            raise _bad(f"{field}.{column}")
    if row["generation"] != generation or not _is_int(row["generation"]):
        raise _bad(f"{field}.generation")
    if not (_is_int(row["episodes"]) and row["episodes"] >= 1):
        raise _bad(f"{field}.episodes")
    if (row["top_validation"] is None) != (row["top_validation_success"] is None):
        raise _bad(f"{field}.top_validation")
    if row["top_validation_success"] is not None and not 0 <= row["top_validation_success"] <= 1:
        raise _bad(f"{field}.top_validation_success")
    for column in ("best", "mean", "median", "worst", "best_so_far", "top_validation"):
        if row[column] is not None and row[column] > 2.0:
            raise _bad(f"{field}.{column}")
    if row["seconds"] < 0:
        raise _bad(f"{field}.seconds")
    running = row["best"] if previous is None else max(row["best"], previous["best_so_far"])
    if row["best_so_far"] != running:
        raise _bad(f"{field}.best_so_far")


def _lines(path: Path, count: int, what: str, field: str) -> list[str]:
    """The first ``count`` whole lines of ``path`` (fewer if it has fewer; none if it is
    missing); what a line after them holds is not read."""
    try:
        with path.open() as f:
            lines = [f.readline() for _ in range(count)]
    except FileNotFoundError:
        return []
    except (OSError, UnicodeDecodeError) as exc:
        raise _bad(f"{field} ({what} cannot be read: {exc})") from None
    return [line for line in lines if line.endswith("\n")]


def read_history(path: Path, rows: int, last: Any = None) -> list[dict[str, Any]]:
    """The first ``rows`` rows of ``history.csv`` as the loop recorded them; the last of
    them may be missing from the file (a kill after the checkpoint, before its row was
    appended), and is then ``last`` (the checkpoint's copy).  ValueError naming the field
    at fault."""
    lines = _lines(path, rows + 1, HISTORY_NAME, "history")
    if lines:
        header, body = lines[0], lines[1:]
    elif rows == 0 or (rows == 1 and last is not None):  # killed before its first append
        header, body = ",".join(HISTORY_COLUMNS) + "\n", []
    else:
        raise _bad("history (history.csv is missing)")
    if header.rstrip("\n") != ",".join(HISTORY_COLUMNS):
        raise _bad("history (history.csv has another header)")
    if len(body) < rows - 1 or (len(body) == rows - 1 and last is None):
        raise _bad(f"history (history.csv has {len(body)} of the {rows} rows)")
    out: list[dict[str, Any]] = []
    for i, line in enumerate(body):
        cells = line.rstrip("\n").split(",")
        if len(cells) != len(HISTORY_COLUMNS):
            raise _bad(f"history (history.csv row {i + 1})")
        row: dict[str, Any] = {}
        try:
            for column, text in zip(HISTORY_COLUMNS, cells, strict=True):
                if text == "" and column in OPTIONAL_COLUMNS:
                    row[column] = None
                elif column in ("generation", "episodes"):
                    row[column] = int(text)
                else:
                    row[column] = float(text)
        except ValueError:
            raise _bad(f"history (history.csv row {i + 1})") from None
        check_row(row, i + 1, out[-1] if out else None, f"history row {i + 1}")
        out.append(row)
    if len(out) == rows - 1:
        out.append(last)
    return out


def _cmaes_item(text: str, population: int, where: str) -> dict[str, Any]:
    try:
        item = json.loads(text)
    except ValueError:
        raise _bad(where) from None
    if not (
        isinstance(item, dict)
        and set(item) == {"told", "asked_sha256", "sigma"}
        and isinstance(item["told"], list)
        and len(item["told"]) == population
        and all(_number(v) for v in item["told"])
        and isinstance(item["asked_sha256"], str)
        and len(item["asked_sha256"]) == 64
        and _number(item["sigma"])
        and item["sigma"] > 0
    ):
        raise _bad(where)
    return item


def read_cmaes_log(
    path: Path, lines: int, population: int, digest: Any, last: Any = None
) -> dict[str, list]:
    """The first ``lines`` generations of ``cmaes.jsonl`` (told values, digests, step
    sizes), the last of which may be missing from the file and is then ``last`` (the
    checkpoint's copy); their SHA-256 must be ``digest``.  ValueError naming the field at
    fault."""
    texts = _lines(path, lines, CMAES_LOG, "ga.log")
    if len(texts) == lines - 1 and isinstance(last, dict):
        texts.append(
            cmaes_line(last.get("told", []), last.get("asked_sha256", ""), last.get("sigma", 0))
        )
    if len(texts) < lines:
        raise _bad(f"ga.log ({CMAES_LOG} has {len(texts)} of the {lines} lines)")
    told, asked, sigmas = [], [], []
    sha = hashlib.sha256()
    for i, text in enumerate(texts):
        sha.update(text.encode())
        item = _cmaes_item(text, population, f"ga.log ({CMAES_LOG} line {i + 1})")
        told.append(item["told"])
        asked.append(item["asked_sha256"])
        sigmas.append(item["sigma"])
    if lines and last != {"told": told[-1], "asked_sha256": asked[-1], "sigma": sigmas[-1]}:
        raise _bad(f"ga.last ({CMAES_LOG} is not the log this checkpoint was made with)")
    if sha.hexdigest() != digest:
        raise _bad(f"ga.log_sha256 ({CMAES_LOG} is not the log this checkpoint was made with)")
    return {"told": told, "asked_sha256": asked, "sigma": sigmas}


def _read_json(path: Path) -> Any:
    try:
        size = path.stat().st_size
        if size > MAX_CHECKPOINT_BYTES:
            raise CheckpointError(
                f"{path}: {size} bytes, more than the {MAX_CHECKPOINT_BYTES} a checkpoint may be"
            )
        text = path.read_text()
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no checkpoint to resume") from None
    except IsADirectoryError:
        raise CheckpointError(f"{path}: a folder, not a checkpoint") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{path}: cannot read checkpoint ({exc})") from None
    try:
        return json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise CheckpointError(f"{path}: corrupt checkpoint (not JSON: {exc})") from None


def load_checkpoint(path: Path, config: RunConfig) -> RunState:
    """The state in ``path`` (with the logs beside it); :class:`CheckpointError` if
    unreadable, corrupt, made by another run, or holding any field other than what
    :class:`RunFiles` writes (each field's type, size, range and consistency checked
    before anything is rebuilt from it)."""
    data = _read_json(path)
    problem = format_problem(
        data, marker=CHECKPOINT_FORMAT, version=None, what="shepherd2d evolve checkpoint"
    )
    if problem is None and data.get("format_version") not in READ_VERSIONS:
        problem = (
            f"shepherd2d evolve checkpoint format version {data.get('format_version')!r}, "
            f"this version reads {', '.join(map(str, READ_VERSIONS))}"
        )
    if problem is not None:
        raise CheckpointError(f"{path}: {problem}")
    stored = data.get("config")
    made_with = stored.get("algorithm", "ga") if isinstance(stored, dict) else None
    if made_with is not None and made_with != config.algorithm:
        raise CheckpointError(
            f"{path}: checkpoint was made with --algorithm {made_with}, this command gives "
            f"--algorithm {config.algorithm} (resume with the same --algorithm)"
        )
    diff = first_difference(stored, config.identity())
    if diff is not None:
        raise CheckpointError(
            f"{path}: checkpoint was made with {diff}={lookup_path(stored, diff)!r}, this command "
            f"gives {lookup_path(config.identity(), diff)!r} (resume with the same settings)"
        )
    try:
        return _state(path, data, config)
    except ReplayError as exc:
        raise CheckpointError(f"{path}: {exc}") from None
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
        what = exc.args[0] if exc.args else type(exc).__name__
        raise CheckpointError(f"{path}: corrupt checkpoint (bad field {what})") from None


def _state(path: Path, data: dict[str, Any], config: RunConfig) -> RunState:
    version = data["format_version"]
    completed, made_for = data["completed"], data["generations"]
    if not (_is_int(made_for) and made_for >= 1):
        raise _bad("generations")
    if not (_is_int(completed) and 0 <= completed <= made_for):
        raise _bad("completed")
    ga_state = data["ga"]
    if not isinstance(ga_state, dict) or ga_state.get("generation") != completed + 1:
        raise _bad("ga.generation")
    if version == 2:
        history = data["history"]
        if not (isinstance(history, list) and len(history) == completed):
            raise _bad("history")
    else:
        ledger = data["history"]
        if not (
            isinstance(ledger, dict)
            and ledger.get("file") == HISTORY_NAME
            and ledger.get("rows") == completed
        ):
            raise _bad("history")
        history = read_history(path.parent / HISTORY_NAME, completed, ledger.get("last"))
        last = history[-1] if history else None
        reopened = isinstance(data.get("reopen"), dict) and last == data["reopen"].get("record")
        if last != ledger.get("last") and not reopened:
            raise _bad("history.last (history.csv is not the history of this checkpoint)")
        if history:  # a resume to more generations may have undone the run's end on disk
            history[-1] = ledger["last"]
        if history_digest(history).hexdigest() != ledger.get("sha256"):
            raise _bad("history.sha256 (history.csv is not the history of this checkpoint)")
    for i, row in enumerate(history):
        check_row(row, i + 1, history[i - 1] if i else None, f"history row {i + 1}")
    m = config.ga.population
    if config.algorithm == "ga":
        population = ga_state["population"]
        if not (isinstance(population, list) and len(population) == m):
            raise _bad("ga.population")
        for chain in population:
            check_genome(config, chain, completed + 1, "ga.population")
        searcher_state = ga_state
    elif version == 2:
        searcher_state = ga_state
        for values in searcher_state.get("told", []):
            if not (isinstance(values, list) and all(_number(v) for v in values)):
                raise _bad("ga.told")
    else:
        if ga_state.get("log") != CMAES_LOG:
            raise _bad("ga.log")
        log = read_cmaes_log(
            path.parent / CMAES_LOG, completed, m, ga_state.get("log_sha256"), ga_state.get("last")
        )
        searcher_state = {"generation": completed + 1, **log}
    validating = config.validation_episodes > 0
    best = data["best"]
    if completed == 0:
        if best is not None:
            raise _bad("best")
    else:
        check_entry(config, best, completed, "best", validated=False, chosen=True)
    lists: dict[str, list[dict[str, Any]]] = {}
    for name in ("archive", "final"):
        value = data.get(name, [])
        if not isinstance(value, list) or (value and not validating):
            raise _bad(name)
        for k, entry in enumerate(value):
            check_entry(config, entry, completed, f"{name}[{k}]", validated=True)
        lists[name] = value
    reopen = data.get("reopen")
    ended = completed == made_for and completed > 0
    if version == 3 and ended:
        if not (isinstance(reopen, dict) and set(reopen) == {"best", "record"}):
            raise _bad("reopen")
        check_entry(config, reopen["best"], completed, "reopen.best", validated=False, chosen=True)
        check_row(
            reopen["record"], completed, history[-2] if completed > 1 else None, "reopen.record"
        )
    elif reopen is not None or (lists["final"] and version == 3):
        raise _bad("reopen" if reopen is not None else "final")
    if version == 2 and ended and config.generations > completed:
        raise _bad(
            "generations (a version-2 checkpoint of a finished run cannot be resumed to more "
            "generations: it does not record the run before its end)"
        )
    ga = make_searcher(config, searcher_state)
    return RunState(
        ga=ga,
        completed=completed,
        history=history,
        best=best,
        archive=lists["archive"],
        final=lists["final"],
        reopen=reopen if version == 3 else None,
    )


# ---------------------------------------------------------------------- the policy file


def best_metadata(config: RunConfig, best: dict[str, Any]) -> dict[str, Any]:
    """What a policy file records of the run that made it (enough to repeat the run)."""
    sc = config.scenario
    return {
        "noise": {
            "actuation": sc.actuation_noise,
            "perception": sc.perception_noise,
            "model": sc.model.noise_model,
        },
        "seed": config.ga.seed,
        "fitness": best["fitness"],
        "fitness_definition": f"Eq. 14: 2 - D/MaxD - t/MaxE, D = {config.distance} GCM-goal "
        f"distance, mean over {config.episodes_per_eval} episodes",
        "generation": best["generation"],
        "success_rate": best["success_rate"],
        "episode_seeds": best["episode_seeds"],
        "selection": (
            f"racing in {config.racing_stages} stage(s) of {list(config.racing_counts())} "
            "episodes; "
            + (
                f"chosen on {config.validation_episodes} validation episodes (seeds from "
                "2*10^9) among "
                + ("the seeded start's network, " if config.start != "random" else "")
                + ("each generation's top and " if config.validation_scope == "generations" else "")
                + f"the final generation's top {config.validation_candidates}"
                if config.validation_episodes > 0
                else "the last generation's fittest"
            )
        ),
        **_searcher_metadata(config, best),
        "scenario": sc.to_dict(),
        "dogs": sc.n_dogs,
        "trained_by": "python -m evolve",
    } | (
        {
            "validation": {
                "episodes": config.validation_episodes,
                "fitness": best["validation_fitness"],
                "success_rate": best["validation_success_rate"],
                "mean_steps": best["validation_mean_steps"],
            },
            "flagged": best["flagged"],
        }
        if "validation_fitness" in best
        else {}
    )


def _searcher_metadata(config: RunConfig, best: dict[str, Any]) -> dict[str, Any]:
    """What a policy file records of the searcher: a GA's chain, sigma and settings (as
    before CMA-ES existed), or ``algorithm: cmaes`` and pycma's settings (the weights are
    the file's tensors)."""
    if config.algorithm == "ga":
        return {
            "chain": best["chain"],
            "sigma": config.ga.sigma,
            "ga": {
                "population": config.ga.population,
                "truncation": config.ga.truncation,
                "elite": config.ga.elite,
                "episodes_per_eval": config.episodes_per_eval,
                "distance": config.distance,
                **config.protocol(),
            },
        }
    import cma

    return {
        "algorithm": config.algorithm,
        "cmaes": {
            "popsize": config.ga.population,
            "sigma0": config.ga.sigma,
            "x0": (
                "Strombom's rule as the network (evolve.core.problem.strombom_weights)"
                if config.start == "strombom"
                else "the GA's first initial individual of the seed (evolve.core.problem."
                "initial_weights)"
            ),
            "cma_version": cma.__version__,
            "episodes_per_eval": config.episodes_per_eval,
            "distance": config.distance,
            **config.protocol(),
            **config.variant(),
        },
    }


__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "CMAES_LOG",
    "HISTORY_COLUMNS",
    "RUN_FILES",
    "CheckpointError",
    "OutputError",
    "RunFiles",
    "best_metadata",
    "check_entry",
    "checkpoint_text",
    "first_difference",
    "history_csv",
    "load_checkpoint",
    "lookup_path",
    "read_history",
    "save_checkpoint",
]
