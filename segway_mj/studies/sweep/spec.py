"""A sweep file: its parsed and validated form, the scenarios of its runs and their ids."""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from segway_mj import scenario as scenario_mod
from segway_mj.scenario import Scenario, ScenarioError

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
    zipped: list[tuple[str, ...]] = []
    if grid is not None:
        axes, zipped, points = _grid(grid, source)
    else:
        axes, points = _random(rand, source)
    plot_axes = _plot_axes(raw.get("plot"), axes, source)
    chunk = raw.get("chunk", 64)
    if not isinstance(chunk, int) or chunk < 1:
        raise ScenarioError(source, "chunk", "must be an integer >= 1 (runs stepped together)")
    controller = raw.get("controller")
    if controller is not None and not isinstance(controller, str):
        raise ScenarioError(
            source,
            "controller",
            f"must be a built-in law ({', '.join(scenario_mod.BUILTIN_CONTROLLERS)}) or "
            f"'module:Class', got {controller!r}",
        )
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


def _grid(grid: Any, source: str) -> tuple[list[str], list[tuple[str, ...]], list[tuple[Any, ...]]]:
    """A ``[grid]`` table's swept keys, its zipped groups and its points (every combination)."""
    if not isinstance(grid, dict) or not grid:
        raise ScenarioError(source, "grid", "must be a non-empty table of KEY = [values]")
    axes: list[str] = []
    zipped: list[tuple[str, ...]] = []
    factors = []
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ScenarioError(source, f"grid.{key}", "must be a non-empty list of values")
        names = [k.strip() for k in key.split(",")]
        if len(names) > 1 and not all(isinstance(v, list) and len(v) == len(names) for v in values):
            raise ScenarioError(source, f"grid.{key}", f"each value must be a list of {len(names)}")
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
    return axes, zipped, points


def _random(rand: Any, source: str) -> tuple[list[str], list[tuple[Any, ...]]]:
    """A ``[random]`` table's swept keys and its seeded samples."""
    if not isinstance(rand, dict):
        raise ScenarioError(source, "random", "must be a table")
    samples, seed = rand.get("samples"), rand.get("seed", 0)
    if not isinstance(samples, int) or isinstance(samples, bool) or samples < 1:
        raise ScenarioError(source, "random.samples", f"must be an integer >= 1, got {samples!r}")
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
    axes: list[str] = []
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
    return axes, list(zip(*cols, strict=True))


def _plot_axes(plot: Any, axes: Sequence[str], source: str) -> tuple[str, str] | None:
    """The ``[plot]`` table's two swept keys (x, y), if the file has one."""
    if plot is None:
        return None
    if not isinstance(plot, dict) or set(plot) - {"x", "y"} or not {"x", "y"} <= set(plot):
        raise ScenarioError(source, "plot", "must be a table with x and y (swept keys)")
    for k in ("x", "y"):
        if plot[k] not in axes:
            raise ScenarioError(source, f"plot.{k}", f"{plot[k]!r} is not a swept key")
    return (plot["x"], plot["y"])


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


def run_id(sc: Scenario) -> str:
    """A stable name for a run: the hash of its physics, controller and expectations (not of
    its name, file or description), so a resumed sweep recognises it from any checkout."""
    from segway_mj.logs.mcap.schema import json_text as _json

    d = sc.resolved()
    for key in ("name", "description", "tags", "source"):
        d.pop(key, None)
    return hashlib.sha256(_json(d).encode()).hexdigest()[:16]


class ScenarioMaker:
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
