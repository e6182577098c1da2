"""The MCAP log reads back with an independent reader and equals what was simulated."""

from __future__ import annotations

import json

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

from segway_mj import scenario
from segway_mj.logs.mcap.read import read_log
from segway_mj.logs.mcap.schema import STATE_TOPIC, encode_rows, state_descriptor_set
from segway_mj.logs.mcap.sink import McapSink
from segway_mj.sim import STATE_FIELDS, simulate


def decode_independently(path):
    """mcap's reader + a message class built from the schema embedded in the file."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None  # the file is finished: it has a summary section
        rows, times, classes = [], [], {}
        for schema, channel, message in reader.iter_messages(topics=[STATE_TOPIC]):
            assert schema.encoding == "protobuf" and channel.message_encoding == "protobuf"
            if schema.id not in classes:
                fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
                pool = descriptor_pool.DescriptorPool()
                for fd in fds.file:
                    pool.Add(fd)
                classes[schema.id] = message_factory.GetMessageClass(
                    pool.FindMessageTypeByName(schema.name)
                )
            msg = classes[schema.id].FromString(message.data)
            rows.append([getattr(msg, name) for name in STATE_FIELDS])
            times.append(message.log_time)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    arr = np.array(rows)
    return {n: arr[:, i] for i, n in enumerate(STATE_FIELDS)}, np.array(times), meta


@pytest.mark.parametrize("background", [True, False], ids=["writer-process", "in-process"])
def test_log_reads_back_equal_to_the_run(tmp_path, background):
    path = tmp_path / "fig2.mcap"
    sc = scenario.load("paper-fig2", ["duration_s=2.5"])
    run = simulate(sc, sinks=[McapSink(path, background=background)])
    cols, times, meta = decode_independently(path)
    assert len(times) == len(run.log["t"]) == 2500
    np.testing.assert_array_equal(times, np.round(run.log["t"] * 1e9).astype(np.int64))
    for name in STATE_FIELDS:
        np.testing.assert_array_equal(cols[name], run.log[name], err_msg=name)
    assert meta["scenario"]["text"] == sc.text
    resolved = json.loads(meta["parameters"]["resolved"])
    assert resolved["plant"]["m"] == 80.0 and resolved["duration"] == 2.5
    assert {"mujoco", "numpy", "mcap", "protobuf", "segway-mj"} <= set(meta["versions"])
    assert meta["run"]["status"] == "completed"
    with open(path, "rb") as f:
        channels = make_reader(f).get_summary().channels.values()
        (channel,) = [c for c in channels if c.topic == STATE_TOPIC]
    units = json.loads(channel.metadata["units"])
    assert list(units) == list(STATE_FIELDS) and units["tau"] == "N·m"
    ours, _ = read_log(path)
    for name in STATE_FIELDS:
        np.testing.assert_array_equal(ours[name], run.log[name])


def test_encoder_matches_protobuf_for_nan_zero_and_extremes():
    block = {name: np.array([0.0, np.nan, -1e300, 5e-324, 1.5]) for name in STATE_FIELDS}
    block["t"] = np.array([0.0, 0.001, 0.002, 0.003, 0.004])
    fds = descriptor_pb2.FileDescriptorSet.FromString(state_descriptor_set())
    pool = descriptor_pool.DescriptorPool()
    pool.Add(fds.file[0])
    State = message_factory.GetMessageClass(pool.FindMessageTypeByName("segway_mj.State"))
    for i, data in enumerate(encode_rows(block)):
        msg = State.FromString(data)
        for name in STATE_FIELDS:
            np.testing.assert_array_equal(getattr(msg, name), block[name][i])
    # Where no field is 0.0 protobuf writes every field too: the bytes are the same.
    row = {name: float(k + 1) / 3.0 for k, name in enumerate(STATE_FIELDS)}
    assert encode_rows({k: np.array([v]) for k, v in row.items()})[0] == State(
        **row
    ).SerializeToString(deterministic=True)


def test_same_scenario_gives_identical_payload(tmp_path):
    sc = scenario.load("paper-fig7a", ["duration_s=16"])
    payloads = []
    for name in ("a.mcap", "b.mcap"):
        simulate(sc, sinks=[McapSink(tmp_path / name)])
        with open(tmp_path / name, "rb") as f:
            payloads.append(
                [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages()]
            )
    assert sum(topic == STATE_TOPIC for topic, _, _ in payloads[0]) == 16000
    assert payloads[0] == payloads[1]


def test_file_is_finished_when_the_run_diverges(tmp_path):
    path = tmp_path / "fig6b.mcap"
    run = simulate(scenario.load("paper-fig6b"), sinks=[McapSink(path)])
    assert run.status == "diverged"
    cols, _, meta = decode_independently(path)
    assert meta["run"]["status"] == "diverged"
    events = json.loads(meta["run"]["events"])
    assert any(e["kind"] == "torque_diverged" for e in events)
    np.testing.assert_array_equal(cols["theta"], run.log["theta"])


def test_file_is_finished_when_interrupted(tmp_path):
    from segway_mj.controllers import PPC

    class CtrlC(PPC):
        def __call__(self, t, *state):
            if t >= 2.5:
                raise KeyboardInterrupt
            return super().__call__(t, *state)

    path = tmp_path / "stopped.mcap"
    sc = scenario.load("paper-fig2")
    for hook in ("loop", "callback"):
        with pytest.raises(KeyboardInterrupt):
            simulate(sc, controller=CtrlC(), sinks=[McapSink(path)], hook=hook)
        cols, _, meta = decode_independently(path)
        assert meta["run"]["status"] == "interrupted"
        assert len(cols["t"]) == 2500 and cols["t"][-1] == pytest.approx(2.499)


def test_writer_finishes_the_file_when_the_simulation_is_killed(tmp_path):
    """SIGKILL of the simulating process: the writer process keeps every block it was sent."""
    import os
    import signal
    import subprocess
    import sys
    import time

    (tmp_path / "suicide.py").write_text(
        "import os, signal\n"
        "class Kill:\n"
        "    def reset(self, *, control_period):\n"
        "        pass\n"
        "    def __call__(self, t, theta, theta_dot, wheel_angle, wheel_rate):\n"
        "        if t >= 3.5:\n"
        "            os.kill(os.getpid(), signal.SIGKILL)\n"
        "        return 1500.0 * theta + 400.0 * theta_dot + 30.0 * wheel_rate\n",
        encoding="utf-8",
    )
    path = tmp_path / "killed.mcap"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "segway_mj.cli",
            "run",
            "paper-fig6a",
            "--controller",
            "suicide:Kill",
            "--mcap",
            str(path),
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == -signal.SIGKILL
    deadline = time.monotonic() + 20.0
    while True:  # the orphaned writer finishes on its own
        try:
            cols, _, meta = decode_independently(path)
            break
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)
    assert meta["run"]["status"] == "aborted"
    assert len(cols["t"]) == 3000  # every whole simulated second that was handed over
    assert os.path.getsize(path) > 0


KEPT_WRITER = """
import os, signal, sys, time
from pathlib import Path
from segway_mj import scenario
from segway_mj.controllers import PPC
from segway_mj.logs.mcap import writer
from segway_mj.logs.mcap.sink import McapSink
from segway_mj.sim import simulate

def children():
    out = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and int(
                (proc / "stat").read_text().rsplit(")", 1)[1].split()[1]
            ) == os.getpid():
                out.append(int(proc.name))
        except (OSError, IndexError, ValueError):
            pass
    return sorted(out)

class Kill(PPC):
    def __call__(self, t, *state):
        if t >= 1.5:
            os.kill(os.getpid(), signal.SIGKILL)
        return super().__call__(t, *state)

writer.IDLE_WRITER_S = float(sys.argv[1])
sc = scenario.load("paper-fig2", ["duration_s=2"])
simulate(sc, sinks=[McapSink("first.mcap")])
print(*children(), flush=True)
simulate(sc, sinks=[McapSink("second.mcap")])
print(*children(), flush=True)
time.sleep(float(sys.argv[2]))
print(*children(), flush=True)
simulate(sc, controller=Kill(), sinks=[McapSink("killed.mcap")])
"""


def _gone(pid: int) -> bool:
    """Whether process ``pid`` has exited and been reaped (a zombie still has its entry)."""
    import os

    return not os.path.exists(f"/proc/{pid}")


def _wait_for(ok, seconds: float = 20.0) -> None:
    import time

    deadline = time.monotonic() + seconds
    while not ok():
        assert time.monotonic() < deadline
        time.sleep(0.05)


@pytest.mark.parametrize("idle_s", [30.0, 0.2], ids=["kept", "retired-when-idle"])
def test_a_writer_process_kept_between_logs_still_finishes_a_killed_run(tmp_path, idle_s):
    """One writer process serves a process's logs in turn and is retired when idle; the
    writer of a run whose process is SIGKILLed still finishes its log as ``aborted``."""
    import signal
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-c", KEPT_WRITER, str(idle_s), "1.0"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    first, second, later = ([int(p) for p in line.split()] for line in proc.stdout.splitlines())
    assert len(first) == 1 and second == first  # the same writer wrote both logs
    if idle_s < 1.0:
        assert later == []  # retired after idle_s, its exit collected: no zombie
        assert _gone(first[0])
    else:
        assert later == first
    for name in ("first.mcap", "second.mcap"):
        cols, _, meta = decode_independently(tmp_path / name)
        assert meta["run"]["status"] == "completed" and len(cols["t"]) == 2000

    def finished() -> bool:
        try:
            decode_independently(tmp_path / "killed.mcap")
            return True
        except Exception:
            return False

    _wait_for(finished)  # the orphaned writer finishes on its own
    cols, _, meta = decode_independently(tmp_path / "killed.mcap")
    assert meta["run"]["status"] == "aborted"
    assert len(cols["t"]) == 1000  # the whole simulated second that was handed over
    _wait_for(lambda: all(_gone(p) for p in later))  # and then exits


def test_a_kept_writer_process_ends_with_its_process(tmp_path):
    """A process that logged and exits leaves no writer process behind."""
    import subprocess
    import sys

    script = (
        "import os\n"
        "from segway_mj import scenario\n"
        "from segway_mj.logs.mcap.sink import McapSink\n"
        "from segway_mj.sim import simulate\n"
        "simulate(scenario.load('paper-fig2', ['duration_s=1']), sinks=[McapSink('a.mcap')])\n"
        "kids = [p.name for p in __import__('pathlib').Path('/proc').iterdir() if p.name.isdigit()"
        " and (p / 'stat').exists() and int((p / 'stat').read_text().rsplit(')', 1)[1].split()[1])"
        " == os.getpid()]\n"
        "print(*kids)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    (writer,) = (int(p) for p in proc.stdout.split())
    _wait_for(lambda: _gone(writer), 10.0)
    _, _, meta = decode_independently(tmp_path / "a.mcap")
    assert meta["run"]["status"] == "completed"
