"""``segway-mj replay``: every shipped scenario's log replays to the recording its run drew
live, and a replay that fails leaves no recording under its final name."""

from __future__ import annotations

import math
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from reliability import cli_process
from rerun.chunk import RrdReader

from segway_mj import scenario
from segway_mj.cli import main
from segway_mj.logs.mcap.read import read_run
from segway_mj.logs.mcap.schema import SIGNALS_TOPIC
from segway_mj.logs.rerun.layout import panels
from segway_mj.scenario.registry import known_scenarios

Contents = dict[tuple[str, str], list[tuple[Any, Any]]]


def contents(rrd: Path) -> Contents:
    """Every data component of a recording, by (entity, component): its (sim_time ns, or
    None if static; value) rows, in the order of the time and then of the value."""
    out: Contents = {}
    for chunk in RrdReader(str(rrd)).stream():
        if chunk.entity_path.startswith("/__"):  # the recording's own properties (its start)
            continue
        rb = chunk.to_record_batch()
        if "sim_time" in rb.schema.names:
            t = rb.column("sim_time").cast("int64").to_pylist()
        else:
            t = [None] * rb.num_rows
        for field in rb.schema:
            md = field.metadata or {}
            if md.get(b"rerun:kind") != b"data":
                continue
            rows = out.setdefault((chunk.entity_path, md[b"rerun:component"].decode()), [])
            rows += [
                (ti, v)
                for ti, v in zip(t, rb.column(field.name).to_pylist(), strict=True)
                if v is not None
            ]
    for rows in out.values():
        rows.sort(key=lambda row: (row[0] is not None, row[0] or 0, repr(row[1])))
    return out


def same(a: Any, b: Any) -> bool:
    """``a`` and ``b`` equal, floats to 1e-9 relative (NaN equal to NaN)."""
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


def shortest(name: str) -> float:
    """The shortest duration (0.5 s, else whole seconds past it) under which ``name`` keeps
    every event, push, rider change and reference segment it schedules."""
    full = scenario.load(name).duration
    d = 0.5
    while d < full:
        try:
            scenario.load(name, [f"duration_s={d}"])
            return d
        except scenario.ScenarioError:
            d += 1.0
    return full


def run_cli(*argv: str | Path) -> int:
    return main([str(a) for a in argv])


@pytest.mark.xdist_group("replay")
@pytest.mark.parametrize("name", sorted(known_scenarios()))
def test_replay_draws_what_the_run_drew_live(name: str, tmp_path: Path) -> None:
    live, log, replayed = tmp_path / "live.rrd", tmp_path / "run.mcap", tmp_path / "replayed.rrd"
    duration = shortest(name)
    code = run_cli("run", name, "--set", f"duration_s={duration}", "--rrd", live, "--mcap", log)
    assert code in (0, 1)  # its verdict may fail this short: the recording is what counts
    assert run_cli("replay", log, "--rrd", replayed) == 0
    a, b = contents(live), contents(replayed)
    assert sorted({e for e, _ in b}) == sorted({e for e, _ in a})  # the same entities
    assert sorted(b) == sorted(a)  # ... with the same components
    for key, rows in a.items():
        other = b[key]
        assert len(other) == len(rows), key
        assert [t for t, _ in other] == [t for t, _ in rows], key
        bad = [(t, v, w) for (t, v), (_, w) in zip(rows, other, strict=True) if not same(v, w)]
        assert not bad, (key, bad[:3])
    # Not two recordings that both lack something: every panel the log has data for is
    # drawn, one row per logged step, and the 3D run's wheels are posed.
    cols, _ = read_run(log)
    sc = scenario.load(name, [f"duration_s={duration}"])
    n = len(cols["t"])
    assert n > 0
    for entity, _title, series, _colors in panels(sc):
        if all(np.all(np.isnan(cols[c])) for _, c, _ in series):
            continue  # a law without these internals (LQR): no panel lines
        assert len(b[(f"/{entity}", "Scalars:scalars")]) == n, entity
    if sc.world.is3d:
        assert len(b[("/world/track/segway/wheel_left", "Transform3D:quaternion")]) == n


@pytest.fixture(scope="module")
def noisy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A log with ``/segway/signals`` (sensing and an estimate)."""
    out = tmp_path_factory.mktemp("noisy") / "noisy.mcap"
    assert run_cli("run", "noisy-imu-fig2", "--set", "duration_s=3", "--mcap", out) in (0, 1)
    return out


def copy_without(src: Path, dst: Path, topic: str) -> None:
    """``src`` rewritten as a finished MCAP file without ``topic``'s channel."""
    with src.open("rb") as f, dst.open("wb") as out:
        reader = make_reader(f)
        writer = Writer(out)
        writer.start()
        summary = reader.get_summary()
        assert summary is not None
        schemas = {
            sid: writer.register_schema(s.name, s.encoding, s.data)
            for sid, s in summary.schemas.items()
        }
        channels = {
            cid: writer.register_channel(
                c.topic, c.message_encoding, schemas[c.schema_id], c.metadata
            )
            for cid, c in summary.channels.items()
            if c.topic != topic
        }
        for _, channel, m in reader.iter_messages():
            if channel.id in channels:
                writer.add_message(channels[channel.id], m.log_time, m.data, m.publish_time)
        for meta in reader.iter_metadata():
            writer.add_metadata(meta.name, dict(meta.metadata))
        writer.finish()


def replay_process(log: Path, rrd: Path) -> subprocess.CompletedProcess[str]:
    proc = cli_process("replay", log, "--rrd", rrd)
    stdout, stderr = proc.communicate(timeout=300)
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def test_a_log_without_the_signals_its_run_logs_is_one_error_line(
    noisy: Path, tmp_path: Path
) -> None:
    log = tmp_path / "stripped.mcap"
    copy_without(noisy, log, SIGNALS_TOPIC)
    rrd = tmp_path / "x.rrd"
    done = replay_process(log, rrd)
    assert done.returncode == 2, done.stderr
    err = done.stderr.splitlines()
    assert len(err) == 1 and err[0].startswith(f"segway-mj: error: {log}: no "), err
    assert "in the log, which a run of noisy-imu-fig2 logs" in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["stripped.mcap"]  # no .rrd, no .partial


def test_a_truncated_log_is_one_error_line(noisy: Path, tmp_path: Path) -> None:
    log = tmp_path / "cut.mcap"
    log.write_bytes(noisy.read_bytes()[: noisy.stat().st_size // 2])
    done = replay_process(log, tmp_path / "x.rrd")
    assert done.returncode == 2, done.stderr
    err = done.stderr.splitlines()
    assert len(err) == 1 and "not a finished MCAP file" in err[0] and "recover" in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.mcap"]


def test_signals_replay_into_their_panels(noisy: Path, tmp_path: Path) -> None:
    rrd = tmp_path / "new" / "x.rrd"  # a folder that is not there yet is made
    assert run_cli("replay", noisy, "--rrd", rrd) == 0
    cols, _ = read_run(noisy)
    got = contents(rrd)
    rows = got[("/plots/estimate/tilt", "Scalars:scalars")]
    np.testing.assert_allclose([t / 1e9 for t, _ in rows], cols["t"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(
        [v[1] for _, v in rows], np.degrees(cols["est_theta"]), rtol=1e-12, atol=0
    )


def test_a_replay_stopped_midway_leaves_no_recording(tmp_path: Path) -> None:
    log, rrd = tmp_path / "long.mcap", tmp_path / "long.rrd"
    assert run_cli("run", "paper-fig2", "--set", "duration_s=20", "--mcap", log) == 0
    partial = rrd.with_name(rrd.name + ".partial")
    proc = cli_process("replay", log, "--rrd", rrd)
    try:
        deadline = time.monotonic() + 120
        while not partial.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.002)
        assert partial.exists(), "the replay never started its recording"
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode != 0, stdout
    assert "interrupted" in stderr and "Traceback" not in stderr, stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.mcap"]  # no .rrd, no .partial


def test_a_recovered_log_replays_the_rows_both_topics_kept(noisy: Path, tmp_path: Path) -> None:
    from segway_mj.logs.mcap.read import recover

    cut, fixed, rrd = tmp_path / "cut.mcap", tmp_path / "fixed.mcap", tmp_path / "x.rrd"
    cut.write_bytes(noisy.read_bytes()[: int(noisy.stat().st_size * 0.6)])
    kept = recover(cut, fixed)
    assert 0 < kept[SIGNALS_TOPIC] < 3000
    assert run_cli("replay", fixed, "--rrd", rrd) == 0
    cols, _ = read_run(fixed)
    assert (
        len(cols["t"]) == len(cols["est_theta"]) == min(kept["/segway/state"], kept[SIGNALS_TOPIC])
    )
    got = contents(rrd)
    assert len(got[("/plots/estimate/tilt", "Scalars:scalars")]) == len(cols["t"])
    assert len(got[("/plots/theta", "Scalars:scalars")]) == len(cols["t"])
