"""Output that must never be lost, silently wrong or corrupt (issue 19).

A write that fails (a full disk, ``> /dev/full``) is one stderr line, exit status 2 and
no file -- or the previous file -- at the destination; a video is renamed into place only
once ffmpeg closed it cleanly; an output path that is a symbolic link is written through,
never replaced; a stopped evolution reports as done only the generations on disk; result
files and studies are never overwritten or mixed without being told.

A full disk is made three ways: stdout to ``/dev/full`` (a subprocess), writes that raise
ENOSPC in this process (:func:`full_disk`, for every writer that opens a file from
Python), and an ffmpeg that fails while writing its trailer (a stand-in script).  Where
this process may mount a tmpfs (root), a real 200 KB file system is filled as well.
"""

from __future__ import annotations

import builtins
import contextlib
import errno
import importlib
import io
import json
import os
import stat
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from support import ROOT

from evolve.cli.evolve import main as evolve_main
from evolve.cli.sweep import main as sweep_main
from policies.policy_file import read_policy_file
from shepherd2d.cli import main as cli_main
from shepherd2d.fileio import (
    OutputError,
    check_writable_file,
    write_bytes_atomic,
    write_files_atomic,
    write_text_atomic,
)

ENV = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg", "SDL_VIDEODRIVER": "dummy"}
TINY = [
    "--noise",
    "0.6",
    "--population",
    "4",
    "--generations",
    "2",
    "--episodes-per-eval",
    "1",
    "--validation-episodes",
    "2",
    "--max-steps",
    "60",
    "--heldout",
    "0",
    "--no-video",
    "--no-progress",
    "--workers",
    "1",
]
"""A tiny ``python -m evolve`` run that validates (well under a second in-process)."""
TEAMS = ["teams", "--team-sizes", "1", "--flock-sizes", "5", "--policies", "strombom"]
TEAMS += ["--episodes", "1", "--max-steps", "5", "--no-progress"]
SWEEP = [
    "--noise-levels",
    "0",
    "--runs",
    "1",
    "--population",
    "4",
    "--generations",
    "1",
    "--episodes-per-eval",
    "1",
    "--validation-episodes",
    "1",
    "--eval-episodes",
    "1",
    "--max-steps",
    "60",
    "--no-figures",
    "--workers",
    "1",
]


def one_line(code: int, err: str, *words: str, status: int = 2) -> str:
    """The single stderr line of a refusal with ``status``, holding every word."""
    assert code == status, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and "Errno" not in err
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def leftovers(folder: Path) -> list[str]:
    """Temporary files a write left behind (``.NAME.xxxx`` beside the target)."""
    return sorted(p.name for p in folder.rglob(".*") if p.is_file())


# ---------------------------------------------------------------------- a full disk


class _FullFile:
    """A file whose every write fails as on a full disk."""

    def __init__(self, f: io.IOBase) -> None:
        self._f = f

    def write(self, data: object) -> int:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def __getattr__(self, name: str) -> object:
        return getattr(self._f, name)

    def __enter__(self) -> _FullFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self._f.close()

    def __iter__(self):  # pragma: no cover - written files are not read
        return iter(self._f)


@contextlib.contextmanager
def full_disk(folder: Path) -> Iterator[None]:
    """Inside, every file opened for writing under ``folder`` from Python fails to be
    written (ENOSPC), as on a full disk; files elsewhere are untouched."""
    real_open = builtins.open
    root = folder.resolve()

    def fake_open(file, mode="r", *args, **kwargs):
        f = real_open(file, mode, *args, **kwargs)
        if isinstance(file, int) or not any(c in mode for c in "wax+"):
            return f
        if Path(os.fspath(file)).resolve().is_relative_to(root):
            return _FullFile(f)
        return f

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(builtins, "open", fake_open)
        mp.setattr(io, "open", fake_open)
        yield


def test_the_fake_full_disk_fails_python_writes_only_under_its_folder(tmp_path: Path):
    inside, outside = tmp_path / "full", tmp_path / "free"
    inside.mkdir()
    outside.mkdir()
    with full_disk(inside):
        with pytest.raises(OSError, match="No space"):
            (inside / "a.txt").write_text("x")
        (outside / "b.txt").write_text("x")
    assert (outside / "b.txt").read_text() == "x"


@pytest.mark.parametrize(
    "writer",
    [
        lambda p: write_text_atomic(p, "new"),
        lambda p: write_bytes_atomic(p, b"new"),
        lambda p: write_files_atomic({p: "new", p.with_name("other.txt"): b"new"}),
    ],
    ids=["text", "bytes", "several"],
)
def test_a_failed_write_is_an_output_error_and_keeps_the_old_file(writer, tmp_path: Path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with full_disk(tmp_path), pytest.raises(OutputError) as caught:
        writer(target)
    assert str(caught.value) == f"{target}: cannot write it (No space left on device)"
    assert target.read_text() == "old" and not (tmp_path / "other.txt").exists()
    assert leftovers(tmp_path) == []


def test_files_written_together_are_renamed_only_once_all_are_written(tmp_path: Path):
    first, second = tmp_path / "a.txt", tmp_path / "b" / "c.txt"
    first.write_text("old")
    with pytest.raises(OutputError, match="does not exist"):  # the second cannot be written
        write_files_atomic({first: "new", second: "new"})
    assert first.read_text() == "old" and leftovers(tmp_path) == []


@pytest.mark.slow
@pytest.mark.parametrize(
    "argv",
    [
        ["-m", "shepherd2d", "episode", "--max-steps", "5", "--no-progress"],
        ["-m", "shepherd2d", "episode", "--max-steps", "5", "--no-progress", "--json"],
        ["-m", "shepherd2d", "--help"],
        ["-m", "evolve", "--help"],
        ["-m", "evolve.sensitivity", "--help"],
        ["-m", "evolve.remeasure", "--help"],
    ],
    ids=["episode", "episode-json", "shepherd2d-help", "evolve-help", "sensitivity", "remeasure"],
)
def test_stdout_on_a_full_disk_is_one_line_exit_2(argv):
    with open("/dev/full", "w") as full:
        proc = subprocess.run(
            [sys.executable, *argv],
            stdout=full,
            stderr=subprocess.PIPE,
            text=True,
            env=ENV,
            timeout=300,
        )
    assert proc.stderr.strip() == "error: stdout: No space left on device", proc.stderr
    assert proc.returncode == 2


@pytest.mark.slow
def test_a_pipe_closed_early_is_no_error():
    proc = subprocess.run(
        f"{sys.executable} -m shepherd2d episode --max-steps 5 --episodes 400 --no-progress"
        " | head -1",
        shell=True,
        capture_output=True,
        text=True,
        env=ENV,
        timeout=300,
    )
    assert proc.stderr == "" and proc.stdout.startswith("debie2021")


@pytest.mark.parametrize(
    ("argv", "name"),
    [
        (["episode", "--max-steps", "5", "--no-progress", "--trace", "{out}/t.npz"], "t.npz"),
        (["render", "--max-steps", "5", "--no-progress", "--out", "{out}/v.gif"], "v.gif"),
        (
            [*TEAMS, "--csv", "{out}/t.csv"],
            "t.csv",
        ),
        (
            [*TEAMS, "--plot", "{out}/t.png"],
            "t.png",
        ),
    ],
    ids=["trace", "gif", "teams-csv", "teams-plot"],
)
def test_every_file_a_command_writes_fails_in_one_line_on_a_full_disk(
    argv, name, tmp_path: Path, capsys
):
    out = tmp_path / "out"
    out.mkdir()
    (out / name).write_bytes(b"old")
    with full_disk(out):
        code = cli_main([a.replace("{out}", str(out)) for a in argv])
    one_line(code, capsys.readouterr().err, f"{out / name}: ", "No space left on device")
    assert (out / name).read_bytes() == b"old" and leftovers(out) == []


def test_an_evolution_on_a_full_disk_keeps_its_last_saved_generation(tmp_path: Path, capsys):
    import evolve.watch.checkpoint as checkpoint

    out = tmp_path / "run"
    real = checkpoint.write_files_atomic
    calls = []

    def fill_after_first(files):
        calls.append(1)
        if len(calls) == 1:
            return real(files)
        with full_disk(out):
            return real(files)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(checkpoint, "write_files_atomic", fill_after_first)
        code = evolve_main([*TINY, "--out", str(out)])
    line = one_line(code, capsys.readouterr().err, "No space left on device", "--resume")
    assert "keeps generation 1" in line
    saved = json.loads((out / "checkpoint").read_text())
    assert saved["completed"] == 1 and len((out / "history.csv").read_text().splitlines()) == 2
    assert leftovers(out) == []
    assert evolve_main([*TINY, "--out", str(out), "--resume"]) == 0  # once there is room


def test_a_sweep_on_a_full_disk_is_one_line(tmp_path: Path, capsys):
    out = tmp_path / "sweep"
    out.mkdir()
    with full_disk(out):
        code = sweep_main([*SWEEP, "--out", str(out)])
    one_line(code, capsys.readouterr().err, str(out), "No space left on device")
    assert leftovers(out) == []


# ---------------------------------------------------------------------- videos and ffmpeg


def fake_ffmpeg(folder: Path, status: int, message: str) -> Path:
    """A stand-in ffmpeg that swallows the frames, writes half a file to its output and
    ends with ``status`` after printing ``message`` (as ffmpeg does on a full disk)."""
    script = folder / "ffmpeg"
    script.write_text(
        "#!/bin/sh\n"
        'for last; do :; done\nout="${last#file:}"\n'
        "cat > /dev/null\n"
        'printf "half an mp4" > "$out"\n'
        f"echo '{message}' >&2\nexit {status}\n"
    )
    script.chmod(0o755)
    return script


@pytest.mark.parametrize("status", [1, 0], ids=["nonzero-exit", "exit-0-with-errors"])
def test_a_video_ffmpeg_did_not_close_cleanly_is_never_renamed_into_place(
    status, tmp_path: Path, capsys, monkeypatch
):
    import imageio_ffmpeg

    message = "[out#0/mp4 @ 0x5556] Error writing trailer: No space left on device"
    monkeypatch.setattr(
        imageio_ffmpeg, "get_ffmpeg_exe", lambda: str(fake_ffmpeg(tmp_path, status, message))
    )
    out = tmp_path / "out"
    out.mkdir()
    (out / "x.mp4").write_bytes(b"old")
    code = cli_main(["render", "--max-steps", "5", "--no-progress", "--out", str(out / "x.mp4")])
    line = one_line(code, capsys.readouterr().err, f"{out / 'x.mp4'}: ffmpeg could not write")
    assert "Error writing trailer: No space left on device" in line
    assert (out / "x.mp4").read_bytes() == b"old" and leftovers(out) == []


def test_an_encoder_that_dies_mid_video_is_one_line(tmp_path: Path, capsys, monkeypatch):
    import imageio_ffmpeg

    script = tmp_path / "ffmpeg"
    script.write_text("#!/bin/sh\necho 'Error opening output: No space left on device' >&2\n")
    script.chmod(0o755)
    monkeypatch.setattr(imageio_ffmpeg, "get_ffmpeg_exe", lambda: str(script))
    target = tmp_path / "x.mp4"
    code = cli_main(["render", "--max-steps", "200", "--no-progress", "--out", str(target)])
    one_line(code, capsys.readouterr().err, "ffmpeg could not write", "No space left")
    assert not target.exists() and leftovers(tmp_path) == []


def test_evolves_comparison_video_failing_is_an_error_not_a_finished_run(
    tmp_path: Path, capsys, monkeypatch
):
    import imageio_ffmpeg

    message = "[out#0/mp4 @ 0x1] Error writing trailer: No space left on device"
    monkeypatch.setattr(
        imageio_ffmpeg, "get_ffmpeg_exe", lambda: str(fake_ffmpeg(tmp_path, 1, message))
    )
    argv = [a for a in TINY if a != "--no-video"]
    out = tmp_path / "run"
    code = evolve_main([*argv, "--out", str(out)])
    err = capsys.readouterr().err
    errors = "".join(ln for ln in err.splitlines(True) if not ln.startswith("warning:"))
    line = one_line(code, errors, "best-vs-strombom.mp4", "keeps generation 2")
    assert "Error writing trailer" in line
    assert not (out / "best-vs-strombom.mp4").exists() and (out / "best.pt").is_file()


@pytest.fixture
def tiny_fs(tmp_path: Path) -> Iterator[Path]:
    """A real 200 KB tmpfs (only where this process may mount one, e.g. as root)."""
    mount = tmp_path / "fs"
    mount.mkdir()
    try:
        subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(mount)],
            check=True,
            capture_output=True,
            timeout=30,
        )
    except (OSError, subprocess.SubprocessError):
        pytest.skip("cannot mount a tmpfs here")
    try:
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], capture_output=True, timeout=30)


@pytest.mark.slow
def test_a_render_on_a_really_full_disk_leaves_the_previous_file(tiny_fs: Path):
    (tiny_fs / "filler").write_bytes(b"\0" * 16 * 1024)
    (tiny_fs / "x.mp4").write_bytes(b"old")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "shepherd2d",
            "render",
            "--max-steps",
            "400",
            "--no-progress",
            "--out",
            str(tiny_fs / "x.mp4"),
        ],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=300,
    )
    one_line(proc.returncode, proc.stderr, "x.mp4: ffmpeg could not write", "No space left")
    assert (tiny_fs / "x.mp4").read_bytes() == b"old" and leftovers(tiny_fs) == []


def test_valid_mp4_bytes_are_what_imageio_ffmpeg_writes(tmp_path: Path):
    """The encoder runs imageio-ffmpeg's own command: the same frames give the same file."""
    import imageio.v2 as iio

    from shepherd2d.render import write_video

    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 255, (64, 96, 3), dtype=np.uint8) for _ in range(5)]
    ours = tmp_path / "ours.mp4"
    write_video(frames, ours, fps=12.5)
    theirs = tmp_path / "theirs.mp4"
    writer = iio.get_writer(
        theirs,
        format="FFMPEG",
        mode="I",
        fps=12.5,
        codec="libx264",
        pixelformat="yuv420p",
        macro_block_size=16,
        quality=7.0,
        ffmpeg_log_level="error",
    )
    for frame in frames:
        writer.append_data(frame)
    writer.close()
    assert ours.read_bytes() == theirs.read_bytes()


# ---------------------------------------------------------------------- symbolic links


def _write_png(path: Path) -> None:
    from evolve.watch.plotting import pyplot, save_png

    fig = pyplot().figure(figsize=(1, 1))
    save_png(fig, path)


def _write_npz(path: Path) -> None:
    buffer = io.BytesIO()
    np.savez_compressed(buffer, x=np.arange(3))
    write_bytes_atomic(path, buffer.getvalue())


def _write_policy(path: Path) -> None:
    from policies.mlp import N_PARAMS
    from policies.policy_file import save_policy

    save_policy(path, np.zeros(N_PARAMS), {})


def _write_gif(path: Path) -> None:
    from shepherd2d.render import write_video

    write_video([np.zeros((64, 64, 3), np.uint8)] * 2, path, fps=10)


def _write_mp4(path: Path) -> None:
    from shepherd2d.render import write_video

    write_video([np.zeros((64, 64, 3), np.uint8)] * 2, path, fps=10)


WRITERS = {
    "text": (lambda p: write_text_atomic(p, "new"), ".txt"),
    "bytes": (lambda p: write_bytes_atomic(p, b"new"), ".bin"),
    "several": (lambda p: write_files_atomic({p: "new"}), ".txt"),
    "png": (_write_png, ".png"),
    "npz": (_write_npz, ".npz"),
    "pt": (_write_policy, ".pt"),
    "gif": (_write_gif, ".gif"),
    "mp4": (_write_mp4, ".mp4"),
}
"""Every kind of writer that goes through :mod:`shepherd2d.fileio`."""


@pytest.mark.parametrize("kind", WRITERS)
def test_a_link_is_written_through_never_replaced(kind, tmp_path: Path):
    write, suffix = WRITERS[kind]
    real = tmp_path / "real" / f"file{suffix}"
    real.parent.mkdir()
    real.write_bytes(b"old")
    link = tmp_path / f"link{suffix}"
    link.symlink_to(real)
    check_writable_file(link)
    write(link)
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert real.read_bytes() != b"old" and real.stat().st_size > 0
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("kind", WRITERS)
def test_a_dangling_link_gets_its_file(kind, tmp_path: Path):
    write, suffix = WRITERS[kind]
    real = tmp_path / "real" / f"file{suffix}"
    real.parent.mkdir()
    link = tmp_path / f"link{suffix}"
    link.symlink_to(real)
    write(link)
    assert link.is_symlink() and real.is_file() and real.stat().st_size > 0


@pytest.mark.parametrize("kind", WRITERS)
def test_a_link_into_a_missing_folder_or_a_loop_is_one_line(kind, tmp_path: Path):
    write, suffix = WRITERS[kind]
    dangling = tmp_path / f"dangling{suffix}"
    dangling.symlink_to(tmp_path / "nowhere" / f"file{suffix}")
    with pytest.raises(OutputError, match=r"dangling symbolic link .* does not exist"):
        check_writable_file(dangling)
    with pytest.raises(OutputError, match="dangling symbolic link"):
        write(dangling)
    loop = tmp_path / f"loop{suffix}"
    loop.symlink_to(tmp_path / f"loop2{suffix}")
    (tmp_path / f"loop2{suffix}").symlink_to(loop)
    with pytest.raises(OutputError, match="symbolic link loop"):
        write(loop)
    assert dangling.is_symlink() and loop.is_symlink() and leftovers(tmp_path) == []


def test_a_command_writes_through_a_link(tmp_path: Path, capsys):
    real = tmp_path / "kept" / "trace.npz"
    real.parent.mkdir()
    link = tmp_path / "t.npz"
    link.symlink_to(real)
    assert cli_main(["episode", "--max-steps", "5", "--no-progress", "--trace", str(link)]) == 0
    assert link.is_symlink() and np.load(real)["sheep"].shape[0] > 0


def test_a_fifo_or_device_is_written_in_place_never_replaced(tmp_path: Path):
    from shepherd2d.fileio import _destination

    assert _destination(Path("/dev/null")) == (Path("/dev/null"), True)
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got: list[str] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()))
    reader.start()
    write_text_atomic(fifo, "through the pipe")
    reader.join(timeout=30)
    assert got == ["through the pipe"] and stat.S_ISFIFO(fifo.stat().st_mode)


def test_a_full_device_is_one_line(capsys):
    with pytest.raises(OutputError, match=r"^/dev/full: cannot write it \(No space left"):
        write_text_atomic("/dev/full", "x")


# ---------------------------------------------------------------------- a stopped evolution


def _history(path: Path) -> list[dict[str, str]]:
    import csv

    with path.open() as f:
        return [{k: v for k, v in r.items() if k != "seconds"} for r in csv.DictReader(f)]


def _stop_at_validation(monkeypatch, generation: int) -> None:
    """Ctrl-C while ``generation``'s best network is being validated."""
    import evolve.core.run

    real = evolve.core.run.Evolution._validate

    def validate(self, entry, known):
        if entry["generation"] == generation:
            raise KeyboardInterrupt
        return real(self, entry, known)

    monkeypatch.setattr(evolve.core.run.Evolution, "_validate", validate)


def test_a_stop_while_generation_1_is_validated_says_nothing_is_saved(
    tmp_path: Path, capsys, monkeypatch
):
    out = tmp_path / "run"
    with monkeypatch.context() as mp:
        _stop_at_validation(mp, 1)
        code = evolve_main([*TINY, "--out", str(out)])
    one_line(code, capsys.readouterr().err, "during generation 1", "nothing saved", status=130)
    assert not (out / "checkpoint").exists()
    # what the line says works: the same command again
    assert evolve_main([*TINY, "--out", str(out)]) == 0


@pytest.fixture(scope="module")
def whole_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("whole") / "run"
    assert evolve_main([*TINY, "--out", str(out)]) == 0
    return out


def test_a_stop_while_generation_2_is_validated_resumes_from_generation_1(
    whole_run: Path, tmp_path: Path, capsys, monkeypatch
):
    out = tmp_path / "run"
    with monkeypatch.context() as mp:
        _stop_at_validation(mp, 2)
        code = evolve_main([*TINY, "--out", str(out)])
    one_line(code, capsys.readouterr().err, "after generation 1", "--resume", status=130)
    assert json.loads((out / "checkpoint").read_text())["completed"] == 1
    assert evolve_main([*TINY, "--out", str(out), "--resume"]) == 0
    assert _history(out / "history.csv") == _history(whole_run / "history.csv")
    assert (out / "best.pt").read_bytes() == (whole_run / "best.pt").read_bytes()


def test_a_stopped_generation_leaves_the_state_of_the_one_before(monkeypatch):
    from evolve.cli.evolve import build_parser, config_from_args
    from evolve.core.backends import InProcess
    from evolve.core.run import Evolution

    config = config_from_args(build_parser().parse_args(TINY))
    evo = Evolution(config, InProcess())
    evo.run_generation()
    before = json.dumps([evo.state.completed, evo.state.ga.generation, evo.state.history])
    archive = list(evo.state.archive)
    _stop_at_validation(monkeypatch, 2)
    with pytest.raises(KeyboardInterrupt):
        evo.run_generation()
    after = json.dumps([evo.state.completed, evo.state.ga.generation, evo.state.history])
    assert after == before and evo.state.archive == archive


# ---------------------------------------------------------------------- existing results


RESULT_FILES = (
    "best.pt",
    "history.csv",
    "checkpoint",
    "cmaes.jsonl",
    "convergence.png",
    "heldout.json",
    "best-vs-strombom.mp4",
)


def test_the_result_files_are_the_ones_a_run_writes():
    from evolve.watch.report import RESULT_FILES as written

    assert set(written) == set(RESULT_FILES)


@pytest.mark.parametrize("name", [n for n in RESULT_FILES if n != "checkpoint"])
def test_an_earlier_result_file_is_refused_without_overwrite(name, tmp_path: Path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / name).write_bytes(b"earlier")
    code = evolve_main([*TINY, "--out", str(out)])
    one_line(code, capsys.readouterr().err, name, "--overwrite")
    assert (out / name).read_bytes() == b"earlier" and sorted(os.listdir(out)) == [name]


def test_overwrite_replaces_every_earlier_result_and_keeps_other_files(tmp_path: Path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "heldout.json").write_text("{}")  # this run (--heldout 0) writes none
    (out / "notes.txt").write_text("mine")
    assert evolve_main([*TINY, "--out", str(out), "--overwrite"]) == 0
    assert not (out / "heldout.json").exists() and (out / "notes.txt").read_text() == "mine"
    assert (out / "best.pt").is_file()


def test_the_sweep_still_refuses_a_folder_of_earlier_results(tmp_path: Path, capsys):
    out = tmp_path / "sweep"
    out.mkdir()
    (out / "results.csv").write_text("earlier")
    code = sweep_main([*SWEEP, "--out", str(out)])
    one_line(code, capsys.readouterr().err, "results.csv", "--overwrite")
    assert sorted(os.listdir(out)) == ["results.csv"]


# ---------------------------------------------------------------------- sensitivity resume

STUDY = [*SWEEP, "--sensitivity", "--readings", "displacement,heading", "--long-budget", "90"]


@pytest.fixture
def begun_study(tmp_path: Path, monkeypatch, capsys) -> Path:
    """A sensitivity study stopped before its first sweep finished a job."""
    import evolve.cli.sweep

    def stop(*args, **kwargs):
        raise KeyboardInterrupt

    out = tmp_path / "study"
    with monkeypatch.context() as mp:
        mp.setattr(evolve.cli.sweep, "run_sweep", stop)
        code = sweep_main([*STUDY, "--out", str(out)])
    one_line(code, capsys.readouterr().err, "--resume", status=130)
    return out


@pytest.mark.parametrize(
    ("change", "flag"),
    [
        (("--readings", "displacement,influence"), "--readings"),
        (("--readings", "heading,displacement"), "--readings"),
        (("--long-budget", "120"), "--long-budget"),
        (("--long-budget", "0"), "--long-budget"),
        (("--max-steps", "70"), "--max-steps"),
    ],
)
def test_a_study_resumed_with_another_definition_is_refused(
    begun_study: Path, change, flag, capsys
):
    argv = [*STUDY, "--out", str(begun_study), "--resume"]
    if change[0] in argv:
        argv[argv.index(change[0]) + 1] = change[1]
    else:
        argv += list(change)
    before = sorted(p.name for p in begun_study.rglob("*"))
    line = one_line(sweep_main(argv), capsys.readouterr().err, f"--resume: {flag}:")
    assert "was begun with" in line
    assert sorted(p.name for p in begun_study.rglob("*")) == before


def test_a_study_resumed_with_its_own_definition_goes_on(begun_study: Path, monkeypatch, capsys):
    import evolve.cli.sweep

    seen = []

    def stop(cfg, folder, **kwargs):
        seen.append(folder.name)
        raise KeyboardInterrupt

    monkeypatch.setattr(evolve.cli.sweep, "run_sweep", stop)
    assert sweep_main([*STUDY, "--out", str(begun_study), "--resume"]) == 130
    assert seen == ["displacement-60"]
    capsys.readouterr()
    # without --resume the recorded study is not silently replaced
    one_line(sweep_main([*STUDY, "--out", str(begun_study)]), capsys.readouterr().err, "--resume")


def test_a_study_folder_without_its_definition_cannot_be_resumed(tmp_path: Path, capsys):
    out = tmp_path / "study"
    (out / "displacement-60").mkdir(parents=True)
    (out / "displacement-60" / "sweep.json").write_text("{}")
    line = one_line(
        sweep_main([*STUDY, "--out", str(out), "--resume"]), capsys.readouterr().err, "--resume"
    )
    assert "cannot be checked" in line


def test_a_finished_study_of_the_old_format_is_compared_by_its_variants(tmp_path: Path, capsys):
    out = tmp_path / "study"
    out.mkdir()
    (out / "sensitivity.json").write_text(json.dumps({"variants": ["displacement-60"]}))
    line = one_line(
        sweep_main([*STUDY, "--out", str(out), "--resume"]), capsys.readouterr().err, "--resume"
    )
    assert "displacement-60" in line and "heading-60" in line


# ---------------------------------------------------------------------- play's screenshot


PLAY = ["play", "--max-steps", "20", "--frames", "3", "--screenshot-at", "2"]


def test_a_screenshot_folder_that_cannot_be_written_is_refused_before_the_window(
    capsys, monkeypatch
):
    import shepherd2d.render.play as play

    def no_window(*args, **kwargs):
        raise AssertionError("the window opened")

    monkeypatch.setattr(play, "open_window", no_window)
    monkeypatch.chdir("/proc")  # no file can be made there, not even by root
    one_line(cli_main(PLAY), capsys.readouterr().err, "--screenshot-at:", "cannot write")


def test_a_screenshot_that_fails_later_is_one_line_exit_2(tmp_path: Path, capsys, monkeypatch):
    import pygame

    def full(*args, **kwargs):
        raise pygame.error("No space left on device")

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(pygame.image, "save", full)
    line = one_line(cli_main(PLAY), capsys.readouterr().err, "--screenshot-at:", "No space")
    assert "play-debie2021-0-" in line and leftovers(tmp_path) == []
    assert list(tmp_path.iterdir()) == []


def test_a_screenshot_is_still_written(tmp_path: Path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli_main(PLAY) == 0
    (shot,) = tmp_path.iterdir()
    assert shot.name.startswith("play-debie2021-0-") and shot.read_bytes()[:4] == b"\x89PNG"


# ---------------------------------------------------------------------- claimed folders

HOLDER = """
import sys
from shepherd2d.fileio import claim_folder
part = sys.argv[2] if len(sys.argv) > 2 else ""
claim = claim_folder(sys.argv[1], command="the first run", part=part)
print("held", flush=True)
sys.stdin.read()  # until the test closes stdin
claim.release()
"""


@contextlib.contextmanager
def held_by_another_run(folder: Path, part: str = "") -> Iterator[int]:
    """``folder`` (or its ``part``) claimed by another process (a running command) for the
    block; its pid."""
    folder.mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(folder), *([part] if part else [])],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
        yield proc.pid
    finally:
        assert proc.stdin is not None
        proc.stdin.close()
        proc.wait(timeout=60)


def _obstacle_folder(root: Path) -> Path:
    folder = root / "obstacles"
    (folder / "rocks-route-true").mkdir(parents=True)
    return folder


CLAIMING = {
    "evolve": lambda out: (evolve_main, [*TINY, "--out", str(out)]),
    "evolve --overwrite": lambda out: (evolve_main, [*TINY, "--out", str(out), "--overwrite"]),
    "evolve --resume": lambda out: (evolve_main, [*TINY, "--out", str(out), "--resume"]),
    "sweep": lambda out: (sweep_main, [*SWEEP, "--out", str(out)]),
    "sweep --overwrite": lambda out: (sweep_main, [*SWEEP, "--out", str(out), "--overwrite"]),
    "learners": lambda out: (
        importlib.import_module("evolve.cli.learners").main,
        ["--learner", "s=strombom", "--noise-levels", "0", "--readings", "displacement",
         "--episodes", "1", "--max-steps", "5", "--workers", "1", "--out", str(out)],
    ),
    "ppo": lambda out: (
        importlib.import_module("evolve.cli.ppo").main,
        ["--steps", "10", "--envs", "2", "--n-steps", "2", "--batch-size", "2", "--heldout",
         "0", "--out", str(out), "--overwrite"],
    ),
}  # fmt: skip
"""Every command that writes an output folder, as it would start into one another holds."""


@pytest.mark.parametrize("command", sorted(CLAIMING))
def test_a_folder_another_run_holds_is_refused_naming_it_and_the_holder(
    command: str, tmp_path: Path, capsys
):
    out = tmp_path / "out"
    out.mkdir()
    (out / "best.pt").write_bytes(b"the first run's")  # what the holder has written so far
    (out / "checkpoint").write_text("{}")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    main, argv = CLAIMING[command](out)
    part = "ppo-noise-0.0" if command == "ppo" else ""  # a PPO run claims its stem's files
    with held_by_another_run(out, part) as pid:
        code = main(argv)
        line = one_line(code, capsys.readouterr().err, str(out), "in use by another run")
        assert f"pid {pid}" in line and "the first run" in line
        after = {p.name: p.read_bytes() for p in out.iterdir() if not p.name.endswith(".claim")}
        assert after == before  # nothing read into, nothing deleted, nothing written
    assert not [p for p in out.iterdir() if p.name.endswith(".claim")]


def test_the_obstacle_report_claims_its_folder(tmp_path: Path, capsys):
    from evolve.cli.obstacle_report import main as obstacles_main

    folder = _obstacle_folder(tmp_path)
    with held_by_another_run(folder):
        one_line(obstacles_main([str(folder)]), capsys.readouterr().err, "in use by another run")
    assert not (folder / "obstacles.csv").exists()


def test_a_finished_run_leaves_no_claim_and_a_refused_one_no_folder(tmp_path: Path, capsys):
    out = tmp_path / "run"
    assert evolve_main([*TINY, "--out", str(out)]) == 0
    assert not (out / ".claim").exists()
    capsys.readouterr()
    new = tmp_path / "new"
    code = evolve_main([*TINY, "--out", str(new), "--resume"])
    one_line(code, capsys.readouterr().err, "no checkpoint")
    assert not new.exists()  # the folder made to claim it is gone again


def test_a_claim_left_by_a_killed_run_is_taken_over(tmp_path: Path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    killed = subprocess.run(
        [sys.executable, "-c", HOLDER.replace("sys.stdin.read()", "import os; os._exit(9)"),
         str(out)],
        env=ENV, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert killed.returncode == 9 and (out / ".claim").exists()  # left behind, unlocked
    assert evolve_main([*TINY, "--out", str(out)]) == 0, capsys.readouterr().err
    assert not (out / ".claim").exists()


def test_without_flock_a_claim_is_a_pid_file_and_a_dead_holders_is_stale(
    tmp_path: Path, monkeypatch
):
    import socket

    import shepherd2d.fileio as fileio

    monkeypatch.setattr(fileio, "fcntl", None)  # as on Windows
    folder = tmp_path / "out"
    folder.mkdir()
    first = fileio.claim_folder(folder, command="first")
    with pytest.raises(fileio.FolderBusy, match=f"pid {os.getpid()} .*first"):
        fileio.claim_folder(folder)
    first.release()
    assert not (folder / ".claim").exists()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    record = {"pid": int(dead.stdout), "host": socket.gethostname(), "started": "then",
              "command": "a killed run"}  # fmt: skip
    (folder / ".claim").write_text(json.dumps(record))
    taken = fileio.claim_folder(folder)  # the holder is gone: its claim is stale
    assert json.loads((folder / ".claim").read_text())["pid"] == os.getpid()
    taken.release()
    with held_by_another_run(tmp_path / "other") as pid:  # a live holder of this host
        record["pid"] = pid
        (folder / ".claim").write_text(json.dumps(record))
        with pytest.raises(fileio.FolderBusy, match=f"pid {pid}"):
            fileio.claim_folder(folder)
    (folder / ".claim").write_text(json.dumps({**record, "host": "elsewhere"}))
    with pytest.raises(fileio.FolderBusy, match="elsewhere"):  # another host's: never stale
        fileio.claim_folder(folder)


@pytest.mark.slow
def test_two_runs_started_together_into_one_folder_one_is_refused(tmp_path: Path):
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "evolve", *TINY, "--seed"]
    procs = [
        subprocess.Popen([*argv, str(seed), "--out", str(out)], env=ENV, cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for seed in (1, 2)
    ]  # fmt: skip
    results = [(p.wait(timeout=300), p.stderr.read() if p.stderr else "") for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 2], results
    refused = next(err for code, err in results if code == 2)
    assert str(out) in refused and ("in use by another run" in refused or "--resume" in refused)
    seed = json.loads((out / "checkpoint").read_text())["config"]["seed"]
    meta = read_policy_file(out / "best.pt")[1]
    assert meta["seed"] == seed  # the files of one run, never a mix


# ---------------------------------------------------------------------- progress and display


class _Terminal(io.StringIO):
    """A stderr that says it is a terminal."""

    def isatty(self) -> bool:
        return True


WITH_BAR = [a for a in TINY if a != "--no-progress"]
WITH_VIDEO = [a for a in TINY if a != "--no-video"]


def test_evolve_draws_its_bar_on_a_terminal_only(tmp_path: Path, capsys, monkeypatch):
    assert evolve_main([*WITH_BAR, "--out", str(tmp_path / "log")]) == 0
    captured = capsys.readouterr()
    assert "\r" not in captured.err  # a log gets no carriage-return bar...
    generations = [line for line in captured.out.splitlines() if line.startswith("gen ")]
    assert len(generations) == 2  # ...and a plain line per generation
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    assert evolve_main([*WITH_BAR, "--out", str(tmp_path / "tty")]) == 0
    assert "\r" in terminal.getvalue() and "gen 1/2" in terminal.getvalue()


@pytest.mark.slow
@pytest.mark.parametrize(
    "argv",
    [
        ["episode", "--max-steps", "40", "--episodes", "2"],
        ["calibrate", "--max-steps", "20", "--episodes", "1", "--noise-models", "displacement"],
        [a for a in TEAMS if a != "--no-progress"],
        ["render", "--max-steps", "30", "--size", "64x64", "--out", "{tmp}/v.gif"],
    ],
)
def test_the_simulators_commands_draw_no_bar_into_a_log(argv, tmp_path: Path):
    """Run as a user would, stderr into a file: no carriage returns, whatever runs."""
    argv = [a.format(tmp=tmp_path) for a in argv]
    with (tmp_path / "err.txt").open("w") as err:
        proc = subprocess.run(
            [sys.executable, "-m", "shepherd2d", *argv], env=ENV, cwd=ROOT, stderr=err,
            stdout=subprocess.DEVNULL, timeout=300,
        )  # fmt: skip
    text = (tmp_path / "err.txt").read_text()
    assert proc.returncode == 0, text
    assert "\r" not in text


@pytest.mark.slow
def test_play_without_a_display_is_one_line_and_nothing_from_sdl(tmp_path: Path):
    env = {
        k: v for k, v in ENV.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")
    }
    env["XDG_RUNTIME_DIR"] = ""  # what makes SDL print its own complaint
    proc = subprocess.run(
        [sys.executable, "-m", "shepherd2d", "play", "--frames", "1"],
        env=env, cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    lines = [line for line in proc.stderr.splitlines() if not line.startswith("compiling")]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "cannot open a window" in lines[0] and proc.stdout == ""


@pytest.fixture
def no_ffmpeg(monkeypatch):
    import imageio_ffmpeg

    def missing() -> str:
        raise RuntimeError("No ffmpeg exe could be found.")

    monkeypatch.setattr(imageio_ffmpeg, "get_ffmpeg_exe", missing)


def test_without_ffmpeg_an_mp4_is_one_line_before_anything_runs(
    no_ffmpeg, tmp_path: Path, capsys, monkeypatch
):
    def built(*args, **kwargs):
        raise AssertionError("a world was built before ffmpeg was checked")

    monkeypatch.setattr("shepherd2d.world.World.__init__", built)
    out = tmp_path / "v.mp4"
    code = cli_main(["render", "--out", str(out), "--no-progress"])
    one_line(code, capsys.readouterr().err, str(out), "ffmpeg", "not available")
    assert list(tmp_path.iterdir()) == []
    run = tmp_path / "run"
    code = evolve_main([*WITH_VIDEO, "--out", str(run)])  # with the video
    one_line(code, capsys.readouterr().err, "ffmpeg", "--no-video")
    assert not run.exists()


def test_runs_of_other_parts_share_a_folder_one_of_the_same_part_is_refused(tmp_path: Path):
    """evolve-ppo claims the files of its stem: two noise levels may train into one folder
    (the ladder's script does), the same level twice may not."""
    import shepherd2d.fileio as fileio

    folder = tmp_path / "ppo"
    folder.mkdir()
    first = fileio.claim_folder(folder, part="ppo-noise-0.0")
    other = fileio.claim_folder(folder, part="ppo-noise-0.5")
    with pytest.raises(fileio.FolderBusy, match=r"\.ppo-noise-0\.0\.claim"):
        fileio.claim_folder(folder, part="ppo-noise-0.0")
    assert fileio.files_besides_claim(folder) == []
    first.release()
    other.release()
    assert list(folder.iterdir()) == []
