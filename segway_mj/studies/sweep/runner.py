"""Where a sweep's chunks run: threads or processes of this machine, or a Dask cluster; how
many runs a chunk holds, and the head start a local runner gets while a sweep is validated."""

from __future__ import annotations

import multiprocessing as mp
import os
import re
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import (
    FIRST_COMPLETED,
    Future,
    ProcessPoolExecutor,
    ThreadPoolExecutor,
    wait,
)
from pathlib import Path
from typing import Any

from segway_mj import signals
from segway_mj.batch import (
    Cancelled,
    RunSummary,
    error_summary,
    is_compiled,
    run_one,
    simulate_batch,
)
from segway_mj.scenario import Scenario, ScenarioError
from segway_mj.studies import results as store
from segway_mj.studies.sweep.spec import Sweep

# A runner takes the chunks (index, scenarios) and a callback of the runs done in the chunk in
# progress, and yields each chunk's summaries (index, summaries) as it finishes.
Progressed = Callable[[float], None]
Chunks = Iterator[tuple[int, list[Scenario]]]
Runner = Callable[[Chunks, Progressed], Iterator[tuple[int, list[RunSummary]]]]


def local_runner(workers: int = 0) -> LocalRunner:
    """Chunks on this machine. ``workers`` (0: one per core) threads of this process run
    compiled laws (they release the GIL: the cores run in parallel); a chunk with a Python
    (``module:Class``) controller goes to a process per worker instead. ``workers=1`` runs
    the chunks here, one after another (the sequential sweep)."""
    return LocalRunner(workers or os.cpu_count() or 1)


class LocalRunner:
    """:func:`local_runner`'s runner. Its threads may be given runs to start while the rest
    of the sweep is still being validated (:meth:`head_start`): their summaries wait for the
    chunk that holds them, and :meth:`close` stops them if the sweep does not go ahead."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._threads: ThreadPoolExecutor | None = None
        self._cancel = threading.Event()
        # Started runs by their scenario's id(); the scenario is held, so no id is reused.
        self._early: dict[int, tuple[Scenario, Future[RunSummary]]] = {}

    def _pool(self) -> ThreadPoolExecutor:
        if self._threads is None:
            self._cancel = threading.Event()
            self._threads = ThreadPoolExecutor(self.workers, thread_name_prefix="segway-mj-sweep")
        return self._threads

    def head_start(self, sc: Scenario) -> bool:
        """Start ``sc``'s run now if it runs on the threads (a compiled law, several
        workers): whether it did. The chunk that holds this very scenario object takes its
        summary."""
        if self.workers == 1 or not is_compiled(sc):
            return False
        self._early[id(sc)] = (sc, self._pool().submit(run_one, sc, self._cancel))
        return True

    def _run_of(self, sc: Scenario) -> Future[RunSummary]:
        early = self._early.pop(id(sc), None)
        return early[1] if early is not None else self._pool().submit(run_one, sc, self._cancel)

    def close(self) -> None:
        """Stop the runs in flight (within a fraction of a second) and the threads."""
        self._cancel.set()
        self._early.clear()
        if self._threads is not None:
            self._threads.shutdown(wait=True, cancel_futures=True)
            self._threads = None

    def __call__(
        self, chunks: Chunks, progressed: Progressed
    ) -> Iterator[tuple[int, list[RunSummary]]]:
        if self.workers == 1:
            for i, chunk in chunks:

                def part(f: float, n: int = len(chunk)) -> None:
                    progressed(f * n)

                yield i, simulate_batch(chunk, nthread=1, on_progress=part)
            return
        processes: ProcessPoolExecutor | None = None

        def submit(chunk: list[Scenario]) -> Future[list[RunSummary]]:
            nonlocal processes
            if all(is_compiled(sc) for sc in chunk):
                # Run by run, so that no thread idles at the end of another's chunk.
                return _gathered([self._run_of(sc) for sc in chunk])
            if processes is None:
                # fork starts a worker in milliseconds; the workers only run MuJoCo, numpy
                # and the user's controller.
                method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
                # A worker leaves Ctrl-C to this process, which stops it and reports once.
                processes = ProcessPoolExecutor(
                    self.workers,
                    mp_context=mp.get_context(method),
                    initializer=signals.quiet_worker,
                )
            return processes.submit(_remote_chunk, chunk)

        finished = False
        try:
            yield from _bounded(chunks, submit, 2 * self.workers + 1)
            finished = True
        finally:
            # On Ctrl-C: what finished was handed over; the runs in flight stop now.
            self.close()
            if processes is not None:
                procs = list((getattr(processes, "_processes", None) or {}).values())
                processes.shutdown(wait=finished, cancel_futures=True)
                if not finished:
                    for proc in procs:
                        proc.terminate()


def _gathered(runs: list[Future[RunSummary]]) -> Future[list[RunSummary]]:
    """One future for a chunk's runs: their summaries in order, once all are done (the
    first failure, if one failed)."""
    chunk: Future[list[RunSummary]] = Future()
    left = [len(runs)]
    lock = threading.Lock()

    def one_done(_: Future[RunSummary]) -> None:
        with lock:
            left[0] -= 1
            if left[0]:
                return
        if any(f.cancelled() for f in runs):  # the sweep was stopped
            chunk.cancel()
            return
        failed = next((f.exception() for f in runs if f.exception() is not None), None)
        if failed is not None:
            chunk.set_exception(failed)
        else:
            chunk.set_result([f.result() for f in runs])

    for f in runs:
        f.add_done_callback(one_done)
    return chunk


def _first_done(futures: Any) -> Any:
    return wait(futures, return_when=FIRST_COMPLETED).done


def _bounded(
    chunks: Chunks,
    submit: Callable[[list[Scenario]], Any],
    inflight: int,
    first_done: Callable[[Any], Any] = _first_done,
) -> Iterator[tuple[int, list[RunSummary]]]:
    """Submit chunks, at most ``inflight`` at a time, and yield each as it finishes: the
    workers never wait for the next chunk, and a sweep of any size holds a few chunks."""
    pending: dict[Any, tuple[int, int]] = {}
    source = iter(chunks)
    exhausted = False
    while True:
        while not exhausted and len(pending) < inflight:
            item = next(source, None)
            if item is None:
                exhausted = True
                break
            index, chunk = item
            pending[submit(chunk)] = (index, len(chunk))
        if not pending:
            return
        for future in first_done(list(pending)):
            index, size = pending.pop(future)
            yield index, _chunk_result(future, size)


def _chunk_result(future: Any, size: int) -> list[RunSummary]:
    """A chunk's rows; a chunk whose worker failed as a whole gives error rows (the sweep
    goes on). Ctrl-C and a cancelled run are not results: they propagate."""
    try:
        result: list[RunSummary] = future.result()
        return result
    except (KeyboardInterrupt, Cancelled):
        raise
    except Exception as exc:
        stopped = signals.received()
        if stopped is not None:  # a worker the same stop signal ended: not the run's failure
            raise signals.Interrupted(stopped) from None
        return [error_summary(f"worker failed: {type(exc).__name__}: {exc}")] * size


# A chunk carries at least this many physics steps (about a second of two cores' work), so
# that a short sweep is not cut into parts that cost more to write and merge than their runs.
MIN_CHUNK_STEPS = 1_000_000


def chunk_size(sweep: Sweep, remaining: int, workers: int, steps_per_run: int = 0) -> int:
    """Runs per chunk: at most the sweep's ``chunk``, and about four chunks per worker, so
    that results land (and survive a Ctrl-C) while the sweep runs; but not fewer runs than
    make :data:`MIN_CHUNK_STEPS` (``steps_per_run``: a run's physics steps, 0 unknown)."""
    workers = workers or os.cpu_count() or 1
    least = -(-MIN_CHUNK_STEPS // steps_per_run) if steps_per_run > 0 else 1
    return max(1, min(sweep.chunk, remaining, max(-(-remaining // (4 * workers)), least)))


def _remote_chunk(chunk: list[Scenario]) -> list[RunSummary]:
    return simulate_batch(chunk, nthread=1)  # a worker's threads are the cluster's to give


# The schemes of Dask's comm registry that reach another process (not ``inproc``).
CLUSTER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
_ADDRESS = re.compile(
    r"(?:(?P<scheme>[A-Za-z][A-Za-z0-9+.-]*)://)?"
    r"(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(?P<port>[0-9]{1,5})"
)


def check_cluster_address(address: str) -> str:
    """``address`` if it has the form of a Dask scheduler's (``tcp://HOST:PORT``, or
    ``HOST:PORT``, or another of ``CLUSTER_SCHEMES``); else the error naming ``--cluster``.

    Checked before any work: Dask itself only says so (as a ``ValueError``) when it connects.
    """
    m = _ADDRESS.fullmatch(address)
    scheme = (m.group("scheme") or "tcp") if m else ""
    if m is None or scheme not in CLUSTER_SCHEMES or not 1 <= int(m.group("port")) <= 65535:
        rule = "expected a Dask scheduler address tcp://HOST:PORT"
        if m is not None and scheme not in CLUSTER_SCHEMES:
            rule += f" (schemes: {', '.join(CLUSTER_SCHEMES)}; not {scheme}://)"
        elif m is not None:
            rule += " (port 1-65535)"
        raise ScenarioError("--cluster", address, rule)
    return address


def connect(address: str, timeout: float = 10.0) -> Any:
    """A Dask ``Client`` of the scheduler at ``address``; else the error naming ``--cluster``."""
    check_cluster_address(address)
    try:
        from dask.distributed import Client
    except ImportError:
        raise ScenarioError(
            "--cluster", address, "needs dask: pip install -e '.[cluster]'"
        ) from None
    try:
        return Client(address, timeout=f"{timeout}s")
    except (OSError, TimeoutError, ValueError) as exc:  # ValueError: an address Dask refuses
        raise ScenarioError("--cluster", address, f"cannot reach the scheduler ({exc})") from None


def cluster_runner(address: str, timeout: float = 10.0) -> tuple[Runner, Any]:
    """Chunks of runs as tasks on a Dask distributed scheduler at ``address``."""
    client = connect(address, timeout)
    from dask.distributed import wait as dask_wait

    def run(chunks: Chunks, progressed: Progressed) -> Iterator[tuple[int, list[RunSummary]]]:
        inflight = 2 * max(1, sum(client.nthreads().values()))
        yield from _bounded(
            chunks,
            lambda chunk: client.submit(_remote_chunk, chunk, pure=False),
            inflight,
            lambda futures: dask_wait(futures, return_when="FIRST_COMPLETED").done,
        )

    return run, client


def head_start(
    runner: Runner, sweep: Sweep, output: Path, workers: int
) -> Callable[[Scenario], bool] | None:
    """What :func:`validated` gives each run to start it while the rest are validated: the
    runner's ``head_start`` (:class:`LocalRunner`'s), for the runs of the chunks it holds at
    once; None for a runner without one, or when ``output`` is there already (a resumed
    sweep knows which runs to skip only once every id is known). Nothing is written before
    every run is valid: a bad run stops the sweep, and :func:`close_runner` the runs started."""
    start = getattr(runner, "head_start", None)
    if start is None or os.path.lexists(output) or store.part_paths(output):
        return None
    given = [0, 0]  # runs given, runs to give

    def give(sc: Scenario) -> bool:
        if given[0] == 0:  # the chunks' size, as run_sweep will cut them
            size = chunk_size(sweep, len(sweep.points), workers, sc.steps)
            given[1] = (2 * getattr(runner, "workers", 1) + 1) * size
        given[0] += 1
        return given[0] <= given[1] and bool(start(sc))

    return give


def close_runner(runner: Runner) -> None:
    """Stop the runs a runner was given a head start on (when the sweep does not go on)."""
    close = getattr(runner, "close", None)
    if close is not None:
        close()
