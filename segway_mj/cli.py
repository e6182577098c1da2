"""The ``segway-mj`` command line: list, run and check scenarios; replay and recover logs."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import os
import signal
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, NoReturn

from segway_mj import scenario as scenario_mod
from segway_mj import signals
from segway_mj.controllers.base import ControllerLoadError
from segway_mj.controllers.catalog import LAWS
from segway_mj.errors import ControllerError, LogError, RerunUnavailable
from segway_mj.outputs import atomic_output
from segway_mj.scenario import Scenario, ScenarioError
from segway_mj.versions import describe

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


def one_line(text: object) -> str:
    """``text`` as one line of printable characters: a newline, a carriage return or a
    terminal escape in a value the user gave (a --set string, a file name) is shown escaped,
    so that an error stays one line and cannot rewrite the terminal."""
    s = str(text)
    if s.isprintable():
        return s
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in s)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2, as for every bad input
        line = one_line(f"{message} (see {self.prog} --help)")
        self.exit(EXIT_BAD_INPUT, f"segway-mj: error: {line}\n")


class _Version(argparse.Action):
    """``--version``: this project's and the engine's versions, on one line (argparse's own
    action would wrap it to the terminal's width)."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, *_: Any) -> None:
        print(describe())
        parser.exit(EXIT_OK)


def _build_parser() -> argparse.ArgumentParser:
    ap = _Parser(
        prog="segway-mj",
        description="MuJoCo testbed for Segway balancing controllers (Kim & Park 2016).",
    )
    ap.add_argument("--version", action=_Version, help="print the versions and exit")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sub.add_parser("list", help="list the scenarios: name, tags, description")

    def set_file_option(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--set-file",
            dest="set_files",
            action="append",
            default=[],
            type=Path,
            metavar="OVERLAY.toml",
            help="apply a file of scenario tables, e.g. the gains `segway-mj tune` wrote "
            "(before any --set)",
        )

    def scenario_options(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--controller",
            metavar="|".join(LAWS) + "|MODULE:CLASS",
            help="run this controller instead of the scenario's",
        )
        p.add_argument(
            "--set",
            dest="overrides",
            action="append",
            default=[],
            metavar="KEY=VALUE",
            help="override a scenario key, e.g. plant.m=40 or controller.ppc.zeta0=1",
        )
        set_file_option(p)
        p.add_argument(
            "--hook",
            choices=("loop", "callback"),
            default="loop",
            help="call the controller from a Python step loop (default) or from "
            "MuJoCo's mjcb_control; both give identical runs",
        )

    def rerun_options(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--rerun",
            type=_rerun_mode,
            metavar="spawn[=URL]|connect[=URL]",
            help="stream to a Rerun viewer: start one (listening on 127.0.0.1 only), or "
            f"connect to one over gRPC (default URL {DEFAULT_RERUN_URL})",
        )
        p.add_argument("--rrd", type=Path, metavar="PATH", help="save a Rerun recording file")
        p.add_argument(
            "--realtime", action="store_true", help="pace the --rerun stream to wall-clock time"
        )
        p.add_argument(
            "--rerun-every",
            type=int,
            metavar="N",
            help="stream every N-th control step live (default: about 100 per simulated "
            "second); a .rrd file keeps every step",
        )

    run = sub.add_parser("run", help="run one scenario, log it to MCAP, print a summary")
    run.add_argument("scenario", metavar="NAME|FILE.toml")
    scenario_options(run)
    run.add_argument(
        "--mcap",
        type=Path,
        metavar="PATH",
        help="MCAP log path (default: OUT/NAME-CONTROLLER.mcap)",
    )
    run.add_argument(
        "--out",
        type=Path,
        default=Path("runs"),
        metavar="DIR",
        help="folder for the log (default: ./runs)",
    )
    run.add_argument("--no-log", action="store_true", help="do not write an MCAP log")
    rerun_options(run)

    replay = sub.add_parser(
        "replay", help="put a logged run (MCAP) into Rerun with the same layout as a live run"
    )
    replay.add_argument("log", type=Path, metavar="RUN.mcap")
    rerun_options(replay)

    figures = sub.add_parser(
        "figures", help="run what the paper's Figs. 2-7 need and draw them (PNG), with a report"
    )
    figures.add_argument(
        "--out",
        type=Path,
        default=Path("figures"),
        metavar="DIR",
        help="folder for the PNGs (default: ./figures)",
    )
    figures.add_argument(
        "--report",
        type=Path,
        nargs="?",
        const=Path("reproduction.md"),
        metavar="PATH",
        help="also write the reproduction report (default PATH: ./reproduction.md)",
    )
    figures.add_argument(
        "--fast", action="store_true", help="shortened runs (5 s, 17 s for Fig. 7): a quick look"
    )

    sweep = sub.add_parser(
        "sweep", help="run a base scenario over a grid or samples of keys; results to Parquet"
    )
    sweep.add_argument(
        "spec", metavar="SPEC.toml|NAME", help="a sweep file, or a name from scenarios/sweeps/"
    )
    sweep.add_argument(
        "-o",
        "--output",
        type=Path,
        metavar="RESULTS.parquet",
        help="results file (default: ./runs/NAME.parquet); an existing one is resumed",
    )
    sweep.add_argument(
        "--workers",
        type=int,
        default=0,
        metavar="N",
        help="processes (default 0: one per core; 1: sequential, in this process)",
    )
    sweep.add_argument(
        "--cluster",
        metavar="tcp://HOST:PORT",
        help="send chunks of runs to a Dask distributed scheduler",
    )
    sweep.add_argument(
        "--plot",
        metavar="MAP.png",
        help="draw outcome and settle-time maps over two swept keys (the suffix names the "
        "format: png, pdf, svg...; a folder gets NAME.png)",
    )
    set_file_option(sweep)
    sweep.add_argument("--x", dest="plot_x", metavar="KEY", help="the map's x axis")
    sweep.add_argument("--y", dest="plot_y", metavar="KEY", help="the map's y axis")

    recover = sub.add_parser(
        "recover", help="salvage an MCAP log whose writer was killed into a finished file"
    )
    recover.add_argument("broken", type=Path, metavar="BROKEN.mcap")
    recover.add_argument("-o", "--output", type=Path, required=True, metavar="FIXED.mcap")

    league = sub.add_parser(
        "league",
        help="score controllers on one suite of scenarios: Markdown table, PNG, Parquet",
    )
    league.add_argument("--suite", default="paper", metavar="NAME|FILE.toml", help="default: paper")
    league.add_argument(
        "--controllers",
        default=",".join(LAWS),
        metavar="A,B,...",
        help="built-in laws, MODULE:CLASS or tuned-gains OVERLAY.toml (default: every "
        "built-in law)",
    )
    league.add_argument(
        "-o",
        "--output",
        type=Path,
        metavar="RESULTS.parquet",
        help="results file (default: ./runs/league-SUITE.parquet); an existing one is resumed",
    )
    league.add_argument("--markdown", type=Path, metavar="TABLE.md", help="write the table")
    league.add_argument("--plot", type=Path, metavar="LEAGUE.png", help="draw the metrics")
    league.add_argument(
        "--roa",
        type=Path,
        metavar="ROA.png",
        help="also map the region of attraction (a 17 x 9 grid of starts per controller)",
    )
    league.add_argument(
        "--margins",
        action="store_true",
        help="also find each controller's largest tilt, pulse and rider by bisection",
    )
    league.add_argument(
        "--workers",
        type=int,
        default=0,
        metavar="N",
        help="processes (default 0: one per core; 1: in this process)",
    )
    league.add_argument(
        "--cluster",
        metavar="tcp://HOST:PORT",
        help="send the runs to a Dask distributed scheduler (the optional tables stay local)",
    )

    analyze = sub.add_parser(
        "analyze",
        help="a linear law's loop on a scenario's plant: poles, margins, Bode plot",
    )
    analyze.add_argument("scenario", metavar="NAME|FILE.toml")
    scenario_options(analyze)
    analyze.add_argument("--plot", type=Path, metavar="BODE.png", help="draw the loop's Bode plot")

    tune = sub.add_parser(
        "tune",
        help="tune a law's gains with Optuna on a suite's league score; writes an overlay",
    )
    tune.add_argument("controller", metavar="|".join(LAWS))
    tune.add_argument("--suite", default="paper", metavar="NAME|FILE.toml", help="default: paper")
    tune.add_argument(
        "--trials", type=int, required=True, metavar="N", help="finished trials the study holds"
    )
    tune.add_argument(
        "--storage",
        default="sqlite:///study.db",
        metavar="URL",
        help="Optuna storage: an SQLAlchemy URL (default sqlite:///study.db); an existing "
        "study is resumed",
    )
    tune.add_argument("--study", metavar="NAME", help="study name (default CONTROLLER-SUITE)")
    tune.add_argument("--sampler", choices=("tpe", "cmaes"), default="tpe")
    tune.add_argument("--seed", type=int, default=0)
    tune.add_argument(
        "-o",
        "--output",
        type=Path,
        metavar="TUNED.toml",
        help="the best gains as an overlay for --set-file and league (default: "
        "tuned-CONTROLLER.toml)",
    )
    tune.add_argument("--workers", type=int, default=0, metavar="N", help="default: one per core")
    tune.add_argument(
        "--cluster",
        metavar="tcp://HOST:PORT",
        help="run each trial's runs on a Dask distributed scheduler (trials stay in order)",
    )

    check = sub.add_parser(
        "check",
        help="run scenarios headless and check their [expect]; "
        "exit 0 if all pass, 1 if any fails, 2 on bad input",
    )
    check.add_argument(
        "scenarios", nargs="*", metavar="NAME|FILE.toml", help="default: every scenario tagged 'ci'"
    )
    check.add_argument(
        "--ensemble",
        type=_ensemble_size,
        metavar="N",
        help="run N seeded copies of each scenario (initial tilt + k·1e-9 rad, the height "
        "field's seed + k) and print the share that passes; the verdict holds if the share "
        "reaches [expect] min_pass_share (default: the scenario's [expect] ensemble)",
    )
    scenario_options(check)
    return ap


def _ensemble_size(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if not 1 <= n <= scenario_mod.MAX_ENSEMBLE:
        raise argparse.ArgumentTypeError(
            f"must be between 1 and {scenario_mod.MAX_ENSEMBLE}, got {n}"
        )
    return n


def main(argv: Sequence[str] | None = None) -> int:
    args = _build_parser().parse_args(argv)
    # SIGTERM and SIGHUP stop a run as Ctrl-C does: status interrupted, logs finished.
    previous = signals.install()
    mujoco_log = _quiet_mujoco()
    try:
        return _dispatch(args)
    except KeyboardInterrupt as exc:
        code, name = signals.exit_code(exc)
        print(f"segway-mj: interrupted ({name}); logs written so far are finished", file=sys.stderr)
        return code
    finally:
        mujoco_log.set()
        signals.restore(previous)


def _quiet_mujoco() -> Any:
    """Turn MuJoCo's own warning output off (its lines on stderr and the MUJOCO_LOG.TXT it
    would leave in the current folder): a run ends at the step MuJoCo warns, and its verdict
    names the warning. Returns the previous setting, to restore. Processes forked for a
    sweep inherit it."""
    import mujoco

    previous = mujoco.MjLogConfig.get()
    quiet = mujoco.MjLogConfig.get()
    quiet.logto_console = False
    quiet.logto_file = False
    quiet.set()
    return previous


def _dispatch(args: argparse.Namespace) -> int:
    try:
        if args.command == "list":
            return _list()
        if args.command == "run":
            return _run(args)
        if args.command == "replay":
            return _replay(args)
        if args.command == "recover":
            return _recover(args)
        if args.command == "figures":
            return _figures(args)
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "league":
            return _league(args)
        if args.command == "tune":
            return _tune(args)
        if args.command == "analyze":
            return _analyze(args)
        return _check(args)
    except (ScenarioError, ControllerLoadError, LogError, RerunUnavailable) as exc:
        # RerunUnavailable: a viewer that went away between the check and the run.
        print(f"segway-mj: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ControllerError as exc:
        kept = f" (the log up to then is finished in {exc.log})" if exc.log else ""
        print(f"segway-mj: error: {one_line(f'controller: {exc}{kept}')}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # `segway-mj list | head`: the reader left, nothing went wrong
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except OSError as exc:  # an output that could not be written (a full disk, ...)
        where = f"{exc.filename}: " if exc.filename else ""
        line = one_line(f"{where}cannot write: {exc.strerror or exc}")
        print(f"segway-mj: error: {line}", file=sys.stderr)
        return EXIT_BAD_INPUT


def _list() -> int:
    scenarios = _load_registry()
    if not scenarios:
        raise ScenarioError(
            str(scenario_mod.SCENARIO_DIR), "scenarios", "no *.toml file here that loads"
        )
    width = max(len(s.name) for s in scenarios)
    tags_w = max(len(",".join(s.tags)) for s in scenarios)
    for s in scenarios:
        print(f"{s.name:{width}s}  {','.join(s.tags):{tags_w}s}  {s.description}")
    return EXIT_OK


def _load_registry() -> list[Scenario]:
    """Every scenario of the folder that loads; one warning line per file that does not."""
    out = []
    for path in scenario_mod.known_scenarios(scenario_mod.SCENARIO_DIR).values():
        try:
            out.append(scenario_mod.load(path))
        except ScenarioError as exc:
            _warn(f"skipped: {exc}")
    return out


DEFAULT_RERUN_URL = "rerun+http://127.0.0.1:9876/proxy"


def _rerun_mode(text: str) -> tuple[str, str]:
    from urllib.parse import urlparse

    mode, _, url = text.partition("=")
    if mode == "spawn":
        url = url or DEFAULT_RERUN_URL
        if urlparse(url).hostname not in ("127.0.0.1", "localhost"):
            raise argparse.ArgumentTypeError(
                f"a spawned viewer listens on 127.0.0.1 only, got {url!r}"
            )
        return ("spawn", url)
    if mode == "connect":
        return ("connect", url or DEFAULT_RERUN_URL)
    raise argparse.ArgumentTypeError(f"expected spawn[=URL], connect or connect=URL, got {text!r}")


def _rerun_sink(args: argparse.Namespace, sc: Scenario, default_rrd: Path) -> Any:
    """The Rerun sink the flags ask for, or None if there is nothing to send to.

    Everything is settled before the run: a path that cannot be written is one error line
    (exit 2); a viewer that cannot be started or reached is one warning (``spawn`` then
    saves ``default_rrd`` instead), and the run goes on.
    """
    if args.realtime and args.rerun is None:
        raise ScenarioError(
            "--realtime", "paces a Rerun stream", "add --rerun spawn or --rerun connect[=URL]"
        )
    if args.rerun is None and args.rrd is None:
        return None
    if args.rerun_every is not None and args.rerun_every < 1:
        raise ScenarioError("--rerun-every", str(args.rerun_every), "must be >= 1")
    from segway_mj.rerun_log import RerunSink, display_problem, reachable, spawn_viewer

    rrd, url = args.rrd, None
    if rrd is not None:
        _check_writable(rrd, "--rrd")
    if args.rerun is not None:
        mode, target = args.rerun
        if mode == "connect" and not reachable(target):
            _warn(
                f"no Rerun viewer listening at {target}; running without it (start one with: rerun)"
            )
        elif mode == "spawn" and not reachable(target):  # else: a viewer already there
            problem = display_problem()
            if problem is not None:
                problem = f"no display to open a Rerun viewer on ({problem})"
            else:
                try:
                    spawn_viewer(target)
                except RerunUnavailable as exc:
                    problem = str(exc)
            if problem is None:
                url = target
            elif rrd is not None:
                _warn(f"{problem}; running without it (the recording still goes to {rrd})")
            else:
                rrd = default_rrd
                _check_writable(rrd, "--rerun spawn")
                _warn(f"{problem}; saving {rrd} instead (open it with: rerun {rrd})")
        else:
            url = target
    if rrd is None and url is None:
        return None
    every = args.rerun_every or max(1, round(0.01 / sc.control_period))
    return RerunSink(rrd=rrd, url=url, realtime=args.realtime, every=every, warn=_warn)


def _check_writable(path: Path, flag: str, *, folder: bool = False) -> None:
    """Fail before any work if ``path`` (a file, or with ``folder`` a directory) cannot be
    written: it must be a regular file or absent (a directory with ``folder``) in a folder
    this process can write in. The error names the flag and the path."""
    from segway_mj.outputs import check_output

    check_output(path, flag, folder=folder)


def _warn(message: str) -> None:
    print(f"segway-mj: warning: {one_line(message)}", file=sys.stderr)


def _overrides(args: argparse.Namespace) -> list[str]:
    """``--set-file`` overlays, then ``--set``: the later wins."""
    out: list[str] = []
    for path in getattr(args, "set_files", []):
        out += scenario_mod.overlay_assignments(path)
    return out + list(getattr(args, "overrides", []))


def _load(ref: str, args: argparse.Namespace) -> Scenario:
    return scenario_mod.load(ref, _overrides(args), controller=args.controller)


def _run(args: argparse.Namespace) -> int:
    if args.no_log and args.mcap is not None:
        raise ScenarioError("--mcap", str(args.mcap), "conflicts with --no-log (give one)")
    sc = _load(args.scenario, args)
    # The loop's modules (and their compiled code) only once the input is known to be good.
    compiled = _compile_notice()
    from segway_mj.evaluate import judge, summarize
    from segway_mj.mcap_log import McapSink
    from segway_mj.plant import Plant
    from segway_mj.sim import make_controller, simulate

    # Build the controller before any file is opened, so a bad one leaves nothing behind.
    plant = Plant(sc.plant, timestep=sc.timestep)
    controller, cname = make_controller(sc, plant)
    sinks: list[Any] = []
    path: Path | None = None
    stem = f"{sc.name}-{_slug(cname)}"
    if not args.no_log:
        path = args.mcap or args.out / f"{stem}.mcap"
        _check_writable(path, "--mcap" if args.mcap is not None else "--out")
        sinks.append(McapSink(path))
    viewer = _rerun_sink(args, sc, args.out / f"{stem}.rrd")
    if viewer is not None:
        sinks.append(viewer)
    try:
        run = simulate(
            sc,
            plant=plant,
            controller=controller,
            sinks=sinks,
            hook=args.hook,
            metadata={"controller": cname, "hook": args.hook},
            block=0.05 if args.realtime else 1.0,
            keep_log=False,  # the sinks have every row: memory stays bounded however long
        )
        compiled()
    except ControllerError as exc:
        exc.log = path
        raise
    run.controller_name = cname
    s = summarize(run)
    v = judge(run, s)
    deg = math.degrees
    at = _time_format(sc.timestep)
    stop = run.stop_event
    print(f"{sc.name}: {sc.description}")
    print(
        f"  controller {cname}, {sc.duration:g} s, physics step {sc.timestep * 1e3:g} ms, "
        f"control period {sc.control_period * 1e3:g} ms, hook {args.hook}"
    )
    # What stopped the run (fell, torque_diverged, ...), not the loop's coarser status.
    status = stop.kind if stop is not None else s.status
    print(
        f"  status            {status}"
        + (f" at t = {at(stop.t if stop else s.duration)} s" if status != "completed" else "")
    )
    settle = "never" if math.isinf(s.settle_time) else f"{s.settle_time:.3f} s"
    print(f"  settle time       {settle} (|theta| < {deg(sc.expect.settle_band):g} deg)")
    print(f"  peak |tau|        {s.peak_abs_tau:.1f} N·m")
    print(
        f"  max |theta|       {deg(s.max_abs_theta):.2f} deg   max |theta|/rho1 "
        f"{s.max_theta_over_rho1:.3f}"
    )
    print(
        f"  final theta       {deg(s.final_theta):.4f} deg   x {s.final_x:.3f} m   "
        f"v {s.final_v:.4f} m/s"
    )
    if not math.isnan(s.final_zeta):
        print(
            f"  final zeta        {s.final_zeta:.4f}   N(zeta) sign changes "
            f"{s.nussbaum_sign_changes}"
        )
    for e in run.events:
        print(f"  event             t = {at(e.t)} s  {e.kind}: {e.detail}")
    print(f"  verdict           {'PASS' if v.passed else 'FAIL'}")
    for f in v.failures:
        print(f"    - {f}")
    if path is not None:
        print(f"  log               {path} ({run.rows} messages on /segway/state)")
    if viewer is not None and viewer.rrd is not None:
        print(f"  rerun recording   {viewer.rrd}")
    return EXIT_OK if v.passed else EXIT_FAILED


def _replay(args: argparse.Namespace) -> int:
    import json

    from segway_mj.mcap_log import read_log
    from segway_mj.sim import Event

    cols, meta = read_log(args.log)
    params = meta.get("parameters", {})
    if "resolved" not in params:
        raise LogError(f"{args.log}: no segway-mj parameters in the file's metadata")
    sc = scenario_mod.from_resolved(
        json.loads(params["resolved"]),
        source=str(args.log),
        text=meta.get("scenario", {}).get("text", ""),
    )
    run = meta.get("run", {"status": "unknown (recovered: the run record was lost)"})
    events = [Event(**e) for e in json.loads(run.get("events", "[]"))]
    if args.rerun is None and args.rrd is None:
        raise ScenarioError(
            "replay",
            "--rerun/--rrd",
            "say where to: --rerun spawn, --rerun connect[=URL] or --rrd OUT.rrd",
        )
    if args.rrd is None and args.rerun[0] == "connect":
        from segway_mj.rerun_log import reachable

        if not reachable(args.rerun[1]):  # nothing to replay into: bad input, not a warning
            raise ScenarioError(
                "replay", "--rerun", f"no viewer to replay into at {args.rerun[1]} and no --rrd"
            )
    viewer = _rerun_sink(args, sc, args.log.with_suffix(".rrd"))
    if viewer is None:  # the viewer went away since the check
        raise ScenarioError("replay", "--rerun", "no viewer to replay into and no --rrd")
    viewer.open(sc, {k: v for k, v in params.items() if k != "resolved"})
    n, step = len(cols["t"]), max(1, round((0.05 if args.realtime else 1.0) / sc.control_period))
    try:
        for i in range(0, n, step):
            viewer.write({k: v[i : i + step] for k, v in cols.items()})
    finally:
        viewer.close(run["status"], events)
    where = f" to {viewer.rrd}" if viewer.rrd is not None else ""
    print(f"replayed {n} steps of {sc.name} ({run['status']}){where}")
    return EXIT_OK


def _need_matplotlib(flag: str, what: str) -> None:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise ScenarioError(flag, what, "needs matplotlib: pip install -e '.[plots]'") from None


def _figures(args: argparse.Namespace) -> int:
    _need_matplotlib("figures", "the figures")
    from segway_mj.studies.figures import FIGURES, main_figures

    _check_writable(args.out, "--out", folder=True)
    for figure in FIGURES:  # each PNG replaces a file of the same name, and nothing else
        _check_writable(args.out / figure.file, "--out")
    if args.report is not None:
        _check_writable(args.report, "--report")
    files, _ = main_figures(args.out, fast=args.fast, report_path=args.report)
    for key, path in files.items():
        if isinstance(path, Path):
            print(f"{key:12s} {path}")
    print(f"max |theta(MuJoCo) - theta(Eq. 1)| = {files['eq1_max_dtheta_deg']:.3f} deg")
    if args.report is not None:
        print(f"report       {args.report}")
    return EXIT_OK


def _sweep(args: argparse.Namespace) -> int:
    from segway_mj.studies import sweep as sweep_mod
    from segway_mj.studies.results import iter_rows

    if args.cluster is not None:
        sweep_mod.check_cluster_address(args.cluster)
    spec = sweep_mod.load(args.spec)
    if args.set_files:
        spec = dataclasses.replace(spec, fixed=(*_overrides(args), *spec.fixed))
    if args.workers < 0:
        raise ScenarioError("--workers", str(args.workers), "must be >= 0")
    axes = None
    if args.plot_x or args.plot_y:
        if not (args.plot_x and args.plot_y):
            raise ScenarioError("--x/--y", "plot axes", "give both --x and --y")
        for k in (args.plot_x, args.plot_y):
            if k not in spec.axes:
                raise ScenarioError("--x/--y", k, f"not a swept key ({', '.join(spec.axes)})")
        axes = (args.plot_x, args.plot_y)
    plot_path = None
    if args.plot is not None:
        _need_matplotlib("--plot", args.plot)
        plot_path = sweep_mod.plot_path(args.plot, spec.name)
    output = args.output or Path("runs") / f"{spec.name}.parquet"
    # The runs on this machine start while the rest are validated; nothing is written
    # before every run is valid, and a bad one stops them (exit 2).
    runner: sweep_mod.Runner | None = None
    if not args.cluster:
        runner = sweep_mod.local_runner(args.workers)
    client = None
    try:
        early = None if runner is None else sweep_mod.head_start(runner, spec, output, args.workers)
        ids, made = sweep_mod.validated(spec, head_start=early)
        if plot_path is not None and len(set(axes or spec.plot or spec.axes[:2])) < 2:
            raise ScenarioError(spec.source, "plot", "--plot needs two swept keys")
        _check_writable(output, "-o")
        if plot_path is not None:
            _check_writable(plot_path, "--plot")
        _, note = sweep_mod.resume_state(spec, output, ids)  # refuses a file it would cut down
        if note is not None:
            _warn(note)
        if runner is None:
            runner, client = sweep_mod.cluster_runner(args.cluster)
        parallel = 2 * len(client.nthreads()) if client is not None else args.workers
        result = sweep_mod.run_sweep(
            spec, output, runner, workers=parallel, ids=ids, made=made, rows=False
        )
    finally:
        if runner is not None:
            sweep_mod.close_runner(runner)
        if client is not None:
            client.close()
    del made
    # The summary and the map read the results file a batch at a time: no sweep is held whole.
    print(sweep_mod.summary_text(spec, iter_rows(output)))
    print(
        f"results           {output} ({result['done']} of {result['runs']} runs"
        + (f", {result['skipped']} already there" if result["skipped"] else "")
        + ")"
    )
    if plot_path is not None and result["done"]:
        sweep_mod.plot(spec, iter_rows(output), plot_path, axes)
        print(f"map               {plot_path}")
    if result["interrupted"]:
        return _kept_after_stop()
    return EXIT_OK


def _kept_after_stop() -> int:
    """The exit of a resumable command whose runner caught the stop signal to keep the
    finished runs: say so, and exit as the signal asks."""
    signum = signals.received() or int(signal.SIGINT)
    name = signal.Signals(signum).name
    print(
        f"segway-mj: interrupted ({name}); the finished runs are kept (run again to resume)",
        file=sys.stderr,
    )
    return 128 + signum


def _league(args: argparse.Namespace) -> int:
    from segway_mj.progress import Progress
    from segway_mj.studies import league as league_mod

    if args.workers < 0:
        raise ScenarioError("--workers", str(args.workers), "must be >= 0")
    if args.cluster is not None:
        from segway_mj.studies import sweep as sweep_mod

        sweep_mod.check_cluster_address(args.cluster)
    suite = league_mod.load_suite(args.suite)
    entrants = league_mod.parse_entrants(args.controllers)
    jobs = league_mod.jobs(suite, entrants)  # every run validated before anything is written
    output = args.output or Path("runs") / f"league-{suite.name}.parquet"
    _check_writable(output, "-o")
    outputs = {"--markdown": args.markdown, "--plot": args.plot, "--roa": args.roa}
    for flag, path in outputs.items():
        if path is not None:
            _check_writable(path, flag)
            if flag != "--markdown":
                _need_matplotlib(flag, str(path))
    bar = Progress(len(jobs))
    with _cluster(args.cluster) as client:
        rows, interrupted = league_mod.run_league(
            jobs,
            workers=args.workers,
            output=output,
            suite=suite,
            on_row=lambda done, total: bar.show(done),
            client=client,
        )
    table = league_mod.markdown(suite, rows)
    if not interrupted:
        table += _robustness(args, entrants)
    print(table, end="")
    print(f"results           {output} ({len(rows)} of {len(jobs)} runs)")
    if args.markdown is not None:
        with atomic_output(args.markdown) as tmp:
            tmp.write_text(table, encoding="utf-8")
        print(f"table             {args.markdown}")
    if args.plot is not None and rows:
        league_mod.plot(rows, args.plot, f"segway-mj league: suite {suite.name}")
        print(f"plot              {args.plot}")
    if interrupted:
        return _kept_after_stop()
    return EXIT_OK


def _analyze(args: argparse.Namespace) -> int:
    from segway_mj.studies import analysis

    sc = _load(args.scenario, args)
    if args.plot is not None:
        _check_writable(args.plot, "--plot")
        _need_matplotlib("--plot", str(args.plot))
    result = analysis.analyze(sc)
    print(analysis.report(result, sc), end="")
    if args.plot is not None:
        analysis.bode(result, args.plot, f"{sc.controller.type} on {sc.name}: loop at the motor")
        print(f"bode plot           {args.plot}")
    return EXIT_OK


def _robustness(args: argparse.Namespace, entrants: list[Any]) -> str:
    """The league's optional region-of-attraction and margin tables (Markdown)."""
    from segway_mj.studies import robustness

    text = ""
    if args.roa is not None:
        maps = [robustness.region_of_attraction(e, workers=args.workers) for e in entrants]
        robustness.plot_attraction(maps, args.roa)
        text += "\nRegion of attraction (`paper-fig6a` from a grid of starts, 10 s):\n\n"
        text += robustness.attraction_table(maps) + f"\nMap: {args.roa}\n"
    if args.margins:
        text += "\nRobustness margins:\n\n"
        text += robustness.margins_table(entrants, workers=args.workers)
    return text


@contextlib.contextmanager
def _cluster(address: str | None) -> Iterator[Any]:
    """A Dask client of the scheduler at ``address`` (None: no cluster), closed after."""
    if address is None:
        yield None
        return
    from segway_mj.studies import sweep as sweep_mod

    client = sweep_mod.connect(address)
    try:
        yield client
    finally:
        client.close()


def _storage(url: str) -> str:
    """A storage URL the study can open; an SQLite file must be a regular file or absent."""
    if url.startswith("sqlite:///"):
        _check_writable(Path(url.removeprefix("sqlite:///")), "--storage")
    import optuna

    try:
        optuna.storages.RDBStorage(url)
    except Exception as exc:  # SQLAlchemy's many errors for a URL it cannot use
        raise ScenarioError("--storage", url, f"cannot open a study database ({exc})") from None
    return url


def _tune(args: argparse.Namespace) -> int:
    from segway_mj.studies import league as league_mod
    from segway_mj.studies import sweep as sweep_mod
    from segway_mj.studies import tune as tune_mod

    tune_mod.check_controller(args.controller)
    if args.trials < 1:
        raise ScenarioError("--trials", str(args.trials), "must be >= 1")
    if args.workers < 0:
        raise ScenarioError("--workers", str(args.workers), "must be >= 0")
    if args.cluster is not None:
        sweep_mod.check_cluster_address(args.cluster)
    suite = league_mod.load_suite(args.suite)
    output = args.output or Path(f"tuned-{args.controller}.toml")
    _check_writable(output, "-o")
    with _cluster(args.cluster) as client:  # reached before the study's database is made
        return _tuned(args, suite, output, _storage(args.storage), client)


def _tuned(args: argparse.Namespace, suite: Any, output: Path, storage: str, client: Any) -> int:
    from segway_mj.studies import tune as tune_mod

    def progress(number: int, value: float, best: float) -> None:
        shown = "infeasible (left rho1)" if value == tune_mod.INFEASIBLE else f"{value:.3f}"
        print(f"trial {number:4d}  score {shown:>22s}  best {best:.3f}", file=sys.stderr)

    outcome = tune_mod.run(
        args.controller,
        suite,
        trials=args.trials,
        storage=storage,
        study_name=args.study,
        sampler=args.sampler,
        seed=args.seed,
        workers=args.workers,
        on_trial=progress,
        client=client,
    )
    tune_mod.write_overlay(output, args.controller, outcome, suite)
    print(
        f"study             {outcome.study_name} in {storage} ({outcome.trials} trials, "
        f"{outcome.ran} run now)"
    )
    print(f"best score        {outcome.best_score:.3f} (defaults {outcome.default_score:.3f})")
    for k, v in outcome.best_params.items():
        print(f"  {k:16s}{v:.6g}")
    print(f"overlay           {output} (use: --set-file {output}, or in league --controllers)")
    return EXIT_OK


def _recover(args: argparse.Namespace) -> int:
    from segway_mj.mcap_log import recover

    _check_writable(args.output, "-o")
    kept = recover(args.broken, args.output)
    total = sum(kept.values())
    per_topic = ", ".join(f"{topic} {n}" for topic, n in sorted(kept.items()))
    print(f"recovered {total} messages ({per_topic}) into {args.output}")
    return EXIT_OK


def _time_format(dt: float) -> Any:
    """Format a time on the physics-step grid with the step's decimals (no float noise)."""
    digits = max(3, -math.floor(math.log10(dt) + 1e-9))
    return lambda t: f"{round(t / dt) * dt:.{digits}f}" if math.isfinite(t) else str(t)


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def _compile_notice() -> Any:
    """Before the first run after an install or an upgrade: says on stderr that the laws are
    being compiled for this machine (numba caches them on disk). Returns the function to call
    once they are (it says how long it took)."""
    from segway_mj import _cache

    if _cache.compiled():
        return lambda: None
    import time

    print(
        "segway-mj: compiling the laws for this machine (once after an install or an "
        "upgrade: about a minute)...",
        file=sys.stderr,
        flush=True,
    )
    start = time.monotonic()
    said: list[bool] = []

    def done() -> None:  # once, however many runs call it (check: one per scenario)
        if said:
            return
        said.append(True)
        _cache.mark_compiled()
        print(f"segway-mj: compiled in {time.monotonic() - start:.0f} s", file=sys.stderr)

    return done


@dataclasses.dataclass(frozen=True)
class _Judged:
    """One run's summary and verdict (truthy when it passed: an ensemble's copy)."""

    summary: Any
    verdict: Any

    def __bool__(self) -> bool:
        return bool(self.verdict.passed)


def _check(args: argparse.Namespace) -> int:
    if args.scenarios:
        scenarios = [_load(ref, args) for ref in args.scenarios]
    else:
        refs = [s.source for s in _load_registry() if "ci" in s.tags]
        if not refs:
            raise ScenarioError(str(scenario_mod.SCENARIO_DIR), "tags", "no scenario tagged 'ci'")
        scenarios = [_load(ref, args) for ref in refs]
    compiled = _compile_notice()
    from segway_mj.ensemble import judge_ensemble
    from segway_mj.evaluate import judge, summarize
    from segway_mj.plant import Plant
    from segway_mj.sim import make_controller, simulate

    # Every controller is built before anything is printed: bad input fails cleanly.
    plants = [Plant(sc.plant, timestep=sc.timestep) for sc in scenarios]
    controllers = [make_controller(sc, plant) for sc, plant in zip(scenarios, plants, strict=True)]
    width = max(len(s.name) for s in scenarios)
    cw = max(4, *(len(name) for _, name in controllers))
    print(
        f"{'scenario':{width}s}  {'ctrl':{cw}s}  {'verdict':7s}  {'max|th|/rho1':>12s}  "
        f"{'settle s':>8s}  {'peak|tau|':>9s}  reason"
    )
    failed = errors = 0
    for sc, plant, (controller, cname) in zip(scenarios, plants, controllers, strict=True):
        n = args.ensemble or sc.expect.ensemble

        def one(
            copy: Scenario, sc: Scenario = sc, plant: Any = plant, controller: Any = controller
        ) -> Any:
            if copy is not sc:  # a fresh controller (its memory) for every other copy
                plant = Plant(copy.plant, timestep=copy.timestep)
                controller, _ = make_controller(copy, plant)
            run = simulate(
                copy, plant=plant, controller=controller, hook=args.hook, internals=False,
                keep_log=False,
            )  # fmt: skip
            s = summarize(run)
            return _Judged(s, judge(run, s))

        try:
            ensemble, judged = judge_ensemble(sc, n, one)
            compiled()
        except ControllerError as exc:  # this row is the controller's error; the rest run
            errors += 1
            print(f"{sc.name:{width}s}  {cname:{cw}s}  {'ERROR':7s}  controller: {exc}")
            continue
        s, v = judged[0].summary, judged[0].verdict
        holds = ensemble.holds if n > 1 else v.passed
        failed += not holds
        reasons = [*([ensemble.describe()] if n > 1 else []), *v.failures]
        settle = "never" if math.isinf(s.settle_time) else f"{s.settle_time:.3f}"
        print(
            f"{sc.name:{width}s}  {cname:{cw}s}  "
            f"{'pass' if holds else 'FAIL':7s}  {s.max_theta_over_rho1:12.4f}  "
            f"{settle:>8s}  {s.peak_abs_tau:9.1f}  {'; '.join(reasons)}"
        )
    passed = len(scenarios) - failed - errors
    print(f"{passed} passed, {failed} failed" + (f", {errors} controller errors" if errors else ""))
    if errors:
        return EXIT_BAD_INPUT
    return EXIT_FAILED if failed else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
