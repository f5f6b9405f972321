"""Bad input and stops of ``python -m evolve`` and ``python -m evolve.sweep``.

The project's rules: one stderr line naming the flag or file, exit status 2, no
traceback, nothing already written lost or half-written; Ctrl-C exits 130 and SIGTERM
143, each with one line saying how to continue; output folders follow one rule (a command
creates at most the last component of an output path).
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support import ROOT

from evolve.cli.common import Terminated
from evolve.cli.evolve import main as evolve_main
from evolve.cli.sweep import build_parser as sweep_parser
from evolve.cli.sweep import config_from_args as sweep_config
from evolve.cli.sweep import main as sweep_main
from evolve.study.sweep import default_sweep_folder, inspect_folder, remove_sweep_files

TINY = [
    "--noise",
    "0.6",
    "--population",
    "4",
    "--generations",
    "2",
    "--episodes-per-eval",
    "1",
    "--max-steps",
    "100",
    "--heldout",
    "0",
    "--no-video",
    "--no-progress",
    "--workers",
    "1",
]
"""A tiny ``python -m evolve`` run (well under a second in-process)."""
SWEEP = [
    "--noise-levels",
    "0,0.5",
    "--runs",
    "1",
    "--population",
    "4",
    "--generations",
    "2",
    "--episodes-per-eval",
    "1",
    "--eval-episodes",
    "2",
    "--max-steps",
    "100",
    "--no-figures",
    "--workers",
    "1",
]
"""A tiny sweep (8 jobs, about a second in-process)."""


def _one_line(code: int, err: str, *words: str, status: int = 2) -> str:
    assert code == status, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and "Errno" not in err
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def _tree(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` and a hash of its bytes."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _sweep_cfg(argv: list[str]):
    return sweep_config(sweep_parser().parse_args(argv))


# ---------------------------------------------------------------------- the output-folder rule

ROOT_BYPASSES_MODES = os.geteuid() == 0 if hasattr(os, "geteuid") else False


def _bad_out(kind: str, tmp_path: Path) -> tuple[Path, Path]:
    """(a bad output path, the deepest folder that must stay as it was)."""
    if kind == "missing parents":
        return Path("/nonexistent-shepherd2d/deep/o"), Path("/nonexistent-shepherd2d")
    if kind == "missing parent in tmp":
        return tmp_path / "a" / "b", tmp_path / "a"
    if kind == "under a file":
        blocker = tmp_path / "file"
        blocker.write_text("keep me")
        return blocker / "o", blocker
    if kind == "is a file":
        blocker = tmp_path / "file"
        blocker.write_text("keep me")
        return blocker, blocker
    if kind == "read-only dir":
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o555)
        return ro / "o", ro / "o"
    return Path(kind), Path(kind)  # /proc paths: never writable, even by root


BAD_OUTS = [
    "missing parents",
    "missing parent in tmp",
    "under a file",
    "is a file",
    "/proc/x/out",
    "/proc/shepherd2d-out",
    "/proc/self",
    pytest.param(
        "read-only dir",
        marks=pytest.mark.skipif(ROOT_BYPASSES_MODES, reason="root writes in a 0555 folder"),
    ),
]


@pytest.mark.parametrize("kind", BAD_OUTS)
@pytest.mark.parametrize(
    "command",
    [
        "evolve --out",
        "sweep --out",
        "sweep --install-policies",
    ],
)
def test_an_unusable_output_path_is_one_line_before_any_work(command, kind, tmp_path, capsys):
    bad, keep = _bad_out(kind, tmp_path)
    before = keep.exists(), keep.is_file() and keep.read_bytes()
    good = tmp_path / "good"
    if command == "evolve --out":
        code = evolve_main([*TINY, "--out", str(bad)])
    elif command == "sweep --out":
        code = sweep_main([*SWEEP, "--out", str(bad)])
    else:
        code = sweep_main([*SWEEP, "--out", str(good), "--install-policies", str(bad)])
    captured = capsys.readouterr()
    flag = command.split()[1]
    _one_line(code, captured.err, flag, str(bad))
    assert captured.out == ""  # no work started: not even the first line
    assert (keep.exists(), keep.is_file() and keep.read_bytes()) == before
    assert not good.exists()


def test_the_read_only_dir_case_also_runs_as_root_via_proc(tmp_path: Path, capsys):
    """As root a 0555 folder is writable, so the rule is shown on /proc (never writable)."""
    code = evolve_main([*TINY, "--out", "/proc/self/out"])
    _one_line(code, capsys.readouterr().err, "--out", "/proc/self")


@pytest.mark.slow
@pytest.mark.parametrize("command", ["evolve", "sweep"])
def test_only_the_last_component_is_created(command, tmp_path: Path, capsys):
    out = tmp_path / "new"
    if command == "evolve":
        assert evolve_main([*TINY, "--out", str(out)]) == 0
    else:
        policies = tmp_path / "installed"
        assert sweep_main([*SWEEP, "--out", str(out), "--install-policies", str(policies)]) == 0
        assert sorted(p.name for p in policies.iterdir()) == ["noise-0.0.pt", "noise-0.5.pt"]
    assert (out / "best.pt").is_file() or (out / "results.csv").is_file()


@pytest.mark.slow
def test_the_default_evolve_folder_also_creates_runs(tmp_path: Path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert evolve_main(TINY) == 0
    assert (tmp_path / "runs" / "noise-0.6-seed-0" / "checkpoint").is_file()


@pytest.mark.parametrize("main", [evolve_main, sweep_main])
def test_the_out_help_states_the_rule(main, capsys):
    assert main(["--help"]) == 0
    help_text = " ".join(capsys.readouterr().out.split())
    assert "creates at most the last folder of this path" in help_text
    assert "must exist and be writable" in help_text


# ---------------------------------------------------------------------- --resume needs something


@pytest.mark.parametrize("folder", ["missing", "empty", "foreign"])
@pytest.mark.parametrize("main", [evolve_main, sweep_main], ids=["evolve", "sweep"])
def test_resume_without_a_run_is_an_error(main, folder, tmp_path: Path, capsys):
    out = tmp_path / "out"
    if folder != "missing":
        out.mkdir()
    if folder == "foreign":
        (out / "notes.txt").write_text("mine")
    before = _tree(tmp_path)
    argv = [*(TINY if main is evolve_main else SWEEP), "--out", str(out), "--resume"]
    line = _one_line(main(argv), capsys.readouterr().err, str(out))
    assert ("no checkpoint" in line) if main is evolve_main else ("holds no sweep" in line)
    assert _tree(tmp_path) == before and out.exists() == (folder != "missing")


# ---------------------------------------------------------------------- the sweep's folder


def test_the_default_sweep_folder_is_under_the_ignored_runs_folder():
    folders = {
        default_sweep_folder(_sweep_cfg(argv))
        for argv in ([], ["--quick"], ["--episodes-per-eval", "2"], ["--runs", "3"])
    }
    assert len(folders) == 4  # one per settings
    for folder in folders:
        assert folder.parts[0] == "runs" and folder.name.startswith("sweep-actuation-")
    assert "runs/" in (ROOT / ".gitignore").read_text().splitlines()
    assert default_sweep_folder(_sweep_cfg(["--scenario", "wall_gap"])).name.startswith(
        "sweep-wall_gap-actuation-"
    )
    tracked = subprocess.run(
        ["git", "ls-files", "runs"], cwd=ROOT, capture_output=True, text=True, check=False
    )
    assert tracked.stdout == ""


@pytest.fixture(scope="module")
def default_sweep(tmp_path_factory) -> Path:
    """The tiny sweep run without --out, from an empty current folder."""
    cwd = tmp_path_factory.mktemp("cwd")
    here = Path.cwd()
    os.chdir(cwd)
    try:
        assert sweep_main(SWEEP) == 0
    finally:
        os.chdir(here)
    (out,) = (cwd / "runs").iterdir()
    assert out == cwd / default_sweep_folder(_sweep_cfg(SWEEP))
    return out


@pytest.mark.slow
def test_a_sweep_without_out_writes_under_runs(default_sweep: Path):
    assert (default_sweep / "results.csv").is_file()
    assert sorted(p.name for p in default_sweep.parent.parent.iterdir()) == ["runs"]


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        ([], ["already holds this sweep", "--resume", "--overwrite"]),
        (["--population", "5"], ["other settings", "population=4", "--overwrite"]),
        (["--population", "5", "--resume"], ["--resume", "other settings", "population"]),
        (["--noise-levels", "0.5"], ["other settings", "noise-0.0"]),
        (["--resume", "--overwrite"], ["choose one"]),
    ],
)
def test_a_sweep_folder_is_written_only_when_told(
    default_sweep: Path, tmp_path: Path, capsys, extra, words
):
    out = _copy(default_sweep, tmp_path / "s")
    before = _tree(out)
    code = sweep_main([*SWEEP, "--out", str(out), *extra])
    _one_line(code, capsys.readouterr().err, *words)
    assert _tree(out) == before


@pytest.mark.slow
def test_a_sweep_of_more_runs_resumes_the_folder_of_fewer(default_sweep: Path, tmp_path, capsys):
    out = _copy(default_sweep, tmp_path / "s")
    more = [*SWEEP, "--out", str(out), "--resume"]
    more[more.index("--runs") + 1] = "2"
    assert sweep_main(more) == 0
    assert "4 jobs run, 8 skipped" in capsys.readouterr().out


def test_shipped_results_are_never_overwritten_by_a_plain_sweep(tmp_path: Path, capsys):
    results = _copy(ROOT / "results" / "studies" / "first-2026-12-13", tmp_path / "results")
    before = _tree(results)
    # the study's own command: the same settings, already there
    code = sweep_main(
        [
            "--episodes-per-eval",
            "2",
            "--racing-stages",
            "1",
            "--validation-episodes",
            "0",
            "--out",
            str(results),
        ]
    )
    _one_line(code, capsys.readouterr().err, "already holds this sweep", "--resume")
    # other settings
    code = sweep_main(["--quick", "--out", str(results)])
    _one_line(code, capsys.readouterr().err, "other settings", "episodes_per_eval=2")
    code = sweep_main(["--quick", "--out", str(results), "--resume"])
    _one_line(code, capsys.readouterr().err, "other settings")
    assert _tree(results) == before


@pytest.mark.slow
def test_a_folder_without_a_sweep_needs_overwrite_which_keeps_its_files(tmp_path: Path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    code = sweep_main([*SWEEP, "--out", str(out)])
    _one_line(code, capsys.readouterr().err, "not empty", "holds no sweep", "notes.txt")
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert sweep_main([*SWEEP, "--out", str(out), "--overwrite"]) == 0
    assert (out / "notes.txt").read_text() == "mine" and (out / "results.csv").is_file()


def test_overwrite_deletes_only_what_a_sweep_writes(default_sweep: Path, tmp_path: Path):
    out = _copy(default_sweep, tmp_path / "s")
    mine = {
        "notes.txt": "mine",
        "best/my-network.pt": "mine",
        "jobs/README": "mine",
        "jobs/ga/notes.txt": "mine",
        "figures/fig1_convergence.png": "mine",
    }
    for rel, text in mine.items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_text(text)
    (out / "fig3_success.png").write_bytes(b"an old figure")
    removed = remove_sweep_files(out)
    assert {p.name for p in removed} >= {
        "results.csv",
        "summary.csv",
        "convergence.csv",
        "claims.json",
        "sweep.json",
        "fig3_success.png",
        "noise-0.0.pt",
        "noise-0.5-run-0.json",
    }
    left = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()}
    assert left == set(mine)
    assert not inspect_folder(_sweep_cfg(SWEEP), out).sweep


@pytest.mark.slow
def test_overwrite_replaces_a_sweep_of_other_settings(default_sweep: Path, tmp_path, capsys):
    out = _copy(default_sweep, tmp_path / "s")
    (out / "notes.txt").write_text("mine")
    argv = [*SWEEP, "--out", str(out), "--overwrite", "--noise-levels", "0.5"]
    assert sweep_main(argv) == 0
    assert sorted(p.name for p in (out / "best").iterdir()) == ["noise-0.5.pt"]
    assert sorted(p.stem for p in (out / "jobs" / "ga").iterdir()) == ["noise-0.5-run-0"]
    assert (out / "notes.txt").read_text() == "mine"


# ---------------------------------------------------------------------- stops (Ctrl-C, SIGTERM)


def test_a_stop_before_the_first_generation_says_nothing_is_saved(
    tmp_path: Path, capsys, monkeypatch
):
    import evolve.core.run

    def stop(self):
        raise Terminated

    monkeypatch.setattr(evolve.core.run.Evolution, "train", stop)
    code = evolve_main([*TINY, "--out", str(tmp_path / "o")])
    _one_line(code, capsys.readouterr().err, "terminated", "nothing saved", status=143)


def test_a_sweep_stopped_before_any_job_says_so(tmp_path: Path, capsys, monkeypatch):
    import evolve.cli.sweep

    def stop(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(evolve.cli.sweep, "run_sweep", stop)
    code = sweep_main([*SWEEP, "--out", str(tmp_path / "o")])
    _one_line(code, capsys.readouterr().err, "interrupted", "no job had finished", status=130)


def _start(argv: list[str], cwd: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    return subprocess.Popen(
        [sys.executable, *argv],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _stop_when(proc: subprocess.Popen, ready, signum: int) -> tuple[int, str]:
    """Send ``signum`` to ``proc`` (only the command, not its workers) once ``ready()``."""
    deadline = time.monotonic() + 120
    while not ready():
        assert proc.poll() is None, "the command ended before it could be stopped"
        assert time.monotonic() < deadline, "nothing appeared in time"
        time.sleep(0.01)
    assert proc.poll() is None, "the command ended before it could be stopped"
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


def _history(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(f)]


LONG = [*TINY]
LONG[LONG.index("--generations") + 1] = "60"
LONG[LONG.index("--workers") + 1] = "2"
"""60 generations on a pool of 2 workers: a few seconds, time enough to stop it."""


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("whole") / "run"
    argv = [*LONG, "--out", str(out)]
    argv[argv.index("--workers") + 1] = "1"  # same results with any number of workers
    assert evolve_main(argv) == 0
    return out


@pytest.mark.slow
@pytest.mark.parametrize(
    ("signum", "status", "word"),
    [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")],
    ids=["SIGTERM", "SIGINT"],
)
def test_a_stopped_run_keeps_its_checkpoint_and_resumes_identically(
    uninterrupted: Path, tmp_path: Path, signum, status, word
):
    out = tmp_path / "run"
    proc = _start(["-m", "evolve", *LONG, "--out", str(out)], tmp_path)
    code, err = _stop_when(proc, (out / "checkpoint").is_file, signum)
    assert code == status, err
    assert "Traceback" not in err and "leaked" not in err and "Errno" not in err
    line = _one_line(code, err, word, "--resume", status=status)
    completed = json.loads((out / "checkpoint").read_text())["completed"]
    assert 1 <= completed < 60 and f"after generation {completed}" in line
    assert len(_history(out / "history.csv")) == completed
    # the same command with --resume (in this process, on one worker: the same results)
    again = [*LONG, "--out", str(out), "--resume"]
    again[again.index("--workers") + 1] = "1"
    assert evolve_main(again) == 0
    assert _history(out / "history.csv") == _history(uninterrupted / "history.csv")
    assert (out / "best.pt").read_bytes() == (uninterrupted / "best.pt").read_bytes()


SWEEP_LONG = [*SWEEP]
SWEEP_LONG[SWEEP_LONG.index("--noise-levels") + 1] = "0:1:0.25"
SWEEP_LONG[SWEEP_LONG.index("--runs") + 1] = "2"
SWEEP_LONG[SWEEP_LONG.index("--generations") + 1] = "6"
SWEEP_LONG[SWEEP_LONG.index("--workers") + 1] = "2"
"""30 jobs on a pool of 2 workers."""


@pytest.mark.slow
def test_a_terminated_sweep_keeps_its_jobs_and_resumes_identically(tmp_path: Path):
    whole = tmp_path / "whole"
    reference = [*SWEEP_LONG, "--out", str(whole)]
    reference[reference.index("--workers") + 1] = "1"
    assert sweep_main(reference) == 0
    out = tmp_path / "s"
    proc = _start(["-m", "evolve.sweep", *SWEEP_LONG, "--out", str(out)], tmp_path)

    def finished_jobs() -> list[Path]:
        # not the hidden temporary file of a job being written (renamed when complete)
        return [p for p in (out / "jobs").glob("*/*.json") if not p.name.startswith(".")]

    def a_job_is_done() -> bool:
        return bool(finished_jobs())

    code, err = _stop_when(proc, a_job_is_done, signal.SIGTERM)
    assert "Traceback" not in err and "leaked" not in err
    _one_line(code, err, "terminated", "finished jobs are kept", "--resume", status=143)
    kept = len(finished_jobs())
    assert 1 <= kept < 30 and not (out / "results.csv").exists()
    resume = _start(["-m", "evolve.sweep", *SWEEP_LONG, "--out", str(out), "--resume"], tmp_path)
    log, err = resume.communicate(timeout=300)
    assert resume.returncode == 0, err
    assert f"{30 - kept} jobs run, {kept} skipped" in log
    for name in ("results.csv", "summary.csv", "convergence.csv", "claims.json"):
        assert (out / name).read_bytes() == (whole / name).read_bytes(), name
    for level in ("0.0", "0.25", "0.5", "0.75", "1.0"):
        name = f"best/noise-{level}.pt"
        assert (out / name).read_bytes() == (whole / name).read_bytes(), name


def test_a_stop_clears_cpythons_unhandled_interrupt_mark():
    # A Ctrl-C that escaped an exec of source text marks the process, and `python -m
    # evolve` would then end killed by SIGINT instead of with the 130 it returns.
    import ctypes

    from evolve.cli.common import stop_status

    try:
        mark = ctypes.c_int.in_dll(ctypes.pythonapi, "_Py_UnhandledKeyboardInterrupt")
    except (AttributeError, ValueError):
        pytest.skip("not CPython's mark")
    try:
        with pytest.raises(KeyboardInterrupt):
            exec("raise KeyboardInterrupt")
        assert mark.value == 1
        assert stop_status(KeyboardInterrupt()) == 130
        assert mark.value == 0
    finally:
        mark.value = 0  # never leave the test process marked
