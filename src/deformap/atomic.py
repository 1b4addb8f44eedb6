"""Atomic file output: write to a temporary file in the target folder, then rename.

A reader never sees a half-written file, and an interrupted run leaves no partial output behind.

What the output path names decides how it is written (docs/reliability.md):

- a regular file or a new name: a temporary file beside it, renamed onto it on success;
- a symbolic link: written *through* — the link stays, its final target is replaced atomically;
- a character device or a FIFO (``/dev/stdout``, ``/dev/null``, a named pipe): opened and written
  directly, since a device node or a pipe cannot be replaced (and must not be);
- any other special file (a block device, a socket) or a folder: refused with an
  :class:`~deformap.errors.OutputError`.

Temporary files are named ``.<name>.deformap-<pid>-<random>.tmp``. A process killed with SIGKILL
cannot remove its own; the next write into the same folder removes every such file whose process
is gone (the pid in the name says whose it is), so nothing accumulates.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from deformap.errors import OutputError

TEMP_MARK = "deformap"
"""The word in every temporary file name of our writers (``.<name>.deformap-<pid>-<random>.tmp``)."""
_TEMP_PATTERN = re.compile(r"^\..+\." + TEMP_MARK + r"-(\d+)-[^.]+\.tmp$")
_cleaned: set[str] = set()  # folders already swept by this process


def resolve_output(path: str | os.PathLike[str]) -> tuple[Path, str]:
    """Where a write to ``path`` lands and how: ``(target, kind)``, kind ``"replace"`` (regular
    file or new name; symlinks followed to their final target) or ``"direct"`` (a character device
    or FIFO). Raises :class:`OutputError` for a folder or another special file."""
    given = Path(path)
    try:  # a link to a stream is opened through the link: /dev/stdout -> /proc/self/fd/1 -> "pipe:[N]",
        # whose final target has no name in the file system
        if stat.S_ISCHR(os.stat(given).st_mode) or stat.S_ISFIFO(os.stat(given).st_mode):
            return given, "direct"
    except OSError:
        pass  # a new name, a dangling link or an unreadable path: decided below
    target = Path(os.path.realpath(given)) if given.is_symlink() else given
    try:
        st = os.stat(target)
    except FileNotFoundError:
        return target, "replace"
    except OSError as exc:
        raise OutputError(f"{given}: cannot be written ({exc.strerror or exc})") from None
    mode = st.st_mode
    if stat.S_ISREG(mode):
        return target, "replace"
    if stat.S_ISDIR(mode):
        raise OutputError(f"{given}: is a folder, expected a file name")
    if stat.S_ISCHR(mode) or stat.S_ISFIFO(mode):
        return target, "direct"
    kind = "block device" if stat.S_ISBLK(mode) else "socket" if stat.S_ISSOCK(mode) else "special file"
    raise OutputError(f"{given}: is a {kind}; deformap writes regular files, character devices and pipes only")


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def clean_stale_temporaries(folder: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporary files of our writers in ``folder`` whose process no longer runs;
    returns the paths removed. Files of live processes (a parallel worker's write) are kept."""
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        m = _TEMP_PATTERN.match(entry.name)
        if m is None or _pid_alive(int(m.group(1))):
            continue
        with contextlib.suppress(FileNotFoundError, IsADirectoryError, PermissionError):
            os.unlink(entry.path)
            removed.append(Path(entry.path))
    return removed


def _sweep_once(folder: Path) -> None:
    key = os.path.abspath(folder)
    if key not in _cleaned:
        _cleaned.add(key)
        clean_stale_temporaries(folder)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO[Any]]:
    """Open ``path`` for writing so that it only ever holds a complete output.

    A regular file (or a symlink's target) is written to a temporary file beside it and renamed
    onto it on success; on any exception the temporary file is removed and the old content is
    left untouched. A character device or FIFO is written directly. See the module docstring.
    """
    target, kind = resolve_output(path)
    if kind == "direct":
        try:
            handle = open(target, mode)  # noqa: SIM115 - closed below
        except OSError as exc:
            raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
        with handle:
            yield handle
        return
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        _sweep_once(target.parent)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.{TEMP_MARK}-{os.getpid()}-", suffix=".tmp",
                                        dir=target.parent)
    except OSError as exc:  # a path the user gave that cannot hold a file: bad input, not a crash
        raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    try:
        # mkstemp creates the file 0600; keep an existing file's permissions, else give the output
        # the permissions a plain open() would.
        try:
            perms = stat.S_IMODE(os.stat(target).st_mode)
        except FileNotFoundError:
            perms = 0o666 & ~_current_umask()
        os.chmod(tmp_name, perms)
        with os.fdopen(fd, mode) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp_name, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        raise


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_json(path: str | os.PathLike[str], payload: Any) -> None:
    """Write ``payload`` as indented JSON, atomically.

    The payload is serialised before the file is opened, so a value JSON cannot hold (NaN,
    infinity) raises ``ValueError`` without touching the output.
    """
    text = json.dumps(payload, indent=2, allow_nan=False) + "\n"
    write_text(path, text)


def write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` atomically."""
    with atomic_open(path, "w") as handle:
        handle.write(text)
