"""The Rerun sink a run writes into: its recording, to a file and to a live viewer, block by
block; a failing output is dropped with one warning, and the run goes on."""

from __future__ import annotations

import contextlib
import math
import os
import subprocess
import threading
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from segway_mj.errors import RerunUnavailable
from segway_mj.logs.rerun.layout import TIMELINE, blueprint, event_level, log_styles, panels
from segway_mj.logs.rerun.scene import log_scene, send_pose, send_pose3d
from segway_mj.logs.rerun.viewer import DEFAULT_URL, display_problem, reachable, spawn_viewer
from segway_mj.plant import Part
from segway_mj.scenario import Scenario
from segway_mj.sim import Event

APPLICATION_ID = "segway-mj"
FLUSH_TIMEOUT_S = 10.0  # a stream that takes longer to drain one block is treated as lost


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
            self._guard(stream, 0.0, self._open_file, rec, partial)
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

    def abandon(self) -> None:
        """End every output unfinished (what fed them failed): a file's partial is deleted,
        so no recording gets its final name, and ``rrd`` is set to None."""
        streams, self._streams = self._streams, []
        for stream in streams:
            # Let go on a thread of its own, as a failed stream is: a stuck sink cannot hang.
            done = threading.Thread(target=_let_go, args=(stream.rec,), daemon=True)
            done.start()
            done.join(FLUSH_TIMEOUT_S)
            if done.is_alive():
                rr.unregister_shutdown()
            if stream.partial is not None:
                with contextlib.suppress(OSError):
                    stream.partial.unlink()
        self.rrd = None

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
        log_scene(rec, scenario, self.parts)
        log_styles(rec, scenario, metadata, self.panels)

    def _open_file(self, rec: Any, partial: Path) -> None:
        # The folder may not be there yet (``--rrd new/run.rrd``: checked as one that can be
        # created, not created before).
        partial.parent.mkdir(parents=True, exist_ok=True)
        rec.set_sinks(rr.FileSink(str(partial)))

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
            send_pose3d(rec, times, b)
        else:
            send_pose(rec, times, theta, phi, b["x"], self.r)
        # The path travelled so far, as of the block's end (thinned: bounded however long).
        x = self._trace.x
        rec.set_time(TIMELINE, duration=float(t[-1]))
        if self.world.is3d:
            return  # the 3D path would need y as well: the axle's pose says where it is
        pts = np.column_stack([x, np.zeros(len(x)), np.full(len(x), 0.002)])
        rec.log("world/path", rr.LineStrips3D([pts], colors=[[240, 160, 40]], radii=[0.01]))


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
