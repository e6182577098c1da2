"""Rerun: a run as a recording (live in a viewer or in an .rrd file) with a default layout."""

from __future__ import annotations

import contextlib
import math
import os
import re
import shutil
import socket
import subprocess
import tempfile
import threading
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any
from urllib.parse import urlparse

# Rerun's Rust core prints its own lines on stderr when a file write or a stream fails; the
# sink reports each failure once, as a warning of its own. The filter is read once, when
# rerun is first imported; a RUST_LOG the user set wins.
os.environ.setdefault("RUST_LOG", "off")

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from segway_mj.errors import RerunUnavailable
from segway_mj.plant import Part
from segway_mj.result import STOP_KINDS
from segway_mj.scenario import Scenario
from segway_mj.sim import Event

APPLICATION_ID = "segway-mj"
TIMELINE = "sim_time"
DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"
EVENT_LEVEL = {"z1_envelope_left": "WARN", "z2_envelope_left": "WARN", "interrupted": "WARN"}


def event_level(e: Event) -> str:
    """A run-ending event is an ERROR, a failed verdict or a left envelope a WARN, a report
    (a passed verdict, the estimate's error) INFO."""
    if e.kind in EVENT_LEVEL:
        return EVENT_LEVEL[e.kind]
    if e.kind in STOP_KINDS:
        return "ERROR"
    if e.kind == "verdict":
        return "INFO" if e.detail == "PASS" else "WARN"
    return "INFO"


# (entity, panel title with unit, [(series name, log column, scale)], colours)
_RED, _BLUE, _GREY = [220, 60, 60], [40, 120, 230], [150, 150, 150]
PANELS: list[tuple[str, str, list[tuple[str, str, float]], list[list[int]]]] = [
    (
        "plots/theta",
        "Tilt θ [deg] and ±ρ1 (off the axis while ρ1 is wide: see z1)",
        [
            ("theta", "theta", 180 / math.pi),
            ("+rho1", "rho1", 180 / math.pi),
            ("-rho1", "rho1", -180 / math.pi),
        ],
        [_BLUE, _RED, _RED],
    ),
    (
        "plots/torque",
        "Motor torque τ [N·m]",
        [("tau applied", "tau", 1.0), ("tau commanded", "tau_cmd", 1.0)],
        [[230, 140, 20], _GREY],
    ),
    ("plots/speed", "Speed v [m/s]", [("v", "v", 1.0)], [[40, 170, 90]]),
    ("plots/position", "Position x [m]", [("x", "x", 1.0)], [[150, 90, 200]]),
    ("plots/b", "Control coefficient b(θ) [1/(kg·m²)]", [("b", "b", 1.0)], [[200, 120, 40]]),
    (
        "plots/nussbaum",
        "Nussbaum ζ and N(ζ) [-]",
        [("zeta", "zeta", 1.0), ("N(zeta)", "nussbaum", 1.0)],
        [[90, 90, 220], [220, 90, 160]],
    ),
    (
        "plots/z",
        "Normalised errors z1, z2 [-] (envelope at ±1)",
        [("z1", "z1", 1.0), ("z2", "z2", 1.0)],
        [_BLUE, [40, 170, 170]],
    ),
    ("plots/disturbance", "Disturbance pitch torque [N·m]", [("d", "disturbance", 1.0)], [_GREY]),
]

# Panels of the pipeline's signals, shown when the run has them (sensing on, motors on):
# the true state beside what the sensors measured and what the estimator made of it.
_DEG = 180 / math.pi
Panel = tuple[str, str, list[tuple[str, str, float]], list[list[int]]]
SIGNAL_PANELS: list[Panel] = [
    (
        "plots/estimate/tilt",
        "Tilt: true vs estimated [deg]",
        [("true", "theta", _DEG), ("estimate", "est_theta", _DEG)],
        [_BLUE, [230, 140, 20]],
    ),
    (
        "plots/estimate/rate",
        "Tilt rate: true, gyro, estimated [deg/s]",
        [("true", "theta_dot", _DEG), ("gyro", "gyro", _DEG), ("estimate", "est_theta_dot", _DEG)],
        [_BLUE, _GREY, [230, 140, 20]],
    ),
    (
        "plots/estimate/wheel_rate",
        "Wheel rate: true vs estimated [rad/s]",
        [("true", "wheel_rate", 1.0), ("estimate", "est_wheel_rate", 1.0)],
        [_BLUE, [230, 140, 20]],
    ),
    (
        "plots/motor/torque",
        "Motor torque: commanded vs given [N·m]",
        [("commanded", "motor_tau_cmd", 1.0), ("given", "motor_tau", 1.0)],
        [_GREY, [230, 140, 20]],
    ),
    (
        "plots/motor/electric",
        "Motor current [A] and voltage [V]",
        [("current", "motor_current", 1.0), ("voltage", "motor_voltage", 1.0)],
        [[220, 90, 160], [40, 170, 90]],
    ),
]


def signal_panels(signals: Sequence[str]) -> list[Panel]:
    """The panels of the pipeline's signals that a run with ``signals`` logs."""
    have = {"theta", "theta_dot", "wheel_rate", *signals}
    return [p for p in SIGNAL_PANELS if all(col in have for _, col, _ in p[2])]


VIEWER_HOST = "127.0.0.1"  # a spawned viewer listens here only (Rerun's own default: 0.0.0.0)
VIEWER_START_S = 20.0  # how long a spawned viewer may take to listen
VIEWER_GRACE_S = 1.0  # it listens before it opens its window: time for that to fail
FLUSH_TIMEOUT_S = 10.0  # a stream that takes longer to drain one block is treated as lost


def reachable(url: str, timeout: float = 0.5) -> bool:
    """Whether something accepts TCP connections at the URL's host and port."""
    parsed = urlparse(url)
    try:
        with socket.create_connection(
            (parsed.hostname or "127.0.0.1", parsed.port or 9876), timeout=timeout
        ):
            return True
    except OSError:
        return False


def _unix_answers(path: str) -> bool:
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(0.5)
        try:
            s.connect(path)
            return True
        except OSError:
            return False


def _x_problem(display: str) -> str | None:
    """Why no X server answers at ``display`` (``[HOST]:N[.S]``), or None if one does."""
    m = re.fullmatch(r"(?P<host>.*):(?P<n>\d+)(?:\.\d+)?", display)
    if m is None:
        return f"DISPLAY={display} is not [HOST]:N"
    host, n = m["host"], int(m["n"])
    if host.startswith("/"):  # macOS XQuartz: DISPLAY is the socket's path
        return None if _unix_answers(display) else f"DISPLAY={display}: no X server there"
    if host in ("", "unix"):
        path = f"/tmp/.X11-unix/X{n}"
        # Linux X servers also listen in the abstract namespace, which Xlib tries first.
        if _unix_answers("\0" + path) or _unix_answers(path):
            return None
        return f"DISPLAY={display}: no X server at {path}"
    if reachable(f"x11://{host.removeprefix('tcp/')}:{6000 + n}"):
        return None
    return f"DISPLAY={display}: no X server at {host}:{6000 + n}"


def display_problem(env: Mapping[str, str] | None = None) -> str | None:
    """Why no window can be opened here, or None if an X server or a Wayland compositor answers.

    Connecting to the display's socket takes a millisecond; a viewer started without one
    fails only after its own start-up, and Rerun's ``spawn`` then waits for it in vain.
    """
    env = os.environ if env is None else env
    x, wayland = env.get("DISPLAY", ""), env.get("WAYLAND_DISPLAY", "")
    if not x and not wayland:
        return "DISPLAY and WAYLAND_DISPLAY are not set"
    problems = []
    if wayland:  # the viewer's window library tries Wayland first, then X
        path = os.path.join(env.get("XDG_RUNTIME_DIR", ""), wayland)  # an absolute name wins
        if _unix_answers(path):
            return None
        problems.append(f"WAYLAND_DISPLAY={wayland}: no compositor at {path}")
    if x:
        problem = _x_problem(x)
        if problem is None:
            return None
        problems.append(problem)
    return "; ".join(problems)


def viewer_binary() -> str:
    """The Rerun viewer's executable: the one in rerun-sdk's wheel, else ``rerun`` on PATH."""
    try:
        import rerun_cli

        exe = os.path.join(os.path.dirname(rerun_cli.__file__), "rerun")
        if os.access(exe, os.X_OK):
            return exe
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found is None:
        raise RerunUnavailable("no Rerun viewer executable (pip install rerun-sdk)")
    return found


def _exit_reason(proc: subprocess.Popen[bytes], log: IO[bytes]) -> str:
    """The viewer's exit code and its last error line, from the log it wrote."""
    log.seek(0)
    lines = re.sub(rb"\x1b\[[0-9;]*m", b"", log.read()).decode(errors="replace").splitlines()
    errors = [line for line in lines if "error" in line.lower()]
    last = (errors or lines or ["no output"])[-1].strip()
    return f"exit code {proc.returncode}: {last[:200]}"


def spawn_viewer(url: str, *, timeout: float = VIEWER_START_S) -> subprocess.Popen[bytes]:
    """Start a Rerun viewer listening on 127.0.0.1 at ``url``'s port; return once it accepts
    connections and has kept running while it opened its window.

    The viewer runs in a session of its own, so it stays open after the run (and a Ctrl-C of
    the run does not close it). ``rr.spawn`` cannot be told a bind address (its viewer
    listens on every interface), hence the executable is started here. Raises
    ``RerunUnavailable`` with the reason if the viewer exits or never listens.
    """
    port = urlparse(url).port or 9876
    log = tempfile.TemporaryFile()  # the viewer's chatter: read only to say why it failed
    cmd = [viewer_binary(), "--bind", VIEWER_HOST, "--port", str(port), "--expect-data-soon"]
    proc = subprocess.Popen(
        cmd,
        stdin=subprocess.DEVNULL,
        stdout=log,
        stderr=log,
        env={**os.environ, "RERUN_APP_ONLY": "true"},  # as rr.spawn: no analytics prompt
        start_new_session=True,
    )
    deadline = time.monotonic() + timeout
    try:
        while not reachable(url, timeout=0.2):
            if proc.poll() is not None:
                raise RerunUnavailable(f"the Rerun viewer exited ({_exit_reason(proc, log)})")
            if time.monotonic() > deadline:
                proc.kill()
                proc.wait()
                raise RerunUnavailable(f"the Rerun viewer did not listen at {url} in {timeout:g} s")
            time.sleep(0.05)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=VIEWER_GRACE_S)
            raise RerunUnavailable(f"the Rerun viewer exited ({_exit_reason(proc, log)})")
    finally:
        log.close()  # the viewer keeps its own handle to the (unnamed) file
    return proc


WORLD_PANELS: list[tuple[str, str, list[tuple[str, str, float]], list[list[int]]]] = [
    (
        "plots/normal",
        "Wheel normal force [N] (0: off the ground)",
        [("left", "normal_left", 1.0), ("right", "normal_right", 1.0)],
        [_BLUE, [230, 140, 20]],
    ),
    (
        "plots/slip",
        "Wheel slip: surface minus ground speed [m/s]",
        [("left", "slip_left", 1.0), ("right", "slip_right", 1.0)],
        [_BLUE, [230, 140, 20]],
    ),
    (
        "plots/heading",
        "Yaw and roll [deg]",
        [("yaw", "yaw", 180 / math.pi), ("roll", "roll", 180 / math.pi)],
        [[150, 90, 200], _RED],
    ),
]
"""The 3D model's panels, added to :data:`PANELS` when the run has them."""


def panels(
    scenario: Scenario,
) -> list[tuple[str, str, list[tuple[str, str, float]], list[list[int]]]]:
    """The plot panels of ``scenario``'s run: the state's, the 3D world's on the 3D model,
    then those of the sensors, the estimate and the motors when the run has them."""
    world = WORLD_PANELS if scenario.world.is3d else []
    return [*PANELS, *world, *signal_panels(_signals(scenario))]


def blueprint(scenario: Scenario) -> rrb.Blueprint:
    """The default layout: the Segway in 3D and the events beside one panel per quantity
    (with panels for the sensors, the estimate and the motors when the run has them)."""
    span = max(3.0 * abs(math.degrees(scenario.initial.theta)), 10.0)
    views = []
    for entity, title, _series, _colors in panels(scenario):
        axis = rrb.ScalarAxis(range=(-span, span)) if entity == "plots/theta" else None
        views.append(rrb.TimeSeriesView(name=title, origin=f"/{entity}", axis_y=axis))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    name="Segway (side view, following along x; m)",
                    # The view's frame moves with the axle along x (not with the tilt), so
                    # the camera follows the Segway while the ground and path pass by.
                    origin="/world/track",
                    contents="/world/**",
                    line_grid=rrb.LineGrid3D(visible=True, spacing=0.5),
                    eye_controls=rrb.EyeControls3D(
                        position=[2.0, -6.5, 2.2],
                        look_target=[0.0, 0.0, 0.9],
                        eye_up=[0.0, 0.0, 1.0],
                    ),
                ),
                rrb.TextLogView(name="Events", origin="/events"),
                row_shares=[4, 1],
            ),
            rrb.Grid(*views, grid_columns=2),
            column_shares=[2, 3],
        ),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
        collapse_panels=True,
    )


def _signals(scenario: Scenario) -> tuple[str, ...]:
    from segway_mj.native.workspace import pipeline_for

    return tuple(pipeline_for(scenario).signals)


def _xyzw(wxyz: Sequence[float]) -> list[float]:
    """MuJoCo quaternions are w-first, Rerun's w-last: the one place they meet."""
    w, x, y, z = wxyz
    return [x, y, z, w]


@dataclass
class _Stream:
    """One recording the sink feeds: a file (written under ``partial``) or a live viewer."""

    rec: Any
    every: int
    target: str  # the final file name or the viewer's URL, for messages
    partial: Path | None = None  # a file's name while it is written; renamed at the end


class RerunSink:
    """Sends a run to Rerun: a file (``rrd``), a viewer it starts (``spawn``), or one at ``url``.

    Live streams get every ``every``-th row (a viewer cannot show 1 kHz anyway); the file keeps
    every row. With ``realtime`` the run is paced to wall-clock time while a live stream is
    open. Each series goes out with ``send_columns``, one call per block and entity.

    A failing output never ends the run: a viewer that goes away, or a file that cannot be
    written (a full disk), is one call of ``warn`` and that output is dropped. The file is
    written as ``NAME.partial`` and renamed to ``rrd`` only once finished; a dropped one is
    deleted and ``rrd`` set to None.
    """

    def __init__(
        self,
        *,
        rrd: str | Path | None = None,
        spawn: bool = False,
        url: str | None = None,
        realtime: bool = False,
        every: int = 1,
        warn: Callable[[str], None] | None = None,
    ) -> None:
        self.rrd = Path(rrd) if rrd is not None else None
        self.spawn, self.url, self.realtime = spawn, url, realtime
        self.every = max(1, int(every))
        self.warn = warn or (lambda message: warnings.warn(message, RuntimeWarning, stacklevel=3))
        self.viewer: subprocess.Popen[bytes] | None = None  # the viewer ``spawn`` started
        self.parts: list[Part] = []
        self.r = 0.0
        self._streams: list[_Stream] = []
        self._trace = _Trace()
        self._t0 = 0.0

    # -- Sink protocol

    def open(self, scenario: Scenario, metadata: dict[str, str]) -> None:
        from segway_mj.plant import parts_of

        # Drawn to the compiled model's dimensions, overrides included.
        self.world = scenario.world
        if self.world.is3d:
            from segway_mj.logs.draw import parts3d

            self.parts = parts3d(scenario)
        else:
            self.parts = list(parts_of(scenario.plant))
        self.panels = panels(scenario)
        self.r = scenario.plant.r
        recording_id = f"{scenario.name}-{metadata.get('controller', '')}-{time.time_ns()}"
        if self.spawn or self.url:
            url = self.url or DEFAULT_URL
            if self.spawn and not reachable(url):
                problem = display_problem()
                if problem is not None:
                    raise RerunUnavailable(f"no display to open a Rerun viewer on ({problem})")
                self.viewer = spawn_viewer(url)
            if not reachable(url):  # checked first: a gRPC sink to nobody blocks for seconds
                raise RerunUnavailable(f"no Rerun viewer is listening at {url}")
            live = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
            live.set_sinks(rr.GrpcSink(url))  # this stream's own, not the global recording's
            self._streams.append(_Stream(live, self.every, url))
        if self.rrd is not None:
            partial = self.rrd.with_name(self.rrd.name + ".partial")
            rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
            stream = _Stream(rec, 1, str(self.rrd), partial)
            self._streams.append(stream)
            self._guard(stream, 0.0, rec.set_sinks, rr.FileSink(str(partial)))
        for stream in list(self._streams):
            self._guard(stream, 0.0, self._start, stream.rec, scenario, metadata)
        self._t0 = time.monotonic()

    def write(self, block: dict[str, np.ndarray]) -> None:
        t0 = float(block["t"][0]) if len(block["t"]) else 0.0
        if self.realtime and any(s.partial is None for s in self._streams):
            ahead = t0 - (time.monotonic() - self._t0)  # wait for the block's first sample
            if ahead > 0:
                time.sleep(ahead)
        self._trace.add(block["t"], block["x"], block["theta"])
        for stream in list(self._streams):
            # Flushed per block: a lost viewer or a full disk shows here, not only at the end.
            self._guard(stream, t0, self._send_block, stream, block)

    def close(self, status: str, events: Sequence[Event]) -> None:
        end = max([self._trace.last_t, *(e.t for e in events)])
        for stream in list(self._streams):
            if self._guard(stream, end, self._finish, stream.rec, status, events):
                self._guard(stream, end, self._rename, stream)
        self._streams = []

    # -- failures

    def _guard(self, stream: _Stream, t: float, action: Callable[..., object], *args: Any) -> bool:
        """``action(*args)`` for ``stream``; if it fails, warn once and drop the stream."""
        if stream not in self._streams:
            return False
        try:
            action(*args)
            return True
        except (RuntimeError, OSError) as exc:
            self._drop(stream, t, exc)
            return False

    def _drop(self, stream: _Stream, t: float, exc: BaseException) -> None:
        self._streams.remove(stream)
        # A sink that failed (its file's disk full) can block disconnect() for good, and
        # Rerun's exit handler with it: it is let go on a thread of its own, and the exit
        # handler is dropped (the other streams are finished explicitly in close()).
        threading.Thread(target=_let_go, args=(stream.rec,), daemon=True).start()
        rr.unregister_shutdown()
        if stream.partial is None:
            reason = str(exc).split(", uri: ")[0]  # Rerun repeats the URL named here
            self.warn(
                f"lost the Rerun viewer at {stream.target} at t = {t:.2f} s ({reason}); "
                "the run goes on without it"
            )
            return
        reason = str(exc)
        with contextlib.suppress(OSError):
            fs = os.statvfs(stream.partial.parent)
            if fs.f_bavail * fs.f_frsize < 1 << 20:  # Rerun's error names only its thread
                reason = "no space left on device"
        with contextlib.suppress(OSError):
            stream.partial.unlink()
        self.rrd = None
        self.warn(
            f"cannot write the Rerun recording {stream.target} at t = {t:.2f} s ({reason}); "
            "it is not kept, the run goes on without it"
        )

    # -- what goes out

    def _start(self, rec: Any, scenario: Scenario, metadata: dict[str, str]) -> None:
        rec.send_blueprint(blueprint(scenario), make_active=True, make_default=True)
        self._log_static(rec, scenario, metadata)

    def _send_block(self, stream: _Stream, block: dict[str, np.ndarray]) -> None:
        every = stream.every
        self._send(stream.rec, {k: v[::every] for k, v in block.items()} if every > 1 else block)
        stream.rec.flush(timeout_sec=FLUSH_TIMEOUT_S)

    def _rename(self, stream: _Stream) -> None:
        # After ``disconnect`` the file is complete: only now does it get its final name.
        if stream.partial is not None and self.rrd is not None:
            os.replace(stream.partial, self.rrd)

    def _finish(self, rec: Any, status: str, events: Sequence[Event]) -> None:
        for e in events:
            rec.set_time(TIMELINE, duration=e.t)
            rec.log("events", rr.TextLog(f"{e.kind}: {e.detail}", level=event_level(e)))
            rec.log("plots/theta/events", rr.Scalars(self._theta_at(e.t)))
        if self._trace.rows:  # the run's last row, or its last event if that came later
            rec.set_time(TIMELINE, duration=max([self._trace.last_t, *(e.t for e in events)]))
        level = "INFO" if status == "completed" else "ERROR"
        rec.log("events", rr.TextLog(f"run {status}", level=level))
        rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        rec.disconnect()

    # -- helpers

    def _theta_at(self, t: float) -> float:
        """θ in degrees at time t (the marker's height in the tilt panel)."""
        tr = self._trace
        return math.degrees(float(np.interp(t, tr.t, tr.theta))) if tr.rows else 0.0

    def _log_static(self, rec: Any, scenario: Scenario, metadata: dict[str, str]) -> None:
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log(
            "world/ground",
            rr.Boxes3D(
                centers=[[0.0, 0.0, -0.005]],
                half_sizes=[[50.0, 1.0, 0.005]],
                colors=[[90, 100, 110]],
                fill_mode="solid",
            ),
            static=True,
        )
        if self.world.is3d:
            self._log_terrain(rec, scenario)
        for part in self.parts:
            # Planar: chassis and wheel; 3D: chassis, rider, wheel_left, wheel_right.
            path = (
                "world/track/segway"
                if part.body == "chassis"
                else f"world/track/segway/{part.body}"
            )
            color = [int(255 * c) for c in part.rgba]
            shape: Any
            if part.kind in ("capsule", "sphere"):
                shape = _round_part(part, color)
            elif part.kind == "box":
                shape = rr.Boxes3D(
                    centers=[part.pos],
                    half_sizes=[part.size],
                    quaternions=[_xyzw(part.quat)],
                    colors=[color],
                    fill_mode="solid",
                )
            else:
                shape = rr.Cylinders3D(
                    centers=[part.pos],
                    radii=[part.size[0]],
                    lengths=[2 * part.size[1]],
                    quaternions=[_xyzw(part.quat)],
                    colors=[color],
                    fill_mode="solid",
                )
            rec.log(f"{path}/{part.name}", shape, static=True)
        for entity, _title, series, colors in self.panels:
            # MinMax: a zoomed-out plot keeps the peaks (the default average hides them).
            lines = rr.SeriesLines(
                names=[s[0] for s in series], colors=colors, aggregation_policy="minmax"
            )
            rec.log(entity, lines, static=True)
        rec.log(
            "plots/theta/events",
            rr.SeriesPoints(
                names="event", colors=[[255, 0, 255]], markers="diamond", marker_sizes=10.0
            ),
            static=True,
        )
        rec.log(
            "plots/z/bounds", rr.SeriesLines(names=["+1", "-1"], colors=[_RED, _RED]), static=True
        )
        rec.log(
            "run",
            rr.TextDocument(
                f"# {scenario.name}\n\n{scenario.description}\n\ncontroller: "
                f"{metadata.get('controller', scenario.controller.type)}\n",
                media_type="text/markdown",
            ),
            static=True,
        )

    def _send(self, rec: Any, b: dict[str, np.ndarray]) -> None:
        t = b["t"]
        if len(t) == 0:
            return
        times = [rr.TimeColumn(TIMELINE, duration=t)]
        for entity, _title, series, _colors in self.panels:
            values = np.column_stack([b[col] * scale for _, col, scale in series])
            if np.all(np.isnan(values)):
                continue  # a law without these internals (LQR): no empty panel lines
            rec.send_columns(entity, indexes=times, columns=rr.Scalars.columns(scalars=values))
        if not np.all(np.isnan(b["z1"])):
            ones = np.ones(len(t))
            rec.send_columns(
                "plots/z/bounds",
                indexes=times,
                columns=rr.Scalars.columns(scalars=np.column_stack([ones, -ones])),
            )
        theta, phi = b["theta"], b["wheel_angle"] - b["theta"]
        if self.world.is3d:
            self._send_pose3d(rec, times, b)
        else:
            self._send_pose(rec, times, theta, phi, b["x"])
        # The path travelled so far, as of the block's end (thinned: bounded however long).
        x = self._trace.x
        rec.set_time(TIMELINE, duration=float(t[-1]))
        if self.world.is3d:
            return  # the 3D path would need y as well: the axle's pose says where it is
        pts = np.column_stack([x, np.zeros(len(x)), np.full(len(x), 0.002)])
        rec.log("world/path", rr.LineStrips3D([pts], colors=[[240, 160, 40]], radii=[0.01]))

    def _send_pose(
        self, rec: Any, times: Any, theta: np.ndarray, phi: np.ndarray, xs: np.ndarray
    ) -> None:
        """The planar model's pose: along x, pitched, the wheel turned."""
        n = len(theta)
        zeros = np.zeros(n)
        rec.send_columns(
            "world/track",
            indexes=times,
            columns=rr.Transform3D.columns(translation=np.column_stack([xs, zeros, zeros])),
        )
        rec.send_columns(
            "world/track/segway",
            indexes=times,
            columns=rr.Transform3D.columns(
                translation=np.column_stack([zeros, zeros, np.full(n, self.r)]),
                quaternion=np.column_stack([zeros, np.sin(theta / 2), zeros, np.cos(theta / 2)]),
            ),
        )
        rec.send_columns(
            "world/track/segway/wheel",
            indexes=times,
            columns=rr.Transform3D.columns(
                quaternion=np.column_stack([zeros, np.sin(phi / 2), zeros, np.cos(phi / 2)]),
            ),
        )

    def _send_pose3d(self, rec: Any, times: Any, b: dict[str, np.ndarray]) -> None:
        """The 3D model's pose: the axle where it is, the chassis turned by yaw, pitch and
        roll (z-y-x), the wheels by their mean angle, the rider by the lean."""
        n = len(b["t"])
        zeros = np.zeros(n)
        rec.send_columns(
            "world/track",
            indexes=times,
            columns=rr.Transform3D.columns(
                translation=np.column_stack([b["pos_x"], b["pos_y"], zeros])
            ),
        )
        from segway_mj.logs.draw import RIDER_HINGE, chassis_quaternion

        xyzw = chassis_quaternion(b["yaw"], b["theta"], b["roll"])
        rec.send_columns(
            "world/track/segway",
            indexes=times,
            columns=rr.Transform3D.columns(
                translation=np.column_stack([zeros, zeros, b["pos_z"]]), quaternion=xyzw
            ),
        )
        phi, lean = b["wheel_angle"] - b["theta"], b["lean"]
        # A turn about the y axis (the axle) or about the rider's hinge at (0, 0, h) above it.
        for entity, angle, h in (
            ("wheel_left", phi, 0.0), ("wheel_right", phi, 0.0), ("rider", lean, RIDER_HINGE)
        ):  # fmt: skip
            shift = np.column_stack([-h * np.sin(angle), zeros, h - h * np.cos(angle)])
            rec.send_columns(
                f"world/track/segway/{entity}",
                indexes=times,
                columns=rr.Transform3D.columns(
                    translation=shift,
                    quaternion=np.column_stack(
                        [zeros, np.sin(angle / 2), zeros, np.cos(angle / 2)]
                    ),
                ),
            )

    def _log_terrain(self, rec: Any, scenario: Scenario) -> None:
        """The 3D model's ground: patches, steps, the slope, the bumps' height field."""
        from segway_mj.logs.draw import terrain

        ground = terrain(scenario)
        for name, centre, half, quat, rgba in ground.boxes:
            rec.log(
                f"world/terrain/{name}",
                rr.Boxes3D(
                    centers=[centre],
                    half_sizes=[half],
                    quaternions=[_xyzw(quat)],
                    colors=[[int(255 * c) for c in rgba]],
                    fill_mode="solid",
                ),
                static=True,
            )
        # Each push as an arrow over its window, at its point on the upright Segway (in the
        # axle's frame, which follows the Segway but does not tilt: the force's direction is
        # the world's), 1 m per 500 N.
        for i, push in enumerate(scenario.world.options.pushes):
            entity = f"world/track/push_{i}"
            tip = np.asarray(push.force, dtype=float) / 500.0
            origin = np.array([0.0, push.lateral, self.r + push.height]) - tip
            rec.set_time(TIMELINE, duration=push.t_start)
            rec.log(entity, rr.Arrows3D(origins=[origin], vectors=[tip], colors=[[230, 40, 40]]))
            rec.set_time(TIMELINE, duration=push.t_end)
            rec.log(entity, rr.Clear(recursive=False))
        rec.reset_time()
        if len(ground.triangles):
            rec.log(
                "world/terrain/bumps",
                rr.Mesh3D(
                    vertex_positions=ground.vertices,
                    triangle_indices=ground.triangles,
                    albedo_factor=[115, 100, 75],
                ),
                static=True,
            )


def _round_part(part: Any, color: list[int]) -> Any:
    """A capsule (MuJoCo: radius, half length along the geom's z) or a sphere."""
    if part.kind == "sphere":
        return rr.Ellipsoids3D(
            centers=[part.pos], half_sizes=[[part.size[0]] * 3], colors=[color], fill_mode="solid"
        )
    w, x, y, z = part.quat
    axis = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    start = np.asarray(part.pos) - part.size[1] * axis  # Rerun's capsule starts at its end
    return rr.Capsules3D(
        lengths=[2 * part.size[1]],
        radii=[part.size[0]],
        translations=[start],
        quaternions=[_xyzw(part.quat)],
        colors=[color],
    )


def _let_go(rec: Any) -> None:
    with contextlib.suppress(Exception):
        rec.disconnect()


class _Trace:
    """t, x and θ of the run so far, thinned to at most ``LIMIT`` points however long the
    run (every second point is dropped, and the stride doubled, when it fills): what the
    path drawing and the event markers need, in bounded memory."""

    LIMIT = 4096

    def __init__(self) -> None:
        self.t = self.x = self.theta = np.zeros(0)
        self.stride = 1
        self.rows = 0
        self.last_t = 0.0

    def add(self, t: np.ndarray, x: np.ndarray, theta: np.ndarray) -> None:
        if not len(t):
            return
        first = (-self.rows) % self.stride  # keep the stride across blocks
        self.t = np.concatenate([self.t, t[first :: self.stride]])
        self.x = np.concatenate([self.x, x[first :: self.stride]])
        self.theta = np.concatenate([self.theta, theta[first :: self.stride]])
        self.rows += len(t)
        self.last_t = float(t[-1])
        while len(self.t) > self.LIMIT:
            self.t, self.x, self.theta = self.t[::2], self.x[::2], self.theta[::2]
            self.stride *= 2
