"""Videos: frames appended one by one into an .mp4 (imageio-ffmpeg) or a .gif (Pillow).

Also the checks a caller runs before simulating anything (frame size, output path,
frame rate), so a bad argument fails at once instead of after the episode.
"""

from __future__ import annotations

import contextlib
import math
import subprocess
import threading
from collections.abc import Iterable, Sequence
from fractions import Fraction
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..fileio import OutputError, atomic_path, check_writable_file, write_failure

VIDEO_FORMATS = (".mp4", ".gif")
SIZE_STEP = 16
"""Frame sides must be multiples of this (the H.264 macro-block size)."""
MIN_SIDE, MAX_SIDE = 64, 4096
MIN_FPS = 1.0
"""Fewest frames per second: a GIF stores each frame's delay in hundredths of a second in
16 bits (at most 655 s), and ffmpeg's frame rate is a fraction of small integers; one
frame a second is the slowest a video that moves needs."""
MAX_FPS = 120.0
MAX_GIF_FPS = 50.0
"""Browsers slow GIF frame delays under 20 ms down to 100 ms."""
MAX_HOLD = 60.0
"""Longest hold of the last frame (seconds): a pause to read the outcome, not a still."""

# ---------------------------------------------------------------------- validation


def check_size(size: Sequence[int]) -> tuple[int, int]:
    """``(W, H)`` as ints, each a multiple of 16 in [64, 4096]; ValueError otherwise."""
    try:
        w, h = (int(v) for v in size)
    except (TypeError, ValueError):
        raise ValueError(f"size: expected (width, height), got {size!r}") from None
    if tuple(size) != (w, h):
        raise ValueError(f"size: expected whole numbers, got {size!r}")
    for name, v in (("width", w), ("height", h)):
        if not (MIN_SIDE <= v <= MAX_SIDE) or v % SIZE_STEP:
            raise ValueError(
                f"size: {name} {v} must be a multiple of {SIZE_STEP} between "
                f"{MIN_SIDE} and {MAX_SIDE}"
            )
    return w, h


def check_output(path: str | Path) -> str:
    """The video format (``".mp4"`` or ``".gif"``) of ``path``, which must be writable.

    Raises :class:`OutputError` (one line naming the path) for another extension, a
    missing or unwritable folder, or a path that is a folder.
    """
    target = Path(path)
    suffix = target.suffix.lower()
    if suffix not in VIDEO_FORMATS:
        raise OutputError(
            f"{target}: unsupported video format {target.suffix or '(none)'!r} (use .mp4 or .gif)"
        )
    check_writable_file(target)
    return suffix


def check_fps(fps: float, suffix: str) -> float:
    """``fps`` as a float in [1, 120], at most 50 for a ``".gif"``; ValueError otherwise."""
    fps = float(fps)
    if not (math.isfinite(fps) and MIN_FPS <= fps <= MAX_FPS):
        raise ValueError(f"fps: must lie in [{MIN_FPS:g}, {MAX_FPS:g}], got {fps:g}")
    if suffix == ".gif" and fps > MAX_GIF_FPS:
        raise ValueError(
            f"fps: at most {MAX_GIF_FPS:g} for a GIF (browsers slow shorter "
            f"frame delays down), got {fps:g}"
        )
    return fps


def ffmpeg_problem() -> str | None:
    """Why no MP4 can be written here (one phrase: ffmpeg is missing or not executable), or
    None.  Checked before anything is simulated, so a missing ffmpeg is one line at once,
    not a traceback after the episode."""
    import os
    import shutil

    try:
        from imageio_ffmpeg import get_ffmpeg_exe

        exe = get_ffmpeg_exe()
    except Exception as exc:  # ImportError, imageio-ffmpeg's RuntimeError, ...
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        return f"ffmpeg: not available ({first[:160]})"
    found = exe if os.path.dirname(exe) else shutil.which(exe)
    if not found or not os.path.isfile(found) or not os.access(found, os.X_OK):
        return f"ffmpeg: {exe} is not an executable file"
    return None


def check_hold(hold: float) -> float:
    """``hold`` (seconds the last frame is repeated) if in [0, 60]; ValueError otherwise."""
    if not (math.isfinite(hold) and 0 <= hold <= MAX_HOLD):
        raise ValueError(f"hold: must lie in [0, {MAX_HOLD:g}] seconds, got {hold}")
    return hold


# ---------------------------------------------------------------------- the MP4 encoder

FFMPEG_LOG_LIMIT = 64 * 1024
"""Bytes of ffmpeg's error output kept (the first line is reported)."""


class FfmpegEncoder:
    """An ffmpeg process encoding raw RGB frames from its stdin into an H.264 MP4.

    The command is the one imageio-ffmpeg builds for these settings (same bytes out), but
    ffmpeg's exit is checked: imageio-ffmpeg ignores it, so a disk that fills up while the
    trailer is written ("Error writing trailer") left a corrupt file that looked finished.
    Here :meth:`close` raises :class:`OutputError` unless ffmpeg exited with status 0 and
    printed nothing at ``-v error`` (where it prints only errors).
    """

    def __init__(
        self, path: Path, size: tuple[int, int], fps: float, quality: float, *, name: Path
    ) -> None:
        from imageio_ffmpeg import get_ffmpeg_exe  # only an MP4 needs ffmpeg

        self.name = name
        """The video as errors name it (``path`` is the temporary file ffmpeg writes)."""
        crf = int((1 - quality / 10.0) * 51)  # imageio-ffmpeg's libx264 quality scale
        command = [
            get_ffmpeg_exe(),
            "-y",
            "-f",
            "rawvideo",
            "-vcodec",
            "rawvideo",
            "-s",
            f"{size[0]:d}x{size[1]:d}",
            "-pix_fmt",
            "rgb24",
            "-r",
            str(Fraction(fps).limit_denominator()),
            "-i",
            "-",
            "-an",
            "-vcodec",
            "libx264",
            "-pix_fmt",
            "yuv420p",
            "-crf",
            str(crf),
            "-v",
            "error",
            f"file:{path}",  # never read as a protocol ("a:b.mp4")
        ]
        self._log = bytearray()
        # Its own process group: Ctrl-C reaches Python only, which then stops ffmpeg.
        self._process = subprocess.Popen(
            command,
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            process_group=0,
        )
        assert self._process.stderr is not None
        self._reader = threading.Thread(
            target=self._read_log, args=(self._process.stderr,), daemon=True
        )
        self._reader.start()

    def _read_log(self, stream: IO[bytes]) -> None:
        """Drain ffmpeg's stderr (a full pipe would stall it), keeping the first bytes."""
        for chunk in iter(lambda: stream.read(4096), b""):
            if len(self._log) < FFMPEG_LOG_LIMIT:
                self._log += chunk
        stream.close()

    def _failure(self) -> OutputError:
        """ffmpeg has exited badly: the error naming the video and ffmpeg's first line."""
        self._process.wait()
        self._reader.join(timeout=5.0)
        lines = [ln.strip() for ln in self._log.decode(errors="replace").splitlines()]
        lines = [ln for ln in lines if ln]
        # "[out#0/mp4 @ 0x...] Error writing trailer: ..." -> the text after the context
        trailer = [ln for ln in lines if "Error writing trailer" in ln]
        first = (trailer or lines or [f"exit status {self._process.returncode}"])[0]
        first = first.split("] ", 1)[-1] if first.startswith("[") else first
        return OutputError(f"{self.name}: ffmpeg could not write the video ({first[:200]})")

    def write(self, frame: np.ndarray) -> None:
        """Send one (H, W, 3) uint8 frame."""
        assert self._process.stdin is not None
        try:
            self._process.stdin.write(np.ascontiguousarray(frame).data)
        except OSError:  # ffmpeg is gone (broken pipe): say why it went
            raise self._failure() from None

    def close(self) -> None:
        """Finish the video; :class:`OutputError` unless ffmpeg closed it cleanly."""
        assert self._process.stdin is not None
        try:
            self._process.stdin.close()
        except OSError:
            raise self._failure() from None
        self._process.wait()
        self._reader.join(timeout=5.0)
        if self._process.returncode != 0 or self._log.strip():
            raise self._failure()

    def kill(self) -> None:
        """Stop ffmpeg at once (its file is thrown away)."""
        if self._process.poll() is None:
            self._process.kill()
        with contextlib.suppress(OSError):
            if self._process.stdin is not None:
                self._process.stdin.close()
        self._process.wait()
        self._reader.join(timeout=5.0)


# ---------------------------------------------------------------------- writing


class VideoWriter:
    """Frames appended one by one into ``path`` (.mp4 via imageio-ffmpeg, .gif via Pillow).

    Writes to a temporary file beside ``path`` that is renamed on :meth:`close`, so
    an interrupted render leaves nothing behind; :meth:`abort` discards it.  An MP4
    streams every frame straight to ffmpeg (H.264, yuv420p).  A GIF keeps each frame
    as one byte per pixel (quantised to the first frame's palette) until closed,
    because Pillow writes a GIF in one go.
    """

    def __init__(self, path: str | Path, fps: float, *, quality: float = 7.0) -> None:
        self.path = Path(path)
        self.suffix = check_output(self.path)
        self.fps = check_fps(fps, self.suffix)
        if self.suffix == ".mp4":
            problem = ffmpeg_problem()
            if problem is not None:
                raise OutputError(f"{self.path}: {problem}")
        self.frames = 0
        self._size: tuple[int, int] | None = None
        self._context = atomic_path(self.path)
        self._tmp = self._context.__enter__()
        self._closed = False
        self._gif: list[Any] = []
        self._palette: Any = None
        self._mp4: FfmpegEncoder | None = None
        self._quality = quality

    def append(self, frame: np.ndarray) -> None:
        """Add one (H, W, 3) uint8 frame; every frame must have the first one's size."""
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(
                f"frame: expected an (H, W, 3) uint8 array, got {frame.shape} {frame.dtype}"
            )
        h, w = frame.shape[:2]
        if self._size is None:
            check_size((w, h))
            self._size = (w, h)
            if self.suffix == ".mp4":  # ffmpeg starts with the first frame: it needs the size
                try:
                    self._mp4 = FfmpegEncoder(
                        self._tmp, self._size, self.fps, self._quality, name=self.path
                    )
                except OSError as exc:
                    raise write_failure(self.path, exc) from None
        elif (w, h) != self._size:
            raise ValueError(
                f"frame: size {w}x{h} differs from the first frame's "
                f"{self._size[0]}x{self._size[1]}"
            )
        if self._mp4 is not None:
            self._mp4.write(frame)
        else:
            from PIL import Image

            image = Image.fromarray(frame, "RGB")
            if self._palette is None:
                self._palette = image.quantize(
                    256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE
                )
                self._gif.append(self._palette)
            else:
                self._gif.append(image.quantize(palette=self._palette, dither=Image.Dither.NONE))
        self.frames += 1

    def close(self) -> Path:
        """Finish the file and move it into place; returns its path."""
        if self._closed:
            return self.path
        try:
            if self.frames == 0:
                raise ValueError(f"{self.path}: no frames to write")
            if self._mp4 is not None:
                self._mp4.close()
                self._mp4 = None
            else:
                first, *rest = self._gif
                first.save(
                    self._tmp,
                    format="GIF",
                    save_all=True,
                    append_images=rest,
                    duration=max(10, round(1000.0 / self.fps)),
                    loop=0,
                    optimize=False,
                )
                self._gif.clear()
        except BaseException as exc:
            self.abort(exc)
            raise
        self._closed = True
        self._context.__exit__(None, None, None)
        return self.path

    def abort(self, exc: BaseException | None = None) -> None:
        """Discard the temporary file; ``path`` is left as it was."""
        if self._closed:
            return
        self._closed = True
        if self._mp4 is not None:
            with contextlib.suppress(Exception):  # the file is thrown away anyway
                self._mp4.kill()
            self._mp4 = None
        self._gif.clear()
        error = exc if exc is not None else RuntimeError("video aborted")
        try:
            self._context.__exit__(type(error), error, error.__traceback__)
        except BaseException as raised:
            if raised is not error:
                raise

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type: Any, exc: BaseException | None, tb: Any) -> None:
        if exc is None:
            self.close()
        else:
            self.abort(exc)


def write_video(
    frames: Iterable[np.ndarray],
    path: str | Path,
    fps: float = 30.0,
    *,
    hold: float = 0.0,
    quality: float = 7.0,
) -> int:
    """Write (H, W, 3) uint8 frames to ``path`` (.mp4 or .gif, from the extension).

    ``frames`` may be any iterable (a generator is consumed as it goes); ``hold``
    seconds of the last frame are appended so a looping video pauses on the outcome.
    Returns the number of frames written.  Raises :class:`OutputError` for an
    unsupported extension or an unwritable folder; on any error no file is left.
    """
    check_hold(hold)
    with VideoWriter(path, fps, quality=quality) as writer:
        last = None
        for frame in frames:
            writer.append(frame)
            last = frame
        if last is not None:
            for _ in range(round(hold * writer.fps)):
                writer.append(last)
        return writer.frames
