"""Rerun recordings, the MCAP log as Rerun and Foxglove read it, replay, recovery."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pytest
from conftest import rerun_binary
from rerun.chunk import RrdReader

from segway_mj.cli import main
from segway_mj.mcap_log import STATE_TOPIC, TF_TOPIC, read_log, recover

ROOT = Path(__file__).resolve().parent.parent


def series(rrd: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """(sim_time s, values rows × series) of a Scalars entity, read back with Rerun's reader."""
    chunks = (
        RrdReader(str(rrd))
        .stream()
        .filter(content=entity, has_timeline="sim_time", components="Scalars:scalars")
    )
    tables = []
    for chunk in chunks:
        rb = chunk.to_record_batch()
        tables.append(pa.table({"t": rb.column("sim_time"), "s": rb.column("Scalars:scalars")}))
    table = pa.concat_tables(tables).sort_by("t")
    t = table["t"].cast(pa.int64()).to_numpy() / 1e9
    width = len(table["s"][0])
    values = np.column_stack([pc.list_element(table["s"], i).to_numpy() for i in range(width)])
    return t, values


def text_logs(rrd: Path) -> list[str]:
    out = []
    for chunk in RrdReader(str(rrd)).stream().filter(content="/events"):
        rb = chunk.to_record_batch()
        for name in rb.schema.names:
            if name.endswith("TextLog:text"):
                out += [str(v[0]) for v in rb.column(name).to_pylist() if v]
    return out


def run_cli(*argv: str | Path) -> int:
    return main([str(a) for a in argv])


@pytest.fixture(scope="module")
def fig7a(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fig7a")
    assert (
        run_cli(
            "run", "paper-fig7a", "--set", "duration_s=17", "--out", out, "--rrd", out / "fig7a.rrd"
        )
        == 0
    )
    return out


def test_rrd_verifies_and_holds_every_logged_step(fig7a: Path) -> None:
    rrd = fig7a / "fig7a.rrd"
    proc = subprocess.run(
        [rerun_binary(), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    cols, _ = read_log(fig7a / "paper-fig7a-ppc.mcap")
    t, values = series(rrd, "/plots/theta")
    assert len(t) == len(cols["t"]) == 17000  # one row per logged step
    np.testing.assert_allclose(t, cols["t"], atol=1e-9)
    np.testing.assert_array_equal(values[:, 0], cols["theta"] * (180 / np.pi))
    np.testing.assert_array_equal(values[:, 1], cols["rho1"] * (180 / np.pi))
    np.testing.assert_array_equal(values[:, 2], -cols["rho1"] * (180 / np.pi))
    _, d = series(rrd, "/plots/disturbance")
    assert d[:, 0].max() == 200.0
    assert RrdReader(str(rrd)).blueprints()  # the default layout travels with the file


def test_mcap_passes_rerun_check_and_converts_to_verified_transforms(
    fig7a: Path, tmp_path: Path
) -> None:
    mcap = fig7a / "paper-fig7a-ppc.mcap"
    check = subprocess.run(
        [rerun_binary(), "mcap", "check", str(mcap)], capture_output=True, text=True, timeout=120
    )
    assert check.returncode == 0, check.stdout + check.stderr
    for topic in (STATE_TOPIC, TF_TOPIC, "/scene"):
        assert topic in check.stdout
    out = tmp_path / "converted.rrd"
    conv = subprocess.run(
        [
            rerun_binary(),
            "mcap",
            "convert",
            str(mcap),
            "-d",
            "protobuf",
            "-d",
            "foxglove",
            "-o",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert conv.returncode == 0, conv.stdout + conv.stderr
    verify = subprocess.run(
        [rerun_binary(), "rrd", "verify", str(out)], capture_output=True, text=True, timeout=120
    )
    assert verify.returncode == 0, verify.stdout + verify.stderr  # every column deserializes
    frames: dict[str, int] = {}
    for chunk in RrdReader(str(out)).stream().filter(content="/tf"):
        rb = chunk.to_record_batch()
        if "Transform3D:child_frame" in rb.schema.names:
            children = rb.column("Transform3D:child_frame").to_pylist()
            moves = rb.column("Transform3D:translation").to_pylist()
            for v, move in zip(children, moves, strict=True):
                frames[v[0]] = frames.get(v[0], 0) + 1
                if v[0] == "wheel":  # the wheel turns about the axle, the chassis origin
                    assert move == [[0.0, 0.0, 0.0]]
    assert set(frames) == {"chassis", "wheel"}
    assert frames["chassis"] == frames["wheel"] == 17 * 50  # /tf at 50 Hz


def test_replay_gives_the_live_recording(fig7a: Path, tmp_path: Path) -> None:
    out = tmp_path / "replayed.rrd"
    assert run_cli("replay", fig7a / "paper-fig7a-ppc.mcap", "--rrd", out) == 0
    for entity in ("/plots/theta", "/plots/torque", "/plots/nussbaum"):
        t_live, live = series(fig7a / "fig7a.rrd", entity)
        t_re, replayed = series(out, entity)
        np.testing.assert_array_equal(t_re, t_live)
        np.testing.assert_array_equal(replayed, live)


def test_events_are_logged_and_marked(tmp_path: Path) -> None:
    rrd = tmp_path / "fig6b.rrd"
    assert run_cli("run", "paper-fig6b", "--no-log", "--rrd", rrd) == 1
    logs = text_logs(rrd)
    assert any(s.startswith("torque_diverged") for s in logs), logs
    assert any(s.startswith("z2_envelope_left") for s in logs), logs
    t, marks = series(rrd, "/plots/theta/events")
    assert np.all((np.abs(marks) > 0.5) & (np.abs(marks) < 90.0))  # on θ (−1.4°), in degrees
    assert len(t) >= 1 and np.all((t > 8.0) & (t < 10.0))


def test_spawn_without_display_falls_back_to_a_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    start = time.monotonic()
    assert (
        run_cli(
            "run", "paper-fig6a", "--set", "duration_s=3", "--rerun", "spawn", "--out", tmp_path
        )
        == 1
    )
    assert time.monotonic() - start < 10.0  # nothing waits for a viewer that cannot start
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "no display" in err[0] and "paper-fig6a-ppc.rrd" in err[0]
    assert len(read_log(tmp_path / "paper-fig6a-ppc.mcap")[0]["t"]) == 3000
    assert len(series(tmp_path / "paper-fig6a-ppc.rrd", "/plots/theta")[0]) == 3000


def test_connect_to_a_closed_port_fails_fast_and_keeps_the_log(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    start = time.monotonic()
    code = run_cli(
        "run",
        "paper-fig6a",
        "--set",
        "duration_s=3",
        "--rerun",
        "connect=rerun+http://127.0.0.1:9/proxy",
        "--out",
        tmp_path,
    )
    assert code == 1  # the run's own verdict (3 s is too short to settle)
    assert time.monotonic() - start < 10.0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "no Rerun viewer listening at rerun+http://127.0.0.1:9" in err[0]
    cols, meta = read_log(tmp_path / "paper-fig6a-ppc.mcap")
    assert len(cols["t"]) == 3000 and meta["run"]["status"] == "completed"


def test_a_killed_writer_is_recovered_up_to_its_last_flushed_chunk(tmp_path: Path) -> None:
    """SIGKILL while writing in-process: every whole simulated second comes back."""
    log = tmp_path / "killed.mcap"
    script = textwrap.dedent(f"""
        import os, signal
        from segway_mj import scenario
        from segway_mj.controllers import PPC
        from segway_mj.mcap_log import McapSink
        from segway_mj.sim import simulate

        class Kill(PPC):
            def __call__(self, t, *state):
                if t >= 3.5:
                    os.kill(os.getpid(), signal.SIGKILL)
                return super().__call__(t, *state)

        simulate(scenario.load("paper-fig2"), controller=Kill(),
                 sinks=[McapSink({str(log)!r}, background=False)])
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=120)
    assert proc.returncode == -9, proc.stderr
    with pytest.raises(Exception, match="not a finished MCAP file"):
        read_log(log)
    fixed = tmp_path / "fixed.mcap"
    assert run_cli("recover", log, "-o", fixed) == 0
    check = subprocess.run(
        [rerun_binary(), "mcap", "check", str(fixed)], capture_output=True, text=True, timeout=120
    )
    assert check.returncode == 0, check.stdout + check.stderr
    cols, meta = read_log(fixed)
    assert len(cols["t"]) == 3000  # blocks of 1 s: 0–3 s flushed, 3–3.5 s lost
    np.testing.assert_allclose(np.diff(cols["t"]), 0.001)
    assert meta["recovered"]["complete"] == "false"
    assert json.loads(meta["recovered"]["messages"])[STATE_TOPIC] == 3000
    assert "scenario" in meta and "parameters" in meta  # the header survives
    out = tmp_path / "fixed.rrd"
    assert run_cli("replay", fixed, "--rrd", out) == 0  # a recovered log replays
    assert len(series(out, "/plots/theta")[0]) == 3000


def test_a_killed_run_with_its_writer_process_is_recoverable(tmp_path: Path) -> None:
    """SIGKILL to the whole process group (simulation and writer) of `segway-mj run`."""
    (tmp_path / "killall.py").write_text(
        textwrap.dedent("""
        import os, signal
        from segway_mj.controllers import PPC

        class KillAll(PPC):
            def __call__(self, t, *state):
                if t >= 4.5:
                    os.killpg(os.getpgid(0), signal.SIGKILL)
                return super().__call__(t, *state)
    """),
        encoding="utf-8",
    )
    log = tmp_path / "killed.mcap"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "segway_mj.cli",
            "run",
            "paper-fig2",
            "--controller",
            "killall:KillAll",
            "--mcap",
            str(log),
        ],
        cwd=tmp_path,
        capture_output=True,
        timeout=120,
        start_new_session=True,
    )
    assert proc.returncode == -9
    fixed = tmp_path / "fixed.mcap"
    assert run_cli("recover", log, "-o", fixed) == 0
    cols, _ = read_log(fixed)
    # Whole blocks only, from t = 0: the second in progress (4-4.5 s) is lost, and the writer
    # may not have finished the blocks it was handed (the pipe holds about one).
    assert len(cols["t"]) in (2000, 3000, 4000)
    np.testing.assert_allclose(cols["t"], np.arange(len(cols["t"])) * 0.001)


def test_recover_refuses_to_overwrite_its_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(b"")
    assert run_cli("recover", path, "-o", path) == 2
    assert "another file" in capsys.readouterr().err


def test_recover_of_a_finished_file_keeps_everything(fig7a: Path, tmp_path: Path) -> None:
    kept = recover(fig7a / "paper-fig7a-ppc.mcap", tmp_path / "copy.mcap")
    assert kept == {STATE_TOPIC: 17000, TF_TOPIC: 2 * 17 * 50, "/scene": 1}
    a, _ = read_log(fig7a / "paper-fig7a-ppc.mcap")
    b, meta = read_log(tmp_path / "copy.mcap")
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert meta["recovered"]["complete"] == "true"


def test_tools_replay_runs_without_the_entry_point(fig7a: Path, tmp_path: Path) -> None:
    out = tmp_path / "tool.rrd"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "tools" / "replay.py"),
            str(fig7a / "paper-fig7a-ppc.mcap"),
            "--rrd",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr
    assert len(series(out, "/plots/theta")[0]) == 17000


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # `rerun --save` writes none
def test_connect_streams_the_run_to_a_listening_viewer(tmp_path: Path) -> None:
    """A headless Rerun gRPC receiver on loopback saves what `--rerun connect` streams."""
    import socket

    import rerun_cli

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    received = tmp_path / "received.rrd"
    binary = os.path.join(os.path.dirname(rerun_cli.__file__), "rerun")  # not the wrapper
    receiver = subprocess.Popen(
        [binary, "--bind", "127.0.0.1", "--port", str(port), "--save", str(received)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        from segway_mj.rerun_log import reachable

        deadline = time.monotonic() + 30.0
        while not reachable(url):
            assert time.monotonic() < deadline, "the receiver did not start"
            time.sleep(0.1)
        assert (
            run_cli(
                "run",
                "paper-fig6a",
                "--set",
                "duration_s=4",
                "--rerun",
                f"connect={url}",
                "--out",
                tmp_path,
            )
            == 1
        )
    finally:
        receiver.terminate()
        receiver.wait(timeout=30)
    t, values = series(received, "/plots/theta")
    assert len(t) == 400  # the live stream is thinned to 100 rows per simulated second
    cols, _ = read_log(tmp_path / "paper-fig6a-ppc.mcap")
    np.testing.assert_array_equal(values[:, 0], cols["theta"][::10] * (180 / np.pi))
    assert RrdReader(str(received)).blueprints()  # the layout came along


def test_recover_and_replay_refuse_what_is_not_a_log(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_text("not an mcap file\n", encoding="utf-8")
    assert run_cli("recover", junk, "-o", tmp_path / "out.mcap") == 2
    assert "not an MCAP file" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == [junk]  # no output, no .partial
    assert run_cli("replay", tmp_path / "missing.mcap", "--rrd", tmp_path / "x.rrd") == 2
    assert "cannot read" in capsys.readouterr().err
    assert run_cli("replay", junk, "--rrd", tmp_path / "x.rrd") == 2
    assert "not a finished MCAP file" in capsys.readouterr().err


def test_replay_with_nowhere_to_go_is_bad_input(
    fig7a: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = run_cli(
        "replay",
        fig7a / "paper-fig7a-ppc.mcap",
        "--rerun",
        "connect=rerun+http://127.0.0.1:9/proxy",
    )
    assert code == 2
    assert "no viewer to replay into" in capsys.readouterr().err
