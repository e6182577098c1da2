"""A sweep's results: one Parquet row per run (its summary, metrics and ``[expect]``
verdict), written, merged and read; and what a stopped sweep's results file says to resume."""

from __future__ import annotations

import json
import math
import os
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

from segway_mj.batch import RunSummary
from segway_mj.errors import shown
from segway_mj.evaluate import metric_failures
from segway_mj.outputs import atomic_output, check_output
from segway_mj.scenario import Expect, Scenario, ScenarioError
from segway_mj.studies import results as store
from segway_mj.studies.sweep.spec import _TOP, Sweep, run_id


def file_meta(sweep: Sweep, complete: bool) -> dict[bytes, bytes]:
    """The metadata of a results file or part: the sweep file, where it was read, whether
    every run is in, how many runs the sweep has."""
    return {
        b"segway_mj.studies.sweep": sweep.text.encode(),
        b"segway_mj.sweep_source": sweep.source.encode(),
        b"segway_mj.complete": b"true" if complete else b"false",
        b"segway_mj.runs": str(len(sweep.points)).encode(),
    }


def _table(sweep: Sweep, rows: list[dict[str, Any]], complete: bool) -> Any:
    import pyarrow as pa

    table = pa.Table.from_pylist(rows) if rows else pa.table({})
    meta = {**(table.schema.metadata or {}), **file_meta(sweep, complete)}
    return table.replace_schema_metadata(meta)


parts_dir = store.parts_dir


def stored_tables(output: Path) -> list[Any]:
    """The results file's table (if any) and every finished part's, unmerged."""
    return store.stored_tables(output)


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
        n = store.merge_in_order(
            output, "run_id", order, lambda rows: file_meta(sweep, complete=rows == len(order))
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
    store.replace(output, table, file_meta(sweep, complete=table.num_rows == len(order)))
    return int(table.num_rows)


def write_results(path: Path, sweep: Sweep, rows: list[dict[str, Any]], complete: bool) -> None:
    """Parquet, replaced atomically: a reader never sees a half-written file."""
    import pyarrow.parquet as pq

    with atomic_output(path) as tmp:
        pq.write_table(_table(sweep, rows, complete), tmp)


def read_results(path: Path) -> tuple[list[dict[str, Any]], dict[str, str]]:
    table, meta = store.read(path)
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
        failures.append(f"{r['reason'] or r['status']} at t = {shown(r['failure_time'], 3)} s")
    if expect.inside_rho1 and not r["envelope_kept"]:
        failures.append(
            f"left the rho1 envelope at t = {shown(r['first_violation'], 3)} s "
            f"(max |theta|/rho1 = {r['max_theta_over_rho1']:.3g})"
        )
    if stopped:
        return failures
    deg = math.degrees
    if expect.max_abs_theta is not None and not r["max_abs_theta"] <= expect.max_abs_theta:
        failures.append(
            f"max |theta| {shown(deg(r['max_abs_theta']), 2)} deg > "
            f"{shown(deg(expect.max_abs_theta), 2)} deg"
        )
    final_theta = abs(r["final_theta"])
    if expect.max_final_abs_theta is not None and not final_theta <= expect.max_final_abs_theta:
        failures.append(
            f"final |theta| {shown(deg(final_theta), 3)} deg > "
            f"{shown(deg(expect.max_final_abs_theta), 3)} deg"
        )
    if expect.max_peak_abs_tau is not None and not r["peak_abs_tau"] <= expect.max_peak_abs_tau:
        failures.append(
            f"peak |tau| {shown(r['peak_abs_tau'], 1)} N·m > "
            f"{shown(expect.max_peak_abs_tau, 1)} N·m"
        )
    if expect.max_settle_time is not None and not r["settle_time"] <= expect.max_settle_time:
        settle = (
            "never ≤" if math.isinf(r["settle_time"]) else f"{shown(r['settle_time'], 3)} s >"
        )  # a run that never settled has no settle time to compare
        failures.append(
            f"settle time {settle} {shown(expect.max_settle_time, 3)} s "
            f"(band {shown(deg(expect.settle_band), 2)} deg)"
        )
    if expect.max_final_abs_v is not None and not abs(r["final_v"]) <= expect.max_final_abs_v:
        failures.append(
            f"final |v| {shown(abs(r['final_v']), 3)} m/s > {shown(expect.max_final_abs_v, 3)} m/s"
        )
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


_FAILURE_KIND = re.compile(r"(.*?)(?: at t = | never | [-\d(]|$)")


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
    tables = store.stored_tables(output, columns=["run_id"])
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


def _sweep_name(text: str) -> str | None:
    try:
        name = tomllib.loads(text).get("name")
    except tomllib.TOMLDecodeError:
        return None
    return name if isinstance(name, str) else None
