"""Robustness sweeps: a base scenario over a grid or seeded samples of any scenario keys."""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import multiprocessing as mp
import os
import tomllib
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from segway_mj import scenario as scenario_mod
from segway_mj.batch import RunSummary, simulate_batch
from segway_mj.scenario import Scenario, ScenarioError

SWEEP_DIR = scenario_mod.SCENARIO_DIR / "sweeps"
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
        points = [tuple(itertools.chain(*combo)) for combo in itertools.product(*factors)]
    else:
        if not isinstance(rand, dict):
            raise ScenarioError(source, "random", "must be a table")
        samples, seed = rand.get("samples"), rand.get("seed", 0)
        if not isinstance(samples, int) or isinstance(samples, bool) or samples < 1:
            raise ScenarioError(
                source, "random.samples", f"must be an integer >= 1, got {samples!r}"
            )
        if not isinstance(seed, int):
            raise ScenarioError(source, "random.seed", "must be an integer")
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


def scenarios(sweep: Sweep) -> list[Scenario]:
    """Every run's scenario, validated like a file (a bad key names the sweep and the key)."""
    try:  # the base and the fixed overrides alone first: their errors are not a point's
        base = scenario_mod.load(sweep.base, list(sweep.fixed), controller=sweep.controller)
    except ScenarioError as exc:
        key = "set" if exc.source == "--set" else "base"
        raise ScenarioError(sweep.source, key, f"{exc.source}: {exc.key}: {exc.rule}") from None
    out = []
    for point in sweep.points:
        try:
            out.append(
                scenario_mod.load(sweep.base, sweep.overrides(point), controller=sweep.controller)
            )
        except ScenarioError as exc:
            where = ", ".join(f"{k}={v!r}" for k, v in zip(sweep.axes, point, strict=True))
            source = sweep.source if exc.source == "--set" else exc.source
            raise ScenarioError(source, exc.key, f"{exc.rule} (at {where})") from None
    for sc in (base, *out):
        if sc.controller.type not in ("ppc", "lqr"):
            raise ScenarioError(
                sweep.source,
                "controller.type",
                f"a sweep runs ppc or lqr, not {sc.controller.type!r} (run a module:Class "
                "controller with segway-mj run or check)",
            )
    return out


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
Runner = Callable[[list[list[Scenario]], Progressed], Iterator[tuple[int, list[RunSummary]]]]


def local_runner(workers: int = 0) -> Runner:
    """Chunks on this machine: ``workers`` processes (0: one per core), each stepping its
    chunk as one batch; 1 runs them here, one chunk after another (the sequential sweep).

    A process per core beats one batch on a thread per core here: the law's numpy work
    between steps is serial in a process, so two processes keep both cores busy.
    """
    workers = workers or os.cpu_count() or 1

    def run(
        chunks: list[list[Scenario]], progressed: Progressed
    ) -> Iterator[tuple[int, list[RunSummary]]]:
        if workers == 1:
            for i, chunk in enumerate(chunks):

                def part(f: float, n: int = len(chunk)) -> None:
                    progressed(f * n)

                yield i, simulate_batch(chunk, nthread=1, on_progress=part)
            return
        # fork starts a worker in milliseconds, spawn in about a second of imports; the
        # workers only step MuJoCo and numpy, so fork's caveats about threads do not bite.
        method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
        pool = ProcessPoolExecutor(workers, mp_context=mp.get_context(method))
        futures = {pool.submit(_remote_chunk, chunk): i for i, chunk in enumerate(chunks)}
        finished = False
        try:
            for future in as_completed(futures):
                yield futures[future], future.result()
            finished = True
        finally:
            # On Ctrl-C: what finished was handed over; stop the rest now, not after it.
            pool.shutdown(wait=finished, cancel_futures=True)
            if not finished:
                for proc in list(getattr(pool, "_processes", {}).values()):
                    proc.terminate()

    return run


def chunk_size(sweep: Sweep, remaining: int, workers: int) -> int:
    """Runs per chunk: at most the sweep's ``chunk``, and about four chunks per worker, so
    that results land (and survive a Ctrl-C) while the sweep runs. Bigger chunks amortize
    the law's per-step numpy work better; smaller ones save more often."""
    workers = workers or os.cpu_count() or 1
    return max(1, min(sweep.chunk, -(-remaining // (4 * workers))))


def _remote_chunk(chunk: list[Scenario]) -> list[RunSummary]:
    return simulate_batch(chunk, nthread=1)  # a worker's threads are the cluster's to give


def cluster_runner(address: str, timeout: float = 10.0) -> tuple[Runner, Any]:
    """Chunks of runs as tasks on a Dask distributed scheduler at ``address``."""
    try:
        from dask.distributed import Client, as_completed
    except ImportError:
        raise ScenarioError(
            "--cluster", address, "needs dask: pip install -e '.[cluster]'"
        ) from None
    try:
        client = Client(address, timeout=f"{timeout}s")
    except (OSError, TimeoutError) as exc:
        raise ScenarioError("--cluster", address, f"cannot reach the scheduler ({exc})") from None

    def run(
        chunks: list[list[Scenario]], progressed: Progressed
    ) -> Iterator[tuple[int, list[RunSummary]]]:
        futures = {
            client.submit(_remote_chunk, chunk, pure=False): i for i, chunk in enumerate(chunks)
        }
        for future in as_completed(futures):
            yield futures[future], future.result()

    return run, client


# ---------------------------------------------------------------- results


def _table(sweep: Sweep, rows: list[dict[str, Any]], complete: bool) -> Any:
    import pyarrow as pa

    table = pa.Table.from_pylist(rows) if rows else pa.table({})
    meta = {
        b"segway_mj.sweep": sweep.text.encode(),
        b"segway_mj.sweep_source": sweep.source.encode(),
        b"segway_mj.complete": b"true" if complete else b"false",
        b"segway_mj.runs": str(len(sweep.points)).encode(),
    }
    return table.replace_schema_metadata({**(table.schema.metadata or {}), **meta})


def write_results(path: Path, sweep: Sweep, rows: list[dict[str, Any]], complete: bool) -> None:
    """Parquet, replaced atomically: a reader never sees a half-written file."""
    import pyarrow.parquet as pq

    from segway_mj.outputs import atomic_output

    with atomic_output(path) as tmp:
        pq.write_table(_table(sweep, rows, complete), tmp)


def read_results(path: Path) -> tuple[list[dict[str, Any]], dict[str, str]]:
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except Exception as exc:
        raise ScenarioError(str(path), "file", f"not a results file ({exc})") from None
    meta = {
        k.decode(): v.decode()
        for k, v in (table.schema.metadata or {}).items()
        if k.startswith(b"segway_mj.")
    }
    return table.to_pylist(), meta


def row(sweep: Sweep, point: Sequence[Any], sc: Scenario, s: RunSummary) -> dict[str, Any]:
    out: dict[str, Any] = {"run_id": run_id(sc)}
    out.update({k: v for k, v in zip(sweep.axes, point, strict=True)})
    out.update(asdict(s))
    return out


def run_sweep(
    sweep: Sweep,
    output: Path,
    runner: Runner,
    *,
    progress: bool = True,
    workers: int = 1,
    runs: list[Scenario] | None = None,
) -> dict[str, Any]:
    """Run what ``output`` does not hold yet, writing it after every chunk; returns counts.

    Ctrl-C stops it with every finished chunk kept; the same command resumes.
    """
    from segway_mj.progress import Progress

    scs = runs if runs is not None else scenarios(sweep)
    ids = [run_id(sc) for sc in scs]
    rows: list[dict[str, Any]] = []
    if output.exists():
        previous, meta = read_results(output)
        other = _sweep_name(meta.get("segway_mj.sweep", ""))
        if previous and other not in (None, sweep.name):
            raise ScenarioError(
                str(output),
                "output",
                f"holds the results of sweep {other!r}, not {sweep.name!r}: choose another -o",
            )
        wanted = set(ids)
        rows = [r for r in previous if r.get("run_id") in wanted]
    done = {r["run_id"] for r in rows}
    todo = [i for i, rid in enumerate(ids) if rid not in done]
    size = chunk_size(sweep, len(todo), workers)  # ``workers``: how many chunks run at once
    chunks_idx = [todo[i : i + size] for i in range(0, len(todo), size)]
    chunks = [[scs[i] for i in c] for c in chunks_idx]
    finished = len(ids) - len(todo)
    bar = Progress(len(ids), enabled=progress, done=finished)

    def progressed(runs_in_chunk: float) -> None:  # the chunk in progress, in runs
        bar.show(finished + runs_in_chunk)

    interrupted = False
    written = 0
    try:
        for ci, summaries in runner(chunks, progressed):
            for i, s in zip(chunks_idx[ci], summaries, strict=True):
                rows.append(row(sweep, sweep.points[i], scs[i], s))
            write_results(output, sweep, _ordered(rows, ids), complete=False)
            finished += len(summaries)
            written += 1
            bar.show(finished, f"{written} of {len(chunks)} chunks written")
    except KeyboardInterrupt:
        interrupted = True
    complete = len(rows) == len(ids)
    write_results(output, sweep, _ordered(rows, ids), complete=complete)
    return {
        "runs": len(ids),
        "done": len(rows),
        "skipped": len(ids) - len(todo),
        "interrupted": interrupted,
        "rows": _ordered(rows, ids),
    }


def _sweep_name(text: str) -> str | None:
    try:
        name = tomllib.loads(text).get("name")
    except tomllib.TOMLDecodeError:
        return None
    return name if isinstance(name, str) else None


def _ordered(rows: list[dict[str, Any]], ids: list[str]) -> list[dict[str, Any]]:
    order = {rid: i for i, rid in enumerate(ids)}
    return sorted(rows, key=lambda r: order.get(r["run_id"], len(order)))


def outcome(r: dict[str, Any]) -> str:
    """One of balanced, diverged (the run was stopped), left rho1, did not settle."""
    if r["diverged"]:
        return "diverged"
    if not r["envelope_kept"]:
        return "left rho1"
    return "balanced" if math.isfinite(r["settle_time"]) else "did not settle"


def success(r: dict[str, Any]) -> bool:
    return outcome(r) == "balanced"


def summary_text(sweep: Sweep, rows: list[dict[str, Any]]) -> str:
    """The table printed after a sweep: outcome counts and the extremes."""
    n = len(rows)
    ok = [r for r in rows if outcome(r) == "balanced"]
    div = [r for r in rows if outcome(r) == "diverged"]
    left = [r for r in rows if outcome(r) == "left rho1"]
    lines = [
        f"{sweep.name}: {n} runs — {len(ok)} balanced inside rho1, {len(div)} stopped "
        f"(diverged or fell), {len(left)} left the envelope, "
        f"{n - len(ok) - len(div) - len(left)} did not settle"
    ]

    def where(r: dict[str, Any]) -> str:
        return ", ".join(
            f"{k}={r[k]:g}" if isinstance(r[k], float) else f"{k}={r[k]}" for k in sweep.axes
        )

    if ok:
        fast = min(ok, key=lambda r: r["settle_time"])
        slow = max(ok, key=lambda r: r["settle_time"])
        lines.append(f"  fastest settle {fast['settle_time']:.2f} s at {where(fast)}")
        lines.append(f"  slowest settle {slow['settle_time']:.2f} s at {where(slow)}")
        peak = max(ok, key=lambda r: r["peak_abs_tau"])
        lines.append(f"  largest peak |tau| {peak['peak_abs_tau']:.0f} N·m at {where(peak)}")
    for r in div[:5]:
        lines.append(f"  diverged ({r['reason']} at {r['failure_time']:.2f} s) at {where(r)}")
    if len(div) > 5:
        lines.append(f"  ... and {len(div) - 5} more diverged")
    return "\n".join(lines)


def plot(
    sweep: Sweep, rows: list[dict[str, Any]], path: Path, axes: tuple[str, str] | None = None
) -> None:
    """Success/failure and settle-time heatmaps over two swept keys (one row per value of
    any other swept key)."""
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
    if not sweep.grid_points:
        return _scatter(sweep, rows, path, xk, yk)
    facets = sorted({tuple(r[k] for k in others) for r in rows}, key=str) or [()]
    xs = sorted({r[xk] for r in rows}, key=_sort)
    ys = sorted({r[yk] for r in rows}, key=_sort)
    settled = [r["settle_time"] for r in rows if success(r)]
    vmin, vmax = (min(settled), max(settled)) if settled else (0.0, 1.0)
    fig, grid = plt.subplots(
        len(facets), 2, figsize=(11, 3.8 * len(facets)), squeeze=False, constrained_layout=True
    )
    for (ax_ok, ax_settle), facet in zip(grid, facets, strict=True):
        outcome_map = np.full((len(ys), len(xs)), np.nan)
        settle = np.full((len(ys), len(xs)), np.nan)
        for r in rows:
            if tuple(r[k] for k in others) != facet:
                continue
            i, j = ys.index(r[yk]), xs.index(r[xk])
            outcome_map[i, j] = 2 if success(r) else (0 if r["diverged"] else 1)
            if success(r):
                settle[i, j] = r["settle_time"]
        cmap = ListedColormap(["#c0392b", "#f39c12", "#27ae60"])
        ax_ok.imshow(outcome_map, origin="lower", cmap=cmap, vmin=0, vmax=2, aspect="auto")
        im = ax_settle.imshow(
            settle, origin="lower", cmap="viridis", aspect="auto", vmin=vmin, vmax=vmax
        )  # one scale across facets: comparable
        if np.isfinite(settle).any():
            fig.colorbar(im, ax=ax_settle, label="settle time to |θ| < 1° [s]")
        label = ", ".join(f"{k} = {v}" for k, v in zip(others, facet, strict=True))
        ax_ok.set_title(
            ("outcome" + (f" — {label}" if label else ""))
            + "\ngreen: balanced, orange: left ρ1 / no settle, red: diverged",
            fontsize=9,
        )
        ax_settle.set_title("settle time" + (f" — {label}" if label else ""), fontsize=9)
        for ax in (ax_ok, ax_settle):
            ax.set_xticks(range(len(xs)), [_fmt(v) for v in xs], rotation=45, fontsize=8)
            ax.set_yticks(range(len(ys)), [_fmt(v) for v in ys], fontsize=8)
            ax.set_xlabel(_axis_label(xk))
            ax.set_ylabel(_axis_label(yk))
    _save(fig, sweep, path)


def _save(fig: Any, sweep: Sweep, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.suptitle(f"{sweep.name}: {sweep.description}", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _scatter(sweep: Sweep, rows: list[dict[str, Any]], path: Path, xk: str, yk: str) -> None:
    """Random samples: one point each, coloured by outcome and by settle time."""
    import matplotlib.pyplot as plt

    colors = {
        "balanced": "#27ae60",
        "left rho1": "#f39c12",
        "did not settle": "#f39c12",
        "diverged": "#c0392b",
    }
    fig, (ax_ok, ax_settle) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    for name, color in colors.items():
        pts = [r for r in rows if outcome(r) == name]
        if pts:
            ax_ok.scatter([r[xk] for r in pts], [r[yk] for r in pts], c=color, s=40, label=name)
    ax_ok.legend(fontsize=8)
    ok = [r for r in rows if success(r)]
    if ok:
        sc = ax_settle.scatter(
            [r[xk] for r in ok],
            [r[yk] for r in ok],
            c=[r["settle_time"] for r in ok],
            cmap="viridis",
            s=40,
        )
        fig.colorbar(sc, ax=ax_settle, label="settle time to |θ| < 1° [s]")
    ax_ok.set_title("outcome", fontsize=9)
    ax_settle.set_title("settle time (balanced runs)", fontsize=9)
    for ax in (ax_ok, ax_settle):
        ax.set_xlabel(_axis_label(xk))
        ax.set_ylabel(_axis_label(yk))
    _save(fig, sweep, path)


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
