"""Output paths: a regular file or nothing there, written whole or not at all."""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

from segway_mj.scenario import ScenarioError

PARTIAL = ".partial"


def partial_path(path: Path) -> Path:
    """Where an output is written before it is complete: ``NAME.partial``, same folder."""
    return path.with_name(path.name + PARTIAL)


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def not_a_file(path: Path) -> str | None:
    """Why ``path`` may not be written over, or None (a regular file, or nothing there)."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        return None  # the folder check names the file in the way
    if stat.S_ISREG(mode):
        return None
    return f"is {_kind(mode)}, not a regular file (outputs are regular files)"


def _existing_folder(path: Path) -> tuple[Path, str | None]:
    """The nearest existing ancestor of ``path`` and why it cannot hold a file, if it cannot."""
    folder = path.absolute().parent
    while True:
        try:
            mode = os.stat(folder).st_mode
        except (FileNotFoundError, NotADirectoryError):
            folder = folder.parent
            continue
        if not stat.S_ISDIR(mode):
            return folder, f"cannot write there: {folder} is not a directory"
        return folder, None


def _probe(folder: Path) -> str | None:
    """Create and remove an empty file in ``folder``: the real test of writing there (root
    ignores permission bits, a read-only mount does not)."""
    try:
        fd, name = tempfile.mkstemp(prefix=".segway-mj-probe-", dir=folder)
    except FileNotFoundError as exc:  # a folder that exists but takes no files: /proc, /sys
        return f"{folder} takes no new files ({exc.strerror or exc})"
    except OSError as exc:
        return str(exc.strerror or exc)
    os.close(fd)
    os.unlink(name)
    return None


def check_output(path: Path, flag: str, *, folder: bool = False) -> None:
    """Fail before any work unless ``path`` can become this tool's output.

    A file output must be a regular file or absent (never a device, FIFO or directory),
    in a folder that is, or can be created as, a writable directory. With ``folder`` the
    path itself must be a directory or absent, and writable. Nothing is created: the
    error, a :class:`ScenarioError`, names ``flag``, the path and the rule.
    """
    path = Path(path)
    if not folder and (not path.name or path.name in (".", "..")):
        raise ScenarioError(flag, str(path) or "''", "names a folder, not a file")
    if folder:
        try:
            mode = os.stat(path).st_mode
        except (FileNotFoundError, NotADirectoryError):
            mode = None
        if mode is not None and not stat.S_ISDIR(mode):
            raise ScenarioError(flag, str(path), f"is {_kind(mode)}, not a directory")
        if mode is not None:
            reason = _probe(path)
            if reason:
                raise ScenarioError(flag, str(path), f"cannot write there: {reason}")
            return
    else:
        problem = not_a_file(path)
        if problem:
            raise ScenarioError(flag, str(path), problem)
        partial = not_a_file(partial_path(path))
        if partial:
            raise ScenarioError(flag, str(partial_path(path)), partial)
    target = path if folder else path.parent
    base, problem = _existing_folder(target / "x")
    if problem is None:
        reason = _probe(base)
        if reason and base != target.absolute():
            problem = f"cannot write there: cannot create the folder {target} ({reason})"
        elif reason:
            problem = f"cannot write there: {reason}"
    if problem:
        raise ScenarioError(flag, str(path), problem)


@contextlib.contextmanager
def atomic_output(path: Path) -> Iterator[Path]:
    """Yield the partial path to write; on success fsync it and rename it to ``path``.

    A reader never sees a half-written file under ``path``, an existing file there is
    replaced only by a complete one, and the partial is removed in every failure path
    (including Ctrl-C). A failure is an ``OSError`` that names ``path``, not the partial.
    """
    path = Path(path)
    tmp = partial_path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        # What stands there now may not be what was checked before the work began.
        problem = not_a_file(path)
        if problem:
            raise OSError(None, problem)
        os.replace(tmp, path)
    except OSError as exc:
        _remove(tmp)
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
    except BaseException:
        _remove(tmp)
        raise
    _fsync_folder(path.parent)


def move_into(src: Path, path: Path) -> None:
    """Put the complete, synced file ``src`` under ``path`` (same filesystem) as
    :func:`atomic_output` would put its partial: only over a regular file or nothing."""
    path = Path(path)
    try:
        problem = not_a_file(path)
        if problem:
            raise OSError(None, problem)
        os.replace(src, path)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
    _fsync_folder(path.parent)


def _remove(tmp: Path) -> None:
    with contextlib.suppress(OSError):
        if not tmp.is_dir():
            tmp.unlink(missing_ok=True)


def _fsync_folder(folder: Path) -> None:
    # The rename is durable once the folder's entry is on disk; not every filesystem
    # lets a folder be opened for that, and the file itself is already complete.
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def write_text(path: Path, text: str) -> None:
    """``text`` (UTF-8) into ``path`` through :func:`atomic_output`."""
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
