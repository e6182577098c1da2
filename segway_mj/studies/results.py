"""Resumable results on disk: finished parts beside a Parquet file, merged into it in order."""

from __future__ import annotations

import contextlib
import itertools
import os
import shutil
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from segway_mj.outputs import atomic_output, move_into
from segway_mj.scenario import ScenarioError


def parts_dir(output: Path) -> Path:
    """Where a running study keeps its finished parts (one Parquet file each) until they are
    merged into ``output``; a killed study's parts are merged by the next run."""
    return output.with_name(output.name + ".parts")


def lock_path(output: Path) -> Path:
    """The lock file of a results file: ``RESULTS.parquet.lock``, beside it."""
    return output.with_name(output.name + ".lock")


@contextlib.contextmanager
def locked(output: Path, flag: str = "-o") -> Iterator[None]:
    """Hold ``output`` (its parts, its merge) for this process: an exclusive ``flock`` on
    its lock file, which holds this process's id. A second study on the same file is
    refused at once, a :class:`ScenarioError` naming the file and the holder's pid. The
    kernel lets go of a killed process's lock; the file is removed when the study ends."""
    import fcntl

    lock = lock_path(Path(output))
    made = [f for f in (lock.absolute().parent, *lock.absolute().parents) if not f.exists()]
    lock.parent.mkdir(parents=True, exist_ok=True)
    while True:
        # Held read-only: a file open for writing would keep its filesystem from being
        # remounted read-only (and count as a write in flight) for the whole study.
        fd = os.open(lock, os.O_RDONLY | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise ScenarioError(
                str(output),
                flag,
                f"in use by another run (pid {holder}): wait for it to end, or choose another "
                f"{flag}",
            ) from None
        try:  # the file locked is still the one under that name (not one just removed)
            if os.fstat(fd).st_ino == os.stat(lock).st_ino:
                break
        except FileNotFoundError:
            pass
        os.close(fd)
    try:
        with open(lock, "w", encoding="ascii") as pid:  # who holds it, for a refused second
            pid.write(f"{os.getpid()}\n")
        yield
    finally:
        with contextlib.suppress(OSError):
            lock.unlink()
        os.close(fd)
        for folder in made:  # the folders made for it, if nothing else came into them
            with contextlib.suppress(OSError):
                folder.rmdir()


def part_paths(output: Path) -> list[Path]:
    """The finished parts of ``output``, in the order they were written."""
    folder = parts_dir(output)
    return sorted(folder.glob("*.parquet")) if folder.is_dir() else []


def write_part(
    output: Path,
    rows: Sequence[Mapping[str, Any]],
    index: int | None = None,
    meta: Mapping[bytes, bytes] | None = None,
) -> int:
    """Write ``rows`` as one finished part (at once: never half a part), numbered ``index``
    or the next free number; returns the number. ``meta``: the metadata the results file
    would have if this part were all of it (a merge of that one part then only renames it:
    :func:`merge_in_order`)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    folder = parts_dir(output)
    folder.mkdir(parents=True, exist_ok=True)
    if index is None:
        index = 1 + max((int(p.stem) for p in folder.glob("*.parquet") if p.stem.isdigit()),
                        default=0)  # fmt: skip
    with atomic_output(folder / f"{index:08d}.parquet") as tmp:
        table = pa.Table.from_pylist(list(rows))
        if meta is not None:
            table = table.replace_schema_metadata(dict(meta))
        pq.write_table(table, tmp)
    return index


def _read(path: Path, what: str, columns: Sequence[str] | None = None) -> Any:
    import pyarrow.parquet as pq

    try:
        return pq.read_table(path, columns=list(columns) if columns is not None else None)
    except Exception as exc:
        raise ScenarioError(str(path), "file", f"not a {what} ({exc})") from None


def stored_paths(output: Path) -> list[Path]:
    """The results file (if any) and its finished parts."""
    return ([output] if output.is_file() else []) + part_paths(output)


def stored_tables(
    output: Path, what: str = "results file", columns: Sequence[str] | None = None
) -> list[Any]:
    """The results file's table (if any) and every finished part's, unmerged (only
    ``columns`` of them, if given; a piece without one of them has no rows to give)."""
    tables = []
    for path in stored_paths(output):
        if columns is not None:
            import pyarrow.parquet as pq

            try:
                names = set(pq.read_schema(path).names)
            except Exception as exc:
                raise ScenarioError(str(path), "file", f"not a {what} ({exc})") from None
            if not set(columns) <= names:
                continue
        tables.append(_read(path, what, columns))
    return tables


def stored_rows(output: Path, what: str = "results file") -> list[dict[str, Any]]:
    """Every row of ``output`` and of its unmerged parts, as dicts."""
    rows: list[dict[str, Any]] = []
    for table in stored_tables(output, what):
        rows += table.to_pylist()
    return rows


def replace(output: Path, table: Any, meta: Mapping[bytes, bytes]) -> None:
    """The end of a merge: ``table`` (with ``meta``) replaces ``output`` atomically, then the
    parts it holds are removed."""
    import pyarrow.parquet as pq

    with atomic_output(output) as tmp:
        pq.write_table(table.replace_schema_metadata(dict(meta)), tmp)
    shutil.rmtree(parts_dir(output), ignore_errors=True)


def replace_parts_only(output: Path) -> None:
    """The end of a merge that had no rows to write: the (empty) parts are removed."""
    shutil.rmtree(parts_dir(output), ignore_errors=True)


def read(path: Path, what: str = "results file") -> tuple[Any, dict[str, str]]:
    """A results file's table and its ``segway_mj.*`` metadata."""
    table = _read(path, what)
    meta = {
        k.decode(): v.decode()
        for k, v in (table.schema.metadata or {}).items()
        if k.startswith(b"segway_mj.")
    }
    return table, meta


def iter_rows(
    path: Path, batch_size: int = 1024, what: str = "results file"
) -> Iterator[dict[str, Any]]:
    """The rows of a results file one at a time, read ``batch_size`` rows at once: a file of
    any size is read holding one batch of them."""
    import pyarrow.parquet as pq

    try:
        reader = pq.ParquetFile(path)
    except Exception as exc:
        raise ScenarioError(str(path), "file", f"not a {what} ({exc})") from None
    with reader:
        for batch in reader.iter_batches(batch_size=batch_size):
            yield from batch.to_pylist()


def merge_in_order(
    output: Path,
    key: str,
    rank: Mapping[Any, int],
    meta: Callable[[int], Mapping[bytes, bytes]],
    what: str = "results file",
) -> int | None:
    """Write ``output`` from what it held and its parts in the order ``rank`` gives their
    ``key`` column, holding one piece at a time, then remove the parts; returns the number
    of rows (``meta(rows)``: the file's metadata). Only when every piece is in order, holds
    no key outside ``rank`` and no two pieces interleave (a study's chunks do not): else
    writes nothing and returns None, for the caller's merge in memory."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    spans: list[tuple[int, int, Path]] = []
    schemas = []
    total = 0
    stored = stored_paths(output)
    for path in stored:
        try:
            with pq.ParquetFile(path) as piece:  # its footer read once: schema, rows, keys
                schema, rows = piece.schema_arrow, piece.metadata.num_rows
                keys = piece.read(columns=[key]).column(key) if key in schema.names else None
        except Exception as exc:
            raise ScenarioError(str(path), "file", f"not a {what} ({exc})") from None
        if rows == 0:
            continue
        if keys is None:
            return None
        ranks = [rank.get(v, len(rank)) for v in keys.to_pylist()]
        if any(b <= a for a, b in itertools.pairwise(ranks)) or ranks[-1] >= len(rank):
            return None
        spans.append((ranks[0], ranks[-1], path))
        metadata = schema.metadata  # the last piece's: what a lone part is checked by
        schemas.append(schema.remove_metadata())
        total += rows
    spans.sort()
    if not spans or any(a[1] >= b[0] for a, b in itertools.pairwise(spans)):
        return None
    if stored == [spans[0][2]] and output not in stored:
        # One part and nothing before it, written with the file's own metadata: it is the
        # results file already (complete and synced); renaming it is the whole merge.
        part = spans[0][2]
        if metadata == dict(meta(total)):
            move_into(part, output)
            shutil.rmtree(parts_dir(output), ignore_errors=True)
            return total
    # The columns as concatenating the pieces in the order they are stored would give them.
    schema = pa.unify_schemas(schemas, promote_options="permissive")
    schema = schema.with_metadata(dict(meta(total)))
    with atomic_output(output) as tmp, pq.ParquetWriter(tmp, schema) as writer:
        for _, _, path in spans:
            table = _read(path, what).replace_schema_metadata(None)
            for field in schema:
                if field.name not in table.column_names:  # a file older than the column
                    table = table.append_column(field, pa.nulls(table.num_rows, field.type))
            writer.write_table(table.select(schema.names).cast(schema))
    shutil.rmtree(parts_dir(output), ignore_errors=True)
    return total
