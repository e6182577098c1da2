"""The writer process of the MCAP logs: forked once, it writes one log after another while
the simulation runs. Blocks come through memory shared with it (a ring), each log file's
descriptor over their socket; it is kept between logs and retired when idle."""

from __future__ import annotations

import mmap
import multiprocessing as mp
import os
import signal
import socket
import threading
import warnings
from pathlib import Path
from typing import IO, Any

import numpy as np

from segway_mj.logs.mcap.logfile import LogFile
from segway_mj.logs.mcap.schema import foxglove_schemas
from segway_mj.signals import STOP_SIGNALS

RING_BYTES = 2 << 20  # memory shared with the writer process: a dozen planar blocks


def _serve(conn: Any, parent_end: Any, ring: mmap.mmap) -> None:
    """A writer process: one log after another, each as
    :meth:`~segway_mj.logs.mcap.sink.McapSink.open` hands it over; it ends when the
    simulation process closes its end (exits, or retires it when idle)."""
    parent_end.close()  # else this process keeps the socket open, never sees the parent go
    # Ctrl-C, `timeout`, `kill -TERM -PGID` and a closed terminal reach the whole process
    # group; the parent decides when a log ends, and a parent that is gone closes the socket.
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
    while True:
        try:
            message = conn.recv()
            fd = _recv_fd(conn)
        except (EOFError, OSError):
            return
        if not _serve_log(conn, ring, os.fdopen(fd, "wb"), *message[1:]):
            return


def _serve_log(
    conn: Any, ring: mmap.mmap, stream: IO[bytes], path: Path, file_args: tuple[Any, ...]
) -> bool:
    """Write one log: ``conn`` brings ``("fields", names)``, then blocks, ``("ring", offset,
    rows, end)`` for one in ``ring`` (see :meth:`~segway_mj.logs.mcap.sink.McapSink.write`;
    ``end`` goes back once it is written, freeing its place) or ``("write", block)`` for one
    sent whole; then ``("close", run)``, answered with the finish's error (empty if none).
    False if the simulation process is gone (the log is then finished as ``aborted``)."""
    error = ""
    try:
        stream.truncate(0)  # here, not in the simulation process: freeing the old file's blocks
        log: LogFile | None = LogFile(stream, path, *file_args)
    except Exception as exc:
        log, error = None, _reason(exc)
        stream.close()
        path.unlink(missing_ok=True)
    names: tuple[str, ...] = ()
    while True:
        try:
            message = conn.recv()
        except (EOFError, ConnectionResetError):  # the simulation process is gone: keep what
            # it sent (reset, not EOF, when it died with replies of ours unread)
            message = ("close", {"status": "aborted", "events": "[]"}, False)
        if message[0] == "fields":
            names = message[1]
        elif message[0] in ("ring", "write"):
            if log is not None and not error:
                try:
                    log.write(_ring_block(ring, names, *message[1:3]) if message[0] == "ring"
                              else message[1])  # fmt: skip
                    if not conn.poll():  # caught up with the simulation: time to spare
                        log.sync()
                except Exception as exc:
                    error = _reason(exc)
                    log.abandon()  # a log with a hole in it is not finished under its name
            if message[0] == "ring":
                try:
                    conn.send(message[3])  # its place in the ring is free again
                except OSError:  # the simulation process is gone
                    pass
        elif message[0] == "close":
            if log is not None and not error:
                try:
                    log.finish(message[1])
                except Exception as exc:
                    error = _reason(exc)
            try:
                conn.send(error)
            except OSError:
                return False
            return len(message) < 3


def _ring_block(
    ring: mmap.mmap, names: tuple[str, ...], offset: int, rows: int
) -> dict[str, np.ndarray]:
    """The block at ``offset`` in ``ring``: a (columns, rows) array of doubles, as columns."""
    data = np.frombuffer(ring, np.float64, len(names) * rows, offset).reshape(len(names), rows)
    return dict(zip(names, data, strict=True))


def send_fd(conn: Any, fd: int) -> None:
    sock = socket.socket(fileno=conn.fileno())  # the connection's own socket, borrowed
    try:
        socket.send_fds(sock, [b"f"], [fd])
    finally:
        sock.detach()


def _recv_fd(conn: Any) -> int:
    sock = socket.socket(fileno=conn.fileno())
    try:
        _, fds, _, _ = socket.recv_fds(sock, 1, 1)
    finally:
        sock.detach()
    if not fds:
        raise EOFError
    return fds[0]


def _reason(exc: BaseException) -> str:
    return (exc.strerror if isinstance(exc, OSError) else None) or str(exc)


IDLE_WRITER_S = 10.0  # a writer process kept this long after a log, for the next one


class Writer:
    """A writer process of this process and its end of their socket (messages, each log
    file's descriptor, replies), with the memory they share for blocks.

    Kept between logs (see :func:`take_writer`): forking a large process costs milliseconds,
    and while the child lives every page the parent writes is copied first; a logged run
    paid both every time. It is retired after :data:`IDLE_WRITER_S` without a log.
    """

    def __init__(self) -> None:
        import foxglove.mcap  # noqa: F401  # loaded before the fork: the writer starts at once

        foxglove_schemas()
        conn, child = mp.Pipe()
        # Shared with the writer process and touched once here, so that handing a block over
        # is one copy into memory already mapped: no pickling, no copy through the socket.
        populate = getattr(mmap, "MAP_POPULATE", 0)
        self.ring = mmap.mmap(-1, RING_BYTES, flags=mmap.MAP_SHARED | populate)
        # Signals stay blocked across the fork, so none reaches the child before it ignores
        # them (a handler inherited from the parent would end the writer).
        signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        try:
            with warnings.catch_warnings():
                # Python warns that fork() in a threaded process may deadlock the child on a
                # lock another thread held. The writer child takes none: it copies numpy
                # arrays, compresses and writes a file.
                warnings.filterwarnings(
                    "ignore", "This process .* is multi-threaded", DeprecationWarning
                )
                # A bare fork, not multiprocessing.Process: at exit multiprocessing would
                # terminate the writer, which must outlive a dying parent to finish the file.
                pid = os.fork()
            if pid == 0:
                code = 1
                try:
                    _serve(child, conn, self.ring)
                    code = 0
                finally:
                    os._exit(code)
        finally:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
        child.close()
        self.pid, self.conn = pid, conn
        self.gone = threading.Event()
        # Its exit status is collected as soon as it exits: no zombie, and nobody waits.
        threading.Thread(target=self._reap, name="mcap-writer-reaper", daemon=True).start()

    def _reap(self) -> None:
        try:
            os.waitpid(self.pid, 0)
        except ChildProcessError:  # collected already (a wait for any child elsewhere)
            pass
        self.gone.set()

    def retire(self) -> None:
        """Close this end: the writer process sees it and exits."""
        self.conn.close()


_pool_lock = threading.Lock()
_idle: list[tuple[Writer, threading.Timer]] = []  # this process's writers between logs


def take_writer() -> Writer:
    """An idle writer process of this process, or a new one."""
    with _pool_lock:
        while _idle:
            writer, timer = _idle.pop()
            timer.cancel()
            if not writer.gone.is_set():
                return writer
            writer.retire()
    return Writer()


def keep_writer(writer: Writer) -> None:
    timer = threading.Timer(IDLE_WRITER_S, _retire_idle, (writer,))
    timer.daemon = True
    with _pool_lock:
        _idle.append((writer, timer))
    timer.start()


def _retire_idle(writer: Writer) -> None:
    with _pool_lock:
        kept = [w for w, _ in _idle]
        if writer not in kept:
            return  # taken for a log meanwhile
        del _idle[kept.index(writer)]
    writer.retire()


def _forget_writers() -> None:
    """In a forked child (a writer process included): the parent's idle writers are not its
    own, and a copy of their socket would keep them from seeing the parent go."""
    global _pool_lock
    _pool_lock = threading.Lock()
    for writer, _ in _idle:
        writer.conn.close()
    _idle.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_writers)
