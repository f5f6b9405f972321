"""Writing files so that an interruption or a failed write never leaves a half-written
one behind.

Every output of the project goes through :func:`atomic_path` (or its helpers
:func:`write_text_atomic`, :func:`write_bytes_atomic`, :func:`write_files_atomic`): the
data is written to a temporary file beside the target and renamed onto it only once
complete.  A write that fails (a full disk, a quota) is an :class:`OutputError` naming the
target, and the previous file stays.  A symbolic link is written through (the file it
names is replaced, the link stays), a device or FIFO is written in place.
:func:`stdout_checked` does the same for standard output: ``> /dev/full`` is the one line
``stdout: No space left on device``.

An output folder is claimed for the life of the run that writes it (:func:`claim_folder`:
an ``flock``-held ``.claim`` file, or where there is no ``flock`` an exclusive-create one
holding the holder's pid): a second run into the same folder is refused in one line
naming the folder and the holder, instead of mixing its files with the first's.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import signal
import socket
import stat
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, TextIO

try:  # POSIX: an advisory lock the kernel drops with its holder, however it ends
    import fcntl
except ImportError:  # pragma: no cover - Windows: exclusive create with the holder's pid
    fcntl = None  # type: ignore[assignment]


class OutputError(ValueError):
    """An output path cannot be written; the message is one line naming it."""


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold Ctrl-C and SIGTERM until the block is done, so files written together (a
    checkpoint and the results it vouches for) are never left half updated.  A signal
    that arrives meanwhile is delivered on exit."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held = {signal.SIGINT, signal.SIGTERM}
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def write_failure(target: str | Path, exc: OSError) -> OutputError:
    """The one-line error of a write to ``target`` that failed (a full disk, a quota, an
    I/O error): ``TARGET: cannot write it (No space left on device)``."""
    return OutputError(f"{target}: cannot write it ({exc.strerror or exc})")


def _destination(target: Path) -> tuple[Path, bool]:
    """Where a write to ``target`` lands, and whether it is written in place.

    A symbolic link is written through: the destination is the file it finally names (so
    the link survives), also when that file does not exist yet (a dangling link).  An
    existing character device or FIFO (``/dev/null``, ``/dev/stdout``, a named pipe) is
    written in place, as a stream: renaming a temporary file onto it would replace the
    device itself.  Anything else that is not a regular file is refused.
    """
    try:
        st = os.stat(target)  # follows links, /proc's magic ones too
    except FileNotFoundError:
        st = None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise OutputError(f"{target}: symbolic link loop") from None
        if exc.errno == errno.ENOTDIR:
            raise OutputError(f"{target}: a part of the path is not a folder") from None
        raise OutputError(f"{target}: cannot use it ({exc.strerror or exc})") from None
    if st is not None:
        if stat.S_ISCHR(st.st_mode) or stat.S_ISFIFO(st.st_mode):
            return target, True
        if stat.S_ISDIR(st.st_mode):
            raise OutputError(f"{target}: is a folder, not a file")
        if not stat.S_ISREG(st.st_mode):
            raise OutputError(f"{target}: not a regular file (a device or socket)")
    if not target.is_symlink():
        return target, False
    real = Path(os.path.realpath(target))
    if real.is_symlink():  # realpath stops where it cannot go on
        raise OutputError(f"{target}: symbolic link loop")
    if st is None and not real.parent.is_dir():
        raise OutputError(
            f"{target}: dangling symbolic link to {real}, whose folder {real.parent} does not exist"
        )
    return real, False


def _where(target: Path, dest: Path) -> str:
    """``target`` as an error names it, with the file it links to if it is a link."""
    return str(target) if dest == target else f"{target} (a link to {dest})"


def check_writable_file(path: str | Path) -> Path:
    """Refuse, before any work, a file path that could not be written: a folder, a
    missing folder, or a folder where no file can be created (read-only, ``/proc``).

    The check creates and removes a probe file, which is the only test that holds for
    root, read-only mounts and special file systems alike.  A symbolic link is checked
    where it leads (writes go through it, :func:`atomic_path`); a device or FIFO must be
    writable itself.
    """
    target = Path(path)
    dest, in_place = _destination(target)
    if in_place:
        if not os.access(dest, os.W_OK):
            raise OutputError(f"{target}: cannot write it (permission denied)")
        return target
    folder = dest.parent if str(dest.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"{_where(target, dest)}: folder {folder} does not exist")
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".probe", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(
            f"{_where(target, dest)}: cannot write in {folder} ({exc.strerror or exc})"
        ) from None
    return target


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    The temporary file keeps ``suffix`` (e.g. ``.mp4``) so that writers which pick a
    format from the extension still work.  On any error the temporary file is
    removed and ``path`` is left as it was; an ``OSError`` of the block (a full disk, a
    quota) becomes an :class:`OutputError` naming ``path`` (:func:`write_failure`).

    A symbolic link is written through, never replaced: the temporary file is made
    beside the file the link names and renamed onto that file (a dangling link gets its
    file created).  A character device or FIFO (``/dev/stdout``) is yielded itself and
    written in place (see :func:`_destination`).
    """
    target = Path(path)
    dest, in_place = _destination(target)
    if in_place:
        try:
            yield target
        except OSError as exc:
            raise write_failure(target, exc) from None
        return
    where = _where(target, dest)
    folder = dest.parent if str(dest.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"{where}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise OutputError(f"{where}: folder {folder} is not writable")
    try:
        fd, tmp_name = tempfile.mkstemp(
            prefix=f".{dest.name}.", suffix=suffix or target.suffix, dir=folder
        )
    except OSError as exc:
        raise OutputError(f"{where}: cannot write in {folder} ({exc.strerror or exc})") from None
    os.close(fd)
    tmp = Path(tmp_name)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual mode
    try:
        try:
            yield tmp
        except OSError as exc:
            raise write_failure(target, exc) from None
        try:
            os.replace(tmp, dest)
        except OSError as exc:
            raise write_failure(target, exc) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through :func:`atomic_path`."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through :func:`atomic_path`."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_files_atomic(files: Mapping[Path, str | bytes]) -> None:
    """Write several files that belong together: every one is written to its temporary
    file first, and only when all are written are they renamed into place, in the
    order given (put the file that vouches for the others last), so a failed write (a
    full disk) leaves every file as it was."""
    pending: list[tuple[Path, contextlib.AbstractContextManager[Path]]] = []

    def discard(exc: BaseException) -> None:
        while pending:
            _, context = pending.pop()
            with contextlib.suppress(BaseException):  # removing a temporary file
                context.__exit__(type(exc), exc, exc.__traceback__)

    try:
        for path, data in files.items():
            context = atomic_path(path)
            tmp = context.__enter__()
            pending.append((path, context))
            try:
                if isinstance(data, bytes):
                    tmp.write_bytes(data)
                else:
                    tmp.write_text(data)
            except OSError as exc:
                raise write_failure(path, exc) from None
    except BaseException as exc:
        discard(exc)
        raise
    while pending:  # every file is written: rename them, first to last
        _, context = pending.pop(0)
        try:
            context.__exit__(None, None, None)
        except BaseException as exc:
            discard(exc)
            raise


# ---------------------------------------------------------------------- standard output


class _CheckedStream:
    """A text stream whose failed writes are an :class:`OutputError` naming ``stdout``.

    Everything but ``write`` and ``flush`` is the wrapped stream's.  After a failure the
    real standard output is pointed at ``/dev/null``, so the interpreter's own flush at
    exit does not print a second error."""

    def __init__(self, stream: TextIO, name: str) -> None:
        self._stream = stream
        self._name = name

    def __getattr__(self, attr: str) -> Any:
        return getattr(self._stream, attr)

    def _failed(self, exc: OSError) -> None:
        if self._stream is sys.__stdout__:
            with contextlib.suppress(OSError, ValueError):
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, self._stream.fileno())
                os.close(devnull)
        if isinstance(exc, BrokenPipeError):  # the reader left (| head): not an error
            raise exc
        raise OutputError(f"{self._name}: {exc.strerror or exc}") from None

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except OSError as exc:
            self._failed(exc)
            raise  # unreachable: _failed raises

    def flush(self) -> None:
        try:
            self._stream.flush()
        except OSError as exc:
            self._failed(exc)


@contextlib.contextmanager
def stdout_checked() -> Iterator[None]:
    """Inside, a write to ``sys.stdout`` that fails (``> /dev/full``) raises
    :class:`OutputError` ``stdout: No space left on device``; on the way out stdout is
    flushed, so output still buffered is checked too."""
    stream = sys.stdout
    if stream is None or isinstance(stream, _CheckedStream):
        yield
        return
    checked = _CheckedStream(stream, "stdout")
    sys.stdout = checked  # type: ignore[assignment]
    try:
        yield
        checked.flush()
    finally:
        if sys.stdout is checked:
            sys.stdout = stream


def describe_os_error(exc: OSError) -> str:
    """An ``OSError`` as one line: ``FILE: reason`` (or the reason alone)."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    return f"{exc.filename}: {reason}" if exc.filename else reason


def format_problem(data: object, *, marker: str, version: int | None, what: str) -> str | None:
    """Why ``data`` (a loaded file) is not a ``what`` this version reads, or None if it is.

    A file is a dict whose ``format`` is ``marker`` and, unless ``version`` is None, whose
    ``format_version`` is ``version``.  The reason is a phrase to put after the file name.
    """
    if not isinstance(data, dict) or data.get("format") != marker:
        return f"not a {what} (no {marker!r} marker)"
    if version is not None and data.get("format_version") != version:
        return f"{what} format version {data.get('format_version')!r}, this version reads {version}"
    return None


# ---------------------------------------------------------------------- output folders

CLAIM_NAME = ".claim"
"""The file in an output folder that says a run holds it (:func:`claim_folder`)."""
_CLAIM_TRIES = 5
"""Attempts to take a claim file that keeps being replaced under us (a holder that ends
between our open and our lock, or a stale claim being removed)."""


class FolderBusy(OutputError):
    """An output folder another run holds; the message is one line naming the folder and
    the holder."""


def _holder_record(command: str) -> dict[str, Any]:
    return {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "command": command or " ".join(sys.argv),
    }


def _holder_text(data: bytes) -> str:
    """A claim file's holder as one phrase (``pid 1234 on host h since T: command``)."""
    try:
        holder = json.loads(data.decode())
        pid, host = int(holder["pid"]), str(holder["host"])
        since, command = str(holder["started"]), " ".join(str(holder["command"]).split())
    except (ValueError, KeyError, TypeError, AttributeError, UnicodeDecodeError):
        return "a run that left no readable record"
    if len(command) > 120:
        command = command[:117] + "..."
    return f"pid {pid} on {host} since {since}: {command}"


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` of this machine is running (a pid we may not signal is
    taken as running).  Never sends a signal on Windows, where ``os.kill`` would end the
    process: there the process is opened and its exit code read."""
    if pid <= 0:
        return False
    if sys.platform == "win32":  # pragma: no cover - Windows only
        import ctypes

        kernel32 = ctypes.windll.kernel32  # type: ignore[attr-defined]
        query, still_active = 0x1000, 259  # PROCESS_QUERY_LIMITED_INFORMATION, STILL_ACTIVE
        handle = kernel32.OpenProcess(query, False, pid)
        if not handle:
            return ctypes.get_last_error() == 5  # access denied: it exists
        try:
            code = ctypes.c_ulong()
            if not kernel32.GetExitCodeProcess(handle, ctypes.byref(code)):
                return True
            return code.value == still_active
        finally:
            kernel32.CloseHandle(handle)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return True
    return True


class FolderClaim:
    """A run's hold on its output folder, taken by :func:`claim_folder` and given up by
    :meth:`release` (also on leaving a ``with`` block).

    On POSIX the claim is an ``flock`` on ``FOLDER/.claim`` kept for the holder's life:
    the kernel drops it when the holder ends, however it ends (SIGKILL included), so a
    claim file left behind by a killed run is simply taken over.  Where ``fcntl`` does not
    exist (Windows) or the file system refuses locks, the claim is the file itself, made
    with exclusive create and holding the holder's pid and host: a claim whose pid no
    longer runs on this host is stale and taken over.
    """

    def __init__(
        self, folder: Path, fd: int | None, record: dict[str, Any], name: str = CLAIM_NAME
    ) -> None:
        self.folder = folder
        self.path = folder / name
        self._fd = fd
        """The locked claim file (None for an exclusive-create claim, whose file is closed
        at once: Windows cannot remove a file that is open)."""
        self._record = record
        self._held = True

    def release(self) -> None:
        """Give the folder up: the claim file is removed (only if it is still ours)."""
        if not self._held:
            return
        self._held = False
        fd, self._fd = self._fd, None
        if fd is None:
            with contextlib.suppress(OSError, ValueError, AttributeError):
                holder = json.loads(self.path.read_text())
                if (holder.get("pid"), holder.get("host")) == (
                    self._record["pid"],
                    self._record["host"],
                ):
                    os.unlink(self.path)
            return
        try:
            with contextlib.suppress(OSError):
                mine, now = os.fstat(fd), os.stat(self.path)
                if (mine.st_dev, mine.st_ino) == (now.st_dev, now.st_ino):
                    os.unlink(self.path)
        finally:
            os.close(fd)

    @property
    def held(self) -> bool:
        """Whether the claim is still held."""
        return self._held

    def __enter__(self) -> FolderClaim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _busy(folder: Path, flag: str, data: bytes, name: str = CLAIM_NAME) -> FolderBusy:
    where = f"{flag} {folder}" if flag else str(folder)
    return FolderBusy(
        f"{where}: in use by another run ({_holder_text(data)}); wait for it to end or "
        f"choose another folder (if no such run is going on, delete {folder / name})"
    )


def _claim_locked(folder: Path, flag: str, record: dict[str, Any], name: str) -> FolderClaim | None:
    """The flock claim, or None where the file system refuses locks."""
    assert fcntl is not None
    path = folder / name
    for _ in range(_CLAIM_TRIES):
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                data = os.pread(fd, 4096, 0)
                os.close(fd)
                raise _busy(folder, flag, data, name) from None
            os.close(fd)
            if exc.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                return None
            raise
        try:  # the file we locked must still be the claim file (not one just removed)
            mine, now = os.fstat(fd), os.stat(path)
        except FileNotFoundError:
            now = None
        if now is None or (mine.st_dev, mine.st_ino) != (now.st_dev, now.st_ino):
            os.close(fd)
            continue
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(record, allow_nan=False) + "\n").encode(), 0)
        return FolderClaim(folder, fd, record, name)
    raise _busy(folder, flag, b"", name)


def _claim_exclusive(folder: Path, flag: str, record: dict[str, Any], name: str) -> FolderClaim:
    """The claim as a file made with exclusive create (no ``flock``): a claim left by a
    process of this host that no longer runs is stale and replaced."""
    path = folder / name
    for _ in range(_CLAIM_TRIES):
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            try:
                data = path.read_bytes()
            except FileNotFoundError:
                continue  # released meanwhile
            try:
                holder = json.loads(data.decode())
                stale = holder["host"] == record["host"] and not pid_alive(int(holder["pid"]))
            except (ValueError, KeyError, TypeError, AttributeError, UnicodeDecodeError):
                stale = False  # an unreadable claim is not ours to remove
            if not stale:
                raise _busy(folder, flag, data, name) from None
            # take the stale claim aside atomically: only one of several takers wins
            aside = folder / f"{name}.stale.{os.getpid()}"
            try:
                os.replace(path, aside)
            except FileNotFoundError:
                continue
            if aside.read_bytes() != data:  # we took a fresh claim aside: put it back
                os.replace(aside, path)
                raise _busy(folder, flag, data, name) from None
            aside.unlink()
            continue
        try:
            os.write(fd, (json.dumps(record, allow_nan=False) + "\n").encode())
        finally:
            os.close(fd)
        return FolderClaim(folder, None, record, name)
    raise _busy(folder, flag, b"", name)


def claim_name(part: str = "") -> str:
    """The claim file of a whole folder (``.claim``), or of the files of one ``part`` of it
    (``.PART.claim``: a command whose files in a folder are named after their settings)."""
    return CLAIM_NAME if not part else f".{part}{CLAIM_NAME}"


def is_claim_file(name: str) -> bool:
    """Whether a file name is a claim file (of a whole folder or of a part)."""
    return name == CLAIM_NAME or (name.startswith(".") and name.endswith(CLAIM_NAME))


def claim_folder(
    folder: str | Path, *, flag: str = "--out", command: str = "", part: str = ""
) -> FolderClaim:
    """Claim the existing folder ``folder`` for this run's life, or :class:`FolderBusy`
    naming the folder and the run that holds it (its pid, host, start and command);
    ``flag`` names the option that gave the folder.  One mechanism for every command that
    writes an output folder: a second run into a claimed folder is refused before it reads
    or writes anything there (:class:`FolderClaim`).  With ``part``, only the files of that
    part are claimed (two runs of other parts may share the folder)."""
    target = Path(folder)
    record = _holder_record(command)
    name = claim_name(part)
    try:
        if fcntl is not None:
            claim = _claim_locked(target, flag, record, name)
            if claim is not None:
                return claim
        return _claim_exclusive(target, flag, record, name)
    except FolderBusy:
        raise
    except OSError as exc:
        where = f"{flag} {target}" if flag else str(target)
        raise OutputError(f"{where}: cannot claim it ({exc.strerror or exc})") from None


def files_besides_claim(folder: Path) -> list[Path]:
    """The files under ``folder`` but its claim file (what a run finds there besides
    itself; none if ``folder`` does not exist)."""
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.rglob("*") if not p.is_dir() and not is_claim_file(p.name))
