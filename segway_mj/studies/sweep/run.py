"""A sweep run from start to end: validated, resumed from what its results file holds, cut
into chunks for a runner, each finished chunk written at once, and everything merged."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from segway_mj.scenario import Scenario
from segway_mj.studies import results as store
from segway_mj.studies.sweep.results import (
    file_meta,
    merge_results,
    read_results,
    resume_state,
    row,
)
from segway_mj.studies.sweep.runner import (
    Chunks,
    Runner,
    chunk_size,
    close_runner,
    head_start,
)
from segway_mj.studies.sweep.spec import (
    ScenarioMaker,
    Sweep,
    iter_scenarios,
    run_id,
    validated,
)

if TYPE_CHECKING:
    from segway_mj.progress import Progress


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

    all_ids, done, note, maker = _prepare(sweep, output, runner, workers, ids, made)
    order = {rid: i for i, rid in enumerate(all_ids)}
    recompute = note is not None
    todo = [i for i, rid in enumerate(all_ids) if rid not in done]
    first = maker.made.get(todo[0]) if todo else None  # looked at, not taken
    steps = (first or maker.make(todo[0])).steps if todo else 0
    size = chunk_size(sweep, len(todo), workers, steps)  # ``workers``: chunks run at once
    bar = Progress(len(all_ids), enabled=progress, done=len(all_ids) - len(todo))
    interrupted = False
    try:
        _run_chunks(sweep, output, runner, all_ids, len(order), todo, size, maker, bar)
    except KeyboardInterrupt:
        interrupted = True
    finally:  # every exit path merges what finished into the results file
        close_runner(runner)  # (the runner's own end did, unless it never started)
        expects = {run_id(sc): sc.expect for sc in iter_scenarios(sweep)} if recompute else None
        n_rows = merge_results(output, sweep, order, expects=expects)
    return {
        "runs": len(all_ids),
        "done": n_rows,
        "skipped": len(all_ids) - len(todo),
        "interrupted": interrupted,
        "rows": read_results(output)[0] if rows else [],
    }


def _prepare(
    sweep: Sweep,
    output: Path,
    runner: Runner,
    workers: int,
    ids: Sequence[str] | None,
    made: dict[int, Scenario] | None,
) -> tuple[list[str], set[str], str | None, ScenarioMaker]:
    """Every run's id (validated here unless given, the runner's head start on the way), the
    ids ``output`` holds already with :func:`resume_state`'s note, and the scenarios' maker.
    Nothing is written until every run is valid: a bad one stops the runs started."""
    try:
        if ids is None:
            ids, made = validated(sweep, head_start=head_start(runner, sweep, output, workers))
        all_ids = list(ids)
        done, note = resume_state(sweep, output, all_ids)
        maker = ScenarioMaker(sweep, made)
    except BaseException:
        close_runner(runner)
        raise
    return all_ids, done, note, maker


def _run_chunks(
    sweep: Sweep,
    output: Path,
    runner: Runner,
    ids: list[str],
    distinct: int,
    todo: list[int],
    size: int,
    maker: ScenarioMaker,
    bar: Progress,
) -> None:
    """Give the runner the runs ``todo`` (indices) in chunks of ``size`` and write each
    finished chunk as a part of ``output``, showing the progress on ``bar``. ``distinct``:
    how many different runs the sweep has (a part holding them all is a whole file)."""
    in_flight: dict[int, tuple[list[int], list[Scenario]]] = {}

    def chunks() -> Chunks:
        for ci, start in enumerate(range(0, len(todo), size)):
            idx = todo[start : start + size]
            scs = [maker.make(i) for i in idx]
            in_flight[ci] = (idx, scs)
            yield ci, scs

    finished = len(ids) - len(todo)
    total_chunks = -(-len(todo) // size) if todo else 0

    def progressed(runs_in_chunk: float) -> None:  # the chunk in progress, in runs
        bar.show(finished + runs_in_chunk)

    written = 0
    for ci, summaries in runner(chunks(), progressed):
        idx, scs = in_flight.pop(ci)
        part = [
            row(sweep, sweep.points[i], sc, s, ids[i])
            for i, sc, s in zip(idx, scs, summaries, strict=True)
        ]
        # With the file's metadata: a sweep of one chunk is merged by a rename.
        store.write_part(output, part, meta=file_meta(sweep, len(part) == distinct))
        finished += len(summaries)
        written += 1
        bar.show(finished, f"{written} of {total_chunks} chunks written")
