"""Robustness sweeps: a base scenario over a grid or seeded samples of any scenario keys."""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import multiprocessing as mp
import os
import re
import threading
import tomllib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import (
    FIRST_COMPLETED,
    Future,
    ProcessPoolExecutor,
    ThreadPoolExecutor,
    wait,
)
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from segway_mj import scenario as scenario_mod
from segway_mj.batch import (
    Cancelled,
    RunSummary,
    error_summary,
    is_compiled,
    run_one,
    simulate_batch,
)
from segway_mj.evaluate import metric_failures
from segway_mj.outputs import atomic_output, check_output
from segway_mj.scenario import Expect, Scenario, ScenarioError
from segway_mj.studies import results

SWEEP_DIR = scenario_mod.SCENARIO_DIR / "sweeps"
# A bound on one sweep's runs: days of work at any duration, and points that fit in memory.
MAX_RUNS = 1_000_000
_TOP = ("name", "description", "base", "controller", "set", "grid", "random", "plot", "chunk")


@dataclass(frozen=True)
class Sweep:
    """A parsed sweep file. ``axes`` are the swept keys, one column each in the results.

    ``grid``: every combination of its values; a key ``"a,b"`` takes pairs, zipped.
    ``random``: ``samples`` draws (numpy, ``seed``) uniform in ``[low, high]`` per key.
    """

    name: str
    description: str
    source: str
    base: str
    controller: str | None
    fixed: tuple[str, ...]
    axes: tuple[str, ...]
    points: tuple[tuple[Any, ...], ...]
    plot: tuple[str, str] | None
    chunk: int
    text: str
    zipped: tuple[tuple[str, ...], ...] = ()  # keys that move together ("a,b" in [grid])
    grid_points: bool = True  # False for [random] samples

    def overrides(self, point: Sequence[Any]) -> list[str]:
        return [*self.fixed, *(f"{k}={_toml(v)}" for k, v in zip(self.axes, point, strict=True))]


def _toml(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(v)


def known_sweeps(directory: Path = SWEEP_DIR) -> dict[str, Path]:
    return scenario_mod.known_scenarios(directory)


def load(ref: str | Path) -> Sweep:
    """Parse a sweep file (a name from ``scenarios/sweeps/`` or a path)."""
    path = ref if isinstance(ref, Path) else scenario_mod.resolve_path(ref, SWEEP_DIR, "sweep")
    source = str(path)
    text, raw = scenario_mod.read_toml(path)
    for key in raw:
        if key not in _TOP:
            raise ScenarioError(source, key, f"unknown key (known: {', '.join(_TOP)})")
    base = raw.get("base")
    if not isinstance(base, str):
        raise ScenarioError(source, "base", "required: a scenario name or a .toml path")
    if base.endswith(".toml") and not Path(base).is_absolute():
        base = str((path.parent / base).resolve())
    fixed = raw.get("set", [])
    if not isinstance(fixed, list) or not all(isinstance(s, str) for s in fixed):
        raise ScenarioError(source, "set", "must be a list of 'KEY=VALUE' strings")
    grid, rand = raw.get("grid"), raw.get("random")
    if grid is None and rand is None:
        raise ScenarioError(source, "grid", "a sweep needs a [grid] or a [random] table")
    if grid is not None and rand is not None:
        raise ScenarioError(source, "random", "use [grid] or [random], not both")
    axes: list[str] = []
    zipped: list[tuple[str, ...]] = []
    points: list[tuple[Any, ...]]
    if grid is not None:
        if not isinstance(grid, dict) or not grid:
            raise ScenarioError(source, "grid", "must be a non-empty table of KEY = [values]")
        factors = []
        for key, values in grid.items():
            if not isinstance(values, list) or not values:
                raise ScenarioError(source, f"grid.{key}", "must be a non-empty list of values")
            names = [k.strip() for k in key.split(",")]
            if len(names) > 1 and not all(
                isinstance(v, list) and len(v) == len(names) for v in values
            ):
                raise ScenarioError(
                    source, f"grid.{key}", f"each value must be a list of {len(names)}"
                )
            axes += names
            if len(names) > 1:
                zipped.append(tuple(names))
            factors.append([tuple(v) if len(names) > 1 else (v,) for v in values])
        count = math.prod(len(f) for f in factors)
        if count > MAX_RUNS:  # refused before the product is built in memory
            raise ScenarioError(
                source, "grid", f"must make <= {MAX_RUNS:,} runs, got {count:,} combinations"
            )
        points = [tuple(itertools.chain(*combo)) for combo in itertools.product(*factors)]
    else:
        if not isinstance(rand, dict):
            raise ScenarioError(source, "random", "must be a table")
        samples, seed = rand.get("samples"), rand.get("seed", 0)
        if not isinstance(samples, int) or isinstance(samples, bool) or samples < 1:
            raise ScenarioError(
                source, "random.samples", f"must be an integer >= 1, got {samples!r}"
            )
        if samples > MAX_RUNS:
            raise ScenarioError(
                source, "random.samples", f"must be <= {MAX_RUNS:,} runs, got {samples!r}"
            )
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise ScenarioError(source, "random.seed", f"must be an integer >= 0, got {seed!r}")
        bounds = {k: v for k, v in rand.items() if k not in ("samples", "seed")}
        if not bounds:
            raise ScenarioError(source, "random", "name at least one KEY = [low, high]")
        rng = np.random.default_rng(seed)
        cols = []
        for key, b in bounds.items():
            if not (
                isinstance(b, list)
                and len(b) == 2
                and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in b)
                and b[0] <= b[1]
            ):
                raise ScenarioError(source, f"random.{key}", "must be [low, high] with low <= high")
            if not math.isfinite(float(b[1]) - float(b[0])):  # numpy cannot draw from it
                raise ScenarioError(
                    source, f"random.{key}", f"must be finite with a finite width, got {b!r}"
                )
            axes.append(key)
            cols.append(rng.uniform(b[0], b[1], samples).round(12).tolist())
        points = list(zip(*cols, strict=True))
    plot = raw.get("plot")
    plot_axes = None
    if plot is not None:
        if not isinstance(plot, dict) or set(plot) - {"x", "y"} or not {"x", "y"} <= set(plot):
            raise ScenarioError(source, "plot", "must be a table with x and y (swept keys)")
        for k in ("x", "y"):
            if plot[k] not in axes:
                raise ScenarioError(source, f"plot.{k}", f"{plot[k]!r} is not a swept key")
        plot_axes = (plot["x"], plot["y"])
    chunk = raw.get("chunk", 64)
    if not isinstance(chunk, int) or chunk < 1:
        raise ScenarioError(source, "chunk", "must be an integer >= 1 (runs stepped together)")
    controller = raw.get("controller")
    if controller is not None and not isinstance(controller, str):
        raise ScenarioError(source, "controller", "must be 'ppc' or 'lqr'")
    # The name is the results file's (runs/NAME.parquet): no '/' or '..' out of runs/.
    name = scenario_mod.check_name(raw.get("name", path.stem), source)
    return Sweep(
        name=name,
        description=str(raw.get("description", "")),
        source=source,
        base=base,
        controller=controller,
        fixed=tuple(fixed),
        axes=tuple(axes),
        points=tuple(points),
        plot=plot_axes,
        chunk=chunk,
        text=text,
        zipped=tuple(zipped),
        grid_points=grid is not None,
    )


def iter_scenarios(sweep: Sweep) -> Iterator[Scenario]:
    """Every run's scenario, in order, validated like a file (a bad key names the sweep and
    the key); made one at a time, so a sweep of any size holds one chunk of them."""
    try:  # the base and the fixed overrides alone first: their errors are not a point's
        base = scenario_mod.load(sweep.base, list(sweep.fixed), controller=sweep.controller)
    except ScenarioError as exc:
        key = "set" if exc.source == "--set" else "base"
        raise ScenarioError(sweep.source, key, f"{exc.source}: {exc.key}: {exc.rule}") from None
    path = scenario_mod.resolve_path(sweep.base)
    text, raw = scenario_mod.read_toml(path)  # read once, shared by the runs
    del base
    for point in sweep.points:
        try:
            yield scenario_mod.load_over(
                raw,
                str(path),
                text,
                sweep.overrides(point),
                controller=sweep.controller,
            )
        except ScenarioError as exc:
            where = ", ".join(f"{k}={v!r}" for k, v in zip(sweep.axes, point, strict=True))
            source = sweep.source if exc.source == "--set" else exc.source
            raise ScenarioError(source, exc.key, f"{exc.rule} (at {where})") from None


def scenarios(sweep: Sweep) -> list[Scenario]:
    """:func:`iter_scenarios` as a list."""
    return list(iter_scenarios(sweep))


def run_ids(sweep: Sweep) -> list[str]:
    """Every run's :func:`run_id`, in order: validates every run, keeps none of them."""
    return [run_id(sc) for sc in iter_scenarios(sweep)]


# Scenarios of a sweep this small are kept from its validation for its runs (about 5 KB
# each: 20 MB at most) rather than made a second time; a longer sweep makes them again
# chunk by chunk, holding a few chunks of them.
KEEP_MADE = 4096


def validated(
    sweep: Sweep, keep: int = KEEP_MADE, head_start: Callable[[Scenario], bool] | None = None
) -> tuple[list[str], dict[int, Scenario]]:
    """:func:`run_ids`, and the scenarios made on the way (index → scenario) when the sweep
    has at most ``keep`` runs (else none): :func:`run_sweep` runs those as they are.
    ``head_start`` (:func:`head_start`'s) is given each scenario as soon as it is made, and
    says whether it started its run (then the scenario is kept, whatever the size)."""
    ids, made = [], {}
    small = len(sweep.points) <= keep
    for i, sc in enumerate(iter_scenarios(sweep)):
        ids.append(run_id(sc))
        if (head_start is not None and head_start(sc)) or small:
            made[i] = sc  # (a run started: its chunk must be given this very scenario)
    return ids, made


def head_start(
    runner: Runner, sweep: Sweep, output: Path, workers: int
) -> Callable[[Scenario], bool] | None:
    """What :func:`validated` gives each run to start it while the rest are validated: the
    runner's ``head_start`` (:class:`LocalRunner`'s), for the runs of the chunks it holds at
    once; None for a runner without one, or when ``output`` is there already (a resumed
    sweep knows which runs to skip only once every id is known). Nothing is written before
    every run is valid: a bad run stops the sweep, and :func:`close_runner` the runs started."""
    start = getattr(runner, "head_start", None)
    if start is None or os.path.lexists(output) or results.part_paths(output):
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


def run_id(sc: Scenario) -> str:
    """A stable name for a run: the hash of its physics, controller and expectations (not of
    its name, file or description), so a resumed sweep recognises it from any checkout."""
    from segway_mj.mcap_log import _json

    d = sc.resolved()
    for key in ("name", "description", "tags", "source"):
        d.pop(key, None)
    return hashlib.sha256(_json(d).encode()).hexdigest()[:16]


# ---------------------------------------------------------------- running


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
                processes = ProcessPoolExecutor(self.workers, mp_context=mp.get_context(method))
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


# ---------------------------------------------------------------- results


def _meta(sweep: Sweep, complete: bool) -> dict[bytes, bytes]:
    return {
        b"segway_mj.studies.sweep": sweep.text.encode(),
        b"segway_mj.sweep_source": sweep.source.encode(),
        b"segway_mj.complete": b"true" if complete else b"false",
        b"segway_mj.runs": str(len(sweep.points)).encode(),
    }


def _table(sweep: Sweep, rows: list[dict[str, Any]], complete: bool) -> Any:
    import pyarrow as pa

    table = pa.Table.from_pylist(rows) if rows else pa.table({})
    meta = {**(table.schema.metadata or {}), **_meta(sweep, complete)}
    return table.replace_schema_metadata(meta)


parts_dir = results.parts_dir


def stored_tables(output: Path) -> list[Any]:
    """The results file's table (if any) and every finished part's, unmerged."""
    return results.stored_tables(output)


def merge_results(
    output: Path,
    sweep: Sweep,
    order: Mapping[str, int],
    *,
    expects: Mapping[str, Expect] | None = None,
    stream: bool = True,
) -> int:
    """Write ``output`` from its previous rows and the finished parts, in the sweep's run
    order (``order``: run id → index), replaced atomically; then remove the parts. With
    ``expects`` (run id → its ``[expect]``), the ``[expect]`` columns are recomputed.
    Returns the number of rows.

    The pieces of a sweep (its chunks, the rows of a previous run) are each in run order and
    do not interleave: they are written one after another, holding one piece at a time
    (``stream``); anything else (an extended grid, recomputed columns) is merged in memory.
    """
    import pyarrow as pa

    if stream and expects is None:
        n = results.merge_in_order(
            output, "run_id", order, lambda rows: _meta(sweep, complete=rows == len(order))
        )
        if n is not None:
            return n

    tables = [t.replace_schema_metadata(None) for t in stored_tables(output) if t.num_rows]
    if tables:
        table = pa.concat_tables(tables, promote_options="permissive")
        if expects is not None:
            rows = [{**r, **expect_columns(r, expects[r["run_id"]])} for r in table.to_pylist()]
            table = pa.Table.from_pylist(rows)
        ids = table.column("run_id").to_pylist()
        table = table.take(sorted(range(len(ids)), key=lambda i: order.get(ids[i], len(order))))
    else:
        table = pa.table({})
    results.replace(output, table, _meta(sweep, complete=table.num_rows == len(order)))
    return int(table.num_rows)


def write_results(path: Path, sweep: Sweep, rows: list[dict[str, Any]], complete: bool) -> None:
    """Parquet, replaced atomically: a reader never sees a half-written file."""
    import pyarrow.parquet as pq

    with atomic_output(path) as tmp:
        pq.write_table(_table(sweep, rows, complete), tmp)


def read_results(path: Path) -> tuple[list[dict[str, Any]], dict[str, str]]:
    table, meta = results.read(path)
    return table.to_pylist(), meta


def row(
    sweep: Sweep, point: Sequence[Any], sc: Scenario, s: RunSummary, rid: str | None = None
) -> dict[str, Any]:
    """A results row: the run's id (``rid`` if known), its swept values, its summary and its
    ``[expect]`` verdict."""
    out: dict[str, Any] = {"run_id": rid or run_id(sc)}
    out.update({k: v for k, v in zip(sweep.axes, point, strict=True)})
    out.update(_summary_fields(s))
    out.update(metric_columns(out, sc))
    out.update(expect_columns(out, sc.expect))
    return out


_SUMMARY_FIELDS = tuple(f.name for f in fields(RunSummary))


def _summary_fields(s: RunSummary) -> dict[str, Any]:
    """``asdict(s)`` (the same dict) without its generic walk: every run makes one."""
    out = {k: getattr(s, k) for k in _SUMMARY_FIELDS}
    out["metrics"] = dict(s.metrics)  # floats: the copy asdict makes
    return out


def metric_columns(r: dict[str, Any], sc: Scenario) -> dict[str, float]:
    """The league's metrics a row carries as columns (NaN: not measured): those the compiled
    loop accumulated (a summary's ``metrics``, when it carries them) and ``final_distance``."""
    from segway_mj.native.workspace import NATIVE_METRICS

    native = r.pop("metrics", None) or {}
    out = {k: float(native.get(k, math.nan)) for k in NATIVE_METRICS}
    out["final_distance"] = abs(r["final_x"] - sc.initial.x)
    return out


def expect_failures(s: RunSummary | Mapping[str, Any], expect: Expect) -> list[str]:
    """What a run misses of its scenario's ``[expect]``, worded as `evaluate.judge` words it
    (empty: it passes). ``s`` is a run's summary, or a results row holding its fields.

    The same rules as ``judge``, applied to what a sweep keeps of a run: a stopped run fails
    (and its bounds are not judged: they need a whole run), leaving ρ1 fails when
    ``inside_rho1``, then every bound that is set. The settle time was measured against
    ``expect.settle_band`` by the run itself.
    """
    r = asdict(s) if isinstance(s, RunSummary) else s
    failures: list[str] = []
    stopped = bool(r["diverged"]) or r["status"] != "completed"
    if stopped:
        failures.append(f"{r['reason'] or r['status']} at t = {r['failure_time']:.3f} s")
    if expect.inside_rho1 and not r["envelope_kept"]:
        failures.append(
            f"left the rho1 envelope at t = {r['first_violation']:.3f} s "
            f"(max |theta|/rho1 = {r['max_theta_over_rho1']:.3g})"
        )
    if stopped:
        return failures
    deg = math.degrees
    if expect.max_abs_theta is not None and not r["max_abs_theta"] <= expect.max_abs_theta:
        failures.append(
            f"max |theta| {deg(r['max_abs_theta']):.2f} deg > {deg(expect.max_abs_theta):.2f} deg"
        )
    final_theta = abs(r["final_theta"])
    if expect.max_final_abs_theta is not None and not final_theta <= expect.max_final_abs_theta:
        failures.append(
            f"final |theta| {deg(final_theta):.3f} deg > {deg(expect.max_final_abs_theta):.3f} deg"
        )
    if expect.max_peak_abs_tau is not None and not r["peak_abs_tau"] <= expect.max_peak_abs_tau:
        failures.append(
            f"peak |tau| {r['peak_abs_tau']:.1f} N·m > {expect.max_peak_abs_tau:.1f} N·m"
        )
    if expect.max_settle_time is not None and not r["settle_time"] <= expect.max_settle_time:
        failures.append(
            f"settle time {r['settle_time']:.3f} s > {expect.max_settle_time:.3f} s "
            f"(band {deg(expect.settle_band):.2f} deg)"
        )
    if expect.max_final_abs_v is not None and not abs(r["final_v"]) <= expect.max_final_abs_v:
        failures.append(f"final |v| {abs(r['final_v']):.3f} m/s > {expect.max_final_abs_v:.3f} m/s")
    failures += metric_failures(r, expect)
    return failures


def expect_columns(r: Mapping[str, Any], expect: Expect) -> dict[str, Any]:
    """The columns a results row gets from its scenario's ``[expect]``: ``passes_expect``,
    ``expect_failures`` (the reasons, ``"; "``-joined) and the ``settle_band`` (rad) its
    ``settle_time`` was measured against."""
    failures = expect_failures(r, expect)
    return {
        "settle_band": expect.settle_band,
        "passes_expect": not failures,
        "expect_failures": "; ".join(failures),
    }


_FAILURE_KIND = re.compile(r"(.*?)(?: at t = | [-\d(]|$)")


def failure_kinds(r: Mapping[str, Any]) -> list[str]:
    """The names of the bounds a row failed ("settle time", "final |v|", "fell"...)."""
    reasons = r.get("expect_failures") or ""
    return [_FAILURE_KIND.match(f).group(1) for f in reasons.split("; ") if f]  # type: ignore[union-attr]


def resume_state(sweep: Sweep, output: Path, ids: Sequence[str]) -> tuple[set[str], str | None]:
    """The run ids ``output`` (and a stopped sweep's parts) already hold, and a note when
    the sweep file changed since.

    A results file whose rows this sweep would not all keep (its ``set``, grid or base edited
    under the same name) is refused rather than cut down: a night's runs are never dropped
    because of an edit. Rows of runs that are still in the sweep (an extended grid, an edited
    description) are kept and their ``[expect]`` columns recomputed.
    """
    import pyarrow.parquet as pq

    if output.exists() or os.path.lexists(output):
        check_output(output, "-o")  # a directory, a device or a FIFO is never a results file
    old_text = ""
    if output.is_file():
        try:
            meta = pq.read_schema(output).metadata or {}
        except Exception as exc:
            raise ScenarioError(str(output), "file", f"not a results file ({exc})") from None
        old_text = meta.get(b"segway_mj.studies.sweep", b"").decode()
    # Only the ids are read: resuming a long sweep does not load its results.
    tables = results.stored_tables(output, columns=["run_id"])
    stored = [t.column("run_id").to_pylist() for t in tables]
    previous = [rid for column in stored for rid in column]
    if not previous:
        return set(), None
    other = _sweep_name(old_text)
    if other not in (None, sweep.name):
        raise ScenarioError(
            str(output),
            "output",
            f"holds the results of sweep {other!r}, not {sweep.name!r}: choose another -o",
        )
    wanted = set(ids)
    stale = [rid for rid in previous if rid not in wanted]
    changed = _changes(old_text, sweep.text) if old_text else "unknown"
    if stale:
        raise ScenarioError(
            str(output),
            "output",
            f"holds {len(stale)} of {len(previous)} runs that this version of sweep "
            f"{sweep.name!r} does not have ({changed}); resuming would drop them: "
            "use another -o, or delete the file to start over",
        )
    note = None
    if old_text and old_text != sweep.text:
        note = (
            f"{output}: the sweep file changed since it was written ({changed}); "
            f"its {len(previous)} runs are still in the sweep and are kept"
        )
    return set(previous), note


def _changes(old_text: str, new_text: str) -> str:
    """What differs between two versions of a sweep file, key by key, in a few words."""
    try:
        old, new = tomllib.loads(old_text), tomllib.loads(new_text)
    except tomllib.TOMLDecodeError:
        return "its file is not readable"

    def short(v: Any) -> str:
        text = json.dumps(v, ensure_ascii=False)
        return text if len(text) <= 60 else text[:57] + "..."

    keys = [k for k in _TOP if old.get(k) != new.get(k)]
    if not keys:
        return "the runs' scenarios changed: the base scenario file or the package"
    return "; ".join(f"{k} was {short(old.get(k))}, now {short(new.get(k))}" for k in keys)


def run_sweep(
    sweep: Sweep,
    output: Path,
    runner: Runner,
    *,
    progress: bool = True,
    workers: int = 1,
    ids: Sequence[str] | None = None,
    made: dict[int, Scenario] | None = None,
    rows: bool = True,
) -> dict[str, Any]:
    """Run what ``output`` does not hold yet; returns counts and the results' rows.

    Each finished chunk is written at once (a part file beside ``output``); the parts are
    merged into ``output`` when the sweep ends, is stopped (Ctrl-C, SIGTERM) or fails, or,
    after a SIGKILL, when the same command runs again and resumes. Scenarios are made chunk
    by chunk, so a sweep of any size holds a few chunks of them and of their summaries.
    ``ids`` and ``made``: what :func:`validated` gave (each run's id; scenarios already made,
    taken from ``made`` as they run). ``rows=False`` returns no rows (``"rows"`` is empty):
    read them from ``output`` (:func:`summary_of_file` streams them).
    """
    from segway_mj.progress import Progress

    try:  # nothing is written until every run is valid; a bad one stops the head start
        if ids is None:
            ids, made = validated(sweep, head_start=head_start(runner, sweep, output, workers))
        ids = list(ids)
        done, note = resume_state(sweep, output, ids)
        maker = _Maker(sweep, made)
    except BaseException:
        close_runner(runner)
        raise
    order = {rid: i for i, rid in enumerate(ids)}
    recompute = note is not None
    todo = [i for i, rid in enumerate(ids) if rid not in done]
    first = (made or {}).get(todo[0]) if todo else None  # looked at, not taken
    steps = (first or maker.make(todo[0])).steps if todo else 0
    size = chunk_size(sweep, len(todo), workers, steps)  # ``workers``: chunks run at once
    in_flight: dict[int, tuple[list[int], list[Scenario]]] = {}

    def chunks() -> Chunks:
        for ci, start in enumerate(range(0, len(todo), size)):
            idx = todo[start : start + size]
            scs = [maker.make(i) for i in idx]
            in_flight[ci] = (idx, scs)
            yield ci, scs

    finished = len(ids) - len(todo)
    total_chunks = -(-len(todo) // size) if todo else 0
    bar = Progress(len(ids), enabled=progress, done=finished)

    def progressed(runs_in_chunk: float) -> None:  # the chunk in progress, in runs
        bar.show(finished + runs_in_chunk)

    interrupted = False
    written = 0
    try:
        for ci, summaries in runner(chunks(), progressed):
            idx, scs = in_flight.pop(ci)
            part = [
                row(sweep, sweep.points[i], sc, s, ids[i])
                for i, sc, s in zip(idx, scs, summaries, strict=True)
            ]
            # With the file's metadata: a sweep of one chunk is merged by a rename.
            results.write_part(output, part, meta=_meta(sweep, len(part) == len(order)))
            finished += len(summaries)
            written += 1
            bar.show(finished, f"{written} of {total_chunks} chunks written")
    except KeyboardInterrupt:
        interrupted = True
    finally:  # every exit path merges what finished into the results file
        close_runner(runner)  # (the runner's own end did, unless it never started)
        expects = {run_id(sc): sc.expect for sc in iter_scenarios(sweep)} if recompute else None
        n_rows = merge_results(output, sweep, order, expects=expects)
    return {
        "runs": len(ids),
        "done": n_rows,
        "skipped": len(ids) - len(todo),
        "interrupted": interrupted,
        "rows": read_results(output)[0] if rows else [],
    }


class _Maker:
    """Makes the scenario of any run of a sweep (the base file read once)."""

    def __init__(self, sweep: Sweep, made: dict[int, Scenario] | None = None) -> None:
        self.sweep = sweep
        self.made = made if made is not None else {}
        self.path = scenario_mod.resolve_path(sweep.base)
        self.text, self.raw = scenario_mod.read_toml(self.path)

    def make(self, i: int) -> Scenario:
        if i in self.made:
            return self.made.pop(i)  # released as it runs
        sw = self.sweep
        return scenario_mod.load_over(
            self.raw,
            str(self.path),
            self.text,
            sw.overrides(sw.points[i]),
            controller=sw.controller,
        )


def _sweep_name(text: str) -> str | None:
    try:
        name = tomllib.loads(text).get("name")
    except tomllib.TOMLDecodeError:
        return None
    return name if isinstance(name, str) else None


def outcome(r: Mapping[str, Any]) -> str:
    """One of balanced, diverged (the run was stopped), left rho1, did not settle."""
    if r["diverged"]:
        return "diverged"
    if not r["envelope_kept"]:
        return "left rho1"
    return "balanced" if math.isfinite(r["settle_time"]) else "did not settle"


def success(r: Mapping[str, Any]) -> bool:
    return outcome(r) == "balanced"


def passes(r: Mapping[str, Any]) -> bool:
    """The run meets its scenario's ``[expect]`` (rows of an old file without the column:
    unknown, counted as not)."""
    return bool(r.get("passes_expect", False))


# The outcome map's classes, best first: (label, colour).
MAP_CLASSES = (
    ("balanced, meets [expect]", "#1e8449"),
    ("balanced, misses [expect]", "#b8e186"),
    ("left ρ1 / did not settle", "#f39c12"),
    ("diverged or fell", "#c0392b"),
)


def map_class(r: Mapping[str, Any]) -> int:
    """The index in ``MAP_CLASSES`` of a run."""
    kind = outcome(r)
    if kind == "balanced":
        return 0 if passes(r) else 1
    return 3 if kind == "diverged" else 2


def summary_text(sweep: Sweep, rows: Iterable[Mapping[str, Any]]) -> str:
    """The table printed after a sweep: outcome counts, ``[expect]`` counts, the extremes.

    One pass over ``rows`` (a list, or :func:`segway_mj.studies.results.iter_rows` of the
    results file), holding only the counts and the few rows it names."""
    n = good = misses = n_ok = n_div = n_left = 0
    kinds: dict[str, int] = {}
    fast = slow = peak = None
    div: list[Mapping[str, Any]] = []
    for r in rows:
        n += 1
        kind = outcome(r)
        good += passes(r)
        for k in dict.fromkeys(failure_kinds(r)):
            kinds[k] = kinds.get(k, 0) + 1
        if kind == "balanced":
            n_ok += 1
            misses += not passes(r)
            # Strict comparisons: the first of equal runs is named, as min() and max() do.
            if fast is None or r["settle_time"] < fast["settle_time"]:
                fast = r
            if slow is None or r["settle_time"] > slow["settle_time"]:
                slow = r
            if peak is None or r["peak_abs_tau"] > peak["peak_abs_tau"]:
                peak = r
        elif kind == "diverged":
            n_div += 1
            if len(div) < 5:
                div.append(r)
        elif kind == "left rho1":
            n_left += 1
    lines = [
        f"{sweep.name}: {n} runs — {n_ok} balanced inside rho1, {n_div} stopped "
        f"(diverged or fell), {n_left} left the envelope, "
        f"{n - n_ok - n_div - n_left} did not settle"
    ]
    lines.append(
        f"  [expect] of {_base_name(sweep.base)}: {good} of {n} runs meet it, "
        f"{n - good} miss it ({misses} of them balanced)"
    )
    if kinds:
        common = sorted(kinds.items(), key=lambda kv: (-kv[1], kv[0]))
        lines.append("  missed: " + ", ".join(f"{k} in {c}" for k, c in common))

    def where(r: Mapping[str, Any]) -> str:
        return ", ".join(
            f"{k}={r[k]:g}" if isinstance(r[k], float) else f"{k}={r[k]}" for k in sweep.axes
        )

    if fast is not None and slow is not None and peak is not None:
        lines.append(f"  fastest settle {fast['settle_time']:.2f} s at {where(fast)}")
        lines.append(f"  slowest settle {slow['settle_time']:.2f} s at {where(slow)}")
        lines.append(f"  largest peak |tau| {peak['peak_abs_tau']:.0f} N·m at {where(peak)}")
    for r in div:
        lines.append(f"  diverged ({r['reason']} at {r['failure_time']:.2f} s) at {where(r)}")
    if n_div > 5:
        lines.append(f"  ... and {n_div - 5} more diverged")
    return "\n".join(lines)


def _base_name(base: str) -> str:
    return Path(base).stem if base.endswith(".toml") else base


def _settle_label(rows: list[dict[str, Any]]) -> str:
    """The settle-time colorbar's label, with the band the runs were measured against."""
    bands = {round(math.degrees(r["settle_band"]), 9) for r in rows if "settle_band" in r}
    if len(bands) == 1:
        return f"settle time to |θ| < {bands.pop():g}° [s]"
    return "settle time into each run's settle band [s]"


def plot(
    sweep: Sweep,
    rows: Iterable[Mapping[str, Any]],
    path: Path,
    axes: tuple[str, str] | None = None,
) -> None:
    """Outcome and settle-time maps over two swept keys (one row per value of any other
    swept key), saved to ``path`` in the format its suffix names (default PNG)."""
    _save(draw_map(sweep, rows, axes), sweep, path)


# What the map reads of a run, besides its swept values.
_MAP_FIELDS = ("diverged", "envelope_kept", "settle_time", "passes_expect", "settle_band")


def _map_rows(sweep: Sweep, rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The few fields of every run that the map draws (a results file is read once, a batch
    of whole rows at a time)."""
    keep = (*sweep.axes, *_MAP_FIELDS)
    return [{k: r[k] for k in keep if k in r} for r in rows]


def draw_map(
    sweep: Sweep, rows: Iterable[Mapping[str, Any]], axes: tuple[str, str] | None = None
) -> Any:
    """The figure of ``plot``: heatmaps for a grid, scatter plots for random samples."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    xk, yk = axes or sweep.plot or (sweep.axes + sweep.axes)[:2]
    if xk == yk:
        raise ScenarioError(sweep.source, "plot", "needs two different swept keys")
    shown = {xk, yk}
    for group in sweep.zipped:  # a key that moves with an axis is that axis
        if shown & set(group):
            shown |= set(group)
    others = [k for k in sweep.axes if k not in shown]
    cells = _map_rows(sweep, rows)
    if not sweep.grid_points:
        return _scatter(sweep, cells, xk, yk)
    facets = sorted({tuple(r[k] for k in others) for r in cells}, key=str) or [()]
    xs = sorted({r[xk] for r in cells}, key=_sort)
    ys = sorted({r[yk] for r in cells}, key=_sort)
    settled = [r["settle_time"] for r in cells if success(r)]
    vmin, vmax = (min(settled), max(settled)) if settled else (0.0, 1.0)
    fig, grid = plt.subplots(
        len(facets), 2, figsize=(11, 3.8 * len(facets) + 0.6), squeeze=False, layout="constrained"
    )
    cmap = ListedColormap([c for _, c in MAP_CLASSES])
    for (ax_ok, ax_settle), facet in zip(grid, facets, strict=True):
        outcome_map = np.full((len(ys), len(xs)), np.nan)
        settle = np.full((len(ys), len(xs)), np.nan)
        for r in cells:
            if tuple(r[k] for k in others) != facet:
                continue
            i, j = ys.index(r[yk]), xs.index(r[xk])
            outcome_map[i, j] = map_class(r)
            if success(r):
                settle[i, j] = r["settle_time"]
        ax_ok.imshow(
            outcome_map,
            origin="lower",
            cmap=cmap,
            vmin=-0.5,
            vmax=len(MAP_CLASSES) - 0.5,
            aspect="auto",
            interpolation="nearest",
        )
        im = ax_settle.imshow(
            settle, origin="lower", cmap="viridis", aspect="auto", vmin=vmin, vmax=vmax
        )  # one scale across facets: comparable
        if np.isfinite(settle).any():
            fig.colorbar(im, ax=ax_settle, label=_settle_label(cells))
        label = ", ".join(f"{k} = {v}" for k, v in zip(others, facet, strict=True))
        ax_ok.set_title("outcome" + (f" — {label}" if label else ""), fontsize=9)
        ax_settle.set_title(
            "settle time, balanced runs" + (f" — {label}" if label else ""), fontsize=9
        )
        for ax in (ax_ok, ax_settle):
            ax.set_xticks(range(len(xs)), [_fmt(v) for v in xs], rotation=45, fontsize=8)
            ax.set_yticks(range(len(ys)), [_fmt(v) for v in ys], fontsize=8)
            ax.set_xlabel(_axis_label(xk))
            ax.set_ylabel(_axis_label(yk))
    _legend(fig, cells)
    return fig


def _legend(fig: Any, rows: list[dict[str, Any]]) -> None:
    """One legend for the outcome classes, with how many runs each holds."""
    from matplotlib.patches import Patch

    counts = [0] * len(MAP_CLASSES)
    for r in rows:
        counts[map_class(r)] += 1
    handles = [
        Patch(facecolor=color, edgecolor="0.3", label=f"{label} ({n})")
        for (label, color), n in zip(MAP_CLASSES, counts, strict=True)
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8)


def plot_path(text: str, name: str) -> Path:
    """Where ``--plot TEXT`` draws: the file it names, or ``NAME.png`` in a folder it names;
    its suffix must be a format matplotlib writes here. Checked before any run."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.backend_bases import FigureCanvasBase

    path = Path(text)
    if text.endswith(("/", os.sep)) or path.is_dir():
        path = path / f"{name}.png"
    check_output(path, "--plot")
    formats = sorted(FigureCanvasBase.get_supported_filetypes())
    fmt = path.suffix[1:].lower()
    if fmt not in formats:
        got = f"'.{fmt}' is not one matplotlib writes" if fmt else "this path has none"
        raise ScenarioError(
            "--plot",
            str(path),
            f"the suffix names the image format ({got}): use one of {', '.join(formats)}",
        )
    fig = plt.figure(figsize=(1, 1))
    try:  # a format whose writer is missing here fails now, not after the sweep
        fig.savefig(io.BytesIO(), format=fmt)
    except Exception as exc:
        raise ScenarioError("--plot", str(path), f"cannot write {fmt} here ({exc})") from None
    finally:
        plt.close(fig)
    return path


def _save(fig: Any, sweep: Sweep, path: Path) -> None:
    """Write the figure under ``path`` at once: a reader never finds half an image there."""
    import matplotlib.pyplot as plt

    fig.suptitle(f"{sweep.name}: {sweep.description}", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    try:
        fig.savefig(tmp, dpi=120, format=path.suffix[1:].lower() or "png")
        tmp.replace(path)
    finally:
        plt.close(fig)
        tmp.unlink(missing_ok=True)


def _scatter(sweep: Sweep, rows: list[dict[str, Any]], xk: str, yk: str) -> Any:
    """Random samples: one point each, coloured by outcome and by settle time."""
    import matplotlib.pyplot as plt

    fig, (ax_ok, ax_settle) = plt.subplots(1, 2, figsize=(11, 4.6), layout="constrained")
    for k, (_, color) in enumerate(MAP_CLASSES):
        pts = [r for r in rows if map_class(r) == k]
        if pts:
            ax_ok.scatter([r[xk] for r in pts], [r[yk] for r in pts], c=color, s=40)
    ok = [r for r in rows if success(r)]
    if ok:
        sc = ax_settle.scatter(
            [r[xk] for r in ok],
            [r[yk] for r in ok],
            c=[r["settle_time"] for r in ok],
            cmap="viridis",
            s=40,
        )
        fig.colorbar(sc, ax=ax_settle, label=_settle_label(rows))
    ax_ok.set_title("outcome", fontsize=9)
    ax_settle.set_title("settle time, balanced runs", fontsize=9)
    for ax in (ax_ok, ax_settle):
        ax.set_xlabel(_axis_label(xk))
        ax.set_ylabel(_axis_label(yk))
    _legend(fig, rows)
    return fig


def _sort(v: Any) -> Any:
    return (0, v) if isinstance(v, (int, float)) else (1, str(v))


def _fmt(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


_UNITS = {"m": "kg", "M": "kg", "l": "m", "r": "m", "Iw": "kg·m²", "Ib": "kg·m²", "tau_max": "N·m"}


def _axis_label(key: str) -> str:
    last = key.split(".")[-1]
    for suffix, unit in (
        ("_deg_s", "deg/s"),
        ("_m_s", "m/s"),
        ("_deg", "deg"),
        ("_s", "s"),
        ("_nm", "N·m"),
        ("_n", "N"),
        ("_m", "m"),
    ):
        if last.endswith(suffix):
            return f"{key} [{unit}]"
    if key.startswith("plant.") and last in _UNITS:
        return f"{key} [{_UNITS[last]}]"
    return key
