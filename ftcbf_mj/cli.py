"""``ftcbf-mj``: run | validate | scenes | view | sweep | reproduce | bench, and ``python -m ftcbf_mj.experiments.stress``.

Every command-line argument of the package is defined here; each subcommand parses its
flags, checks them, and calls a plain function (:mod:`ftcbf_mj.api`, :mod:`ftcbf_mj.experiments`,
:mod:`ftcbf_mj.viewer`).  A scene (or sweep) argument is a file or a shipped name
(:mod:`ftcbf_mj.catalog`; ``ftcbf-mj scenes`` lists them).

Order inside every subcommand: every flag, input file and optional dependency is checked
first, and only then is anything written (the output folder included), so bad input leaves
the file system as it was.  Before the first simulation the compiled QP kernel is warmed
(:mod:`ftcbf_mj.warmup`), saying so when numba has to compile it.

Exit codes (the only copy): 0 done; 1 a check failed (``run --check`` found a safety or
arrival problem, a sweep run failed, a stress seed failed); 2 bad input (one line on stderr,
``error: ...``, no traceback); 3 internal error (one line; ``FTCBF_TRACEBACK=1`` shows the
traceback); 130 interrupted (outputs flushed, marked interrupted).  Scene warnings
(:class:`~ftcbf_mj.scene.SceneWarning`, e.g. a goal unreachable before T) are one
``warning: ...`` line each on stderr and do not change the exit code.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
import warnings
from pathlib import Path
from typing import Callable, Sequence, TypeVar

from . import __version__
from .api import check_out_dir, run
from .baselines import check_available
from .catalog import listing, resolve_scene, resolve_sweep, shipped_file
from .errors import FtcbfError, SceneError, UsageError
from .experiments import bench, bench_report, reproduce, stress, sweep
from .experiments.sweep.plan import show_value
from .options import CONTROLLER_PRESETS, CONTROLLERS, ENGINES, ROBOT_KINDS, SOLVERS, SWEEP_BACKENDS
from .provenance import environment
from .scene import SceneWarning, apply_overrides, load_scene
from .scene.model import MAX_AGENTS
from .simulation import terminal_progress
from .stopping import StopFlag
from .summary_table import format_table
from .viewer import DEFAULT_WEB_PORT, open_native, serve_web
from .warmup import uses_compiled_kernel, warm_up_kernel

EXIT_OK = 0
EXIT_FAILED = 1  # a check, a sweep run or a stress seed failed
EXIT_BAD_INPUT = 2
EXIT_INTERNAL_ERROR = 3
EXIT_INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad command line in one line (exit 2)."""

    def error(self, message: str):  # noqa: D401
        self.exit(EXIT_BAD_INPUT, f"error: {self.prog}: {message} (see --help)\n")


def _comma_list(text: str | None) -> list[str]:
    return [x.strip() for x in (text or "").split(",") if x.strip()]


def _known(flag: str, names: list[str], known: Sequence[str], what: str) -> list[str]:
    """``names`` if each is in ``known``; else a UsageError naming the first unknown one."""
    for name in names:
        if name not in known:
            raise UsageError(flag, f"{name}: unknown {what} (known: {', '.join(known)})")
    return names


def _check_workers(workers: int | None) -> None:
    if workers is not None and workers < 1:
        raise UsageError("--workers", f"must be >= 1, got {workers}")


def _say(line: str) -> None:
    sys.stderr.write(line + "\n")
    sys.stderr.flush()


def _warm_kernel(quiet: bool) -> None:
    """Warm the compiled QP kernel before the first run; unless ``quiet``, say so when numba compiles it."""
    warm_up_kernel(_say if not quiet else (lambda line: None))


T = TypeVar("T")


def _recording_warnings(load: Callable[[], T]) -> tuple[T, list[warnings.WarningMessage]]:
    """``load()`` with every warning it raises recorded, not shown: the caller shows them
    (:func:`_shown_warnings`) once the input is known good."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        return load(), caught


def _shown_warnings(caught: list[warnings.WarningMessage]) -> None:
    for w in caught:
        warnings.showwarning(w.message, w.category, w.filename, w.lineno)


# --------------------------------------------------------------------------------------
# run | validate | view
# --------------------------------------------------------------------------------------


def _add_run(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="simulate a scene, write summary.json, trajectory.npz, recording.rrd")
    p.add_argument("scene", help="a scene file or a shipped scene name (see `ftcbf-mj scenes`)")
    p.add_argument("--out", required=True, help="output folder (created)")
    p.add_argument("--engine", choices=ENGINES, default=None,
                   help="physics engine (default: the scene's 'engine', else mujoco)")
    p.add_argument("--seed", type=int, default=None, help="override the scene seed")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key by dotted path, e.g. controller.measurement_error=0.3 (repeatable)")
    p.add_argument("--solver", choices=SOLVERS, default=None, help="QP solver (default: the scene's)")
    p.add_argument("--controller", choices=CONTROLLERS, default="distributed",
                   help="the paper's distributed QPs (default), or a baseline: one centralised barrier-certificate "
                        "QP over all agents, ORCA (needs pyrvo: pip install 'ftcbf-mj[bench]'), or nominal "
                        "(straight at the goal, no avoidance: the physics-only floor)")
    p.add_argument("--check", action="store_true",
                   help="exit 1 if safety broke (pair under d_s, collision, safe-set exit) or an agent did not arrive by its T")
    p.add_argument("--no-recording", action="store_true", help="do not write recording.rrd")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    p.set_defaults(handler=cmd_run)


def cmd_run(args: argparse.Namespace) -> int:
    overrides = list(args.overrides)
    if args.seed is not None:
        if args.seed < 0:
            raise UsageError("--seed", f"must be >= 0, got {args.seed}")
        overrides.append(f"seed={args.seed}")
    if not str(args.out).strip():
        raise UsageError("--out", "must be a folder path, got an empty string")
    check_available(args.controller, "--controller")  # e.g. orca without pyrvo: before anything is written
    scene, caught = _recording_warnings(lambda: load_scene(resolve_scene(args.scene), overrides or None))
    out = Path(args.out)
    check_out_dir(out)  # created by run() once it starts
    _shown_warnings(caught)
    if uses_compiled_kernel(args.controller, args.solver or scene.agents[0].controller.solver):
        _warm_kernel(args.quiet)
    stop = StopFlag()
    stop.install()
    try:
        progress = None if args.quiet else terminal_progress()
        result = run(scene, engine=args.engine, out_dir=out, recording=not args.no_recording, solver=args.solver,
                     progress=progress, should_stop=stop, controller=args.controller)
    finally:
        stop.uninstall()
    if not args.quiet:
        names = [a.name for a in result.scene.agents]
        for line in format_table(result.summary, result.problems, out, agent_names=names, check=args.check):
            print(line)
    if result.summary["interrupted"]:
        sys.stderr.write(f"interrupted by {stop.signal_name or 'request'}: outputs flushed to {out}\n")
        return EXIT_INTERRUPTED
    if args.check and result.problems:
        if args.quiet:  # the table (and its check: lines) is hidden: the reasons still reach stderr
            for problem in result.problems:
                sys.stderr.write(f"check failed: {problem}\n")
        return EXIT_FAILED
    return EXIT_OK


def _add_validate(sub: argparse._SubParsersAction) -> None:
    v = sub.add_parser("validate", help="check a scene file without running it (writes nothing)")
    v.add_argument("scene", help="a scene file or a shipped scene name (see `ftcbf-mj scenes`)")
    v.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key by dotted path, as for run (repeatable)")
    v.set_defaults(handler=cmd_validate)


def cmd_validate(args: argparse.Namespace) -> int:
    path = resolve_scene(args.scene)
    scene, caught = _recording_warnings(lambda: load_scene(path, args.overrides or None))
    _shown_warnings(caught)
    n_warn = sum(issubclass(w.category, SceneWarning) for w in caught)
    shown = args.scene if Path(args.scene).is_file() else f"{args.scene} ({path})"
    said = f", {n_warn} warning{'s' if n_warn != 1 else ''}" if n_warn else ""
    print(f"{shown}: ok ({scene.n_agents} agent{'s' if scene.n_agents != 1 else ''}, {scene.duration:g} s, engine {scene.engine}{said})")
    return EXIT_OK


def _add_scenes(sub: argparse._SubParsersAction) -> None:
    c = sub.add_parser("scenes", help="list the shipped scenes and sweeps; with a NAME, print that scene file")
    c.add_argument("name", nargs="?", default=None,
                   help="print this shipped scene (or sweep) file, e.g. `ftcbf-mj scenes paper_antipodal > mine.toml`")
    c.set_defaults(handler=cmd_scenes)


def cmd_scenes(args: argparse.Namespace) -> int:
    if args.name is not None:
        sys.stdout.write(shipped_file(args.name).read_text(encoding="utf-8"))
    else:
        print("\n".join(listing()))
    return EXIT_OK


def _add_view(sub: argparse._SubParsersAction) -> None:
    w = sub.add_parser("view", help="open a run's recording in the Rerun viewer (or serve it to a browser: --web)")
    w.add_argument("path", help="a run folder or a .rrd file")
    w.add_argument("--web", action="store_true",
                   help="serve it through Rerun's web viewer on 127.0.0.1 and print the address (no display needed); "
                        "Ctrl-C stops it")
    w.add_argument("--port", type=int, default=None,
                   help=f"with --web: the web viewer's HTTP port (default {DEFAULT_WEB_PORT}; 0 picks a free one)")
    w.set_defaults(handler=cmd_view)


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def cmd_view(args: argparse.Namespace) -> int:
    if not args.web:
        if args.port is not None:
            raise UsageError("--port", "only applies with --web")
        return open_native(args.path)
    # SIGINT too, explicitly (as `run`'s StopFlag does): a process started as a background job of a
    # non-interactive shell (`cmd &` in a script) inherits SIGINT ignored, and Python then installs
    # no KeyboardInterrupt handler, so Ctrl-C / SIGINT would leave the server running for ever.
    stops = [getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name)]  # no SIGHUP on Windows
    previous = {sig: signal.signal(sig, _raise_interrupt) for sig in stops}
    server = None
    try:
        server = serve_web(args.path, DEFAULT_WEB_PORT if args.port is None else args.port)  # stops itself on error
        print(server.instructions(), flush=True)
        code = server.wait()
    except KeyboardInterrupt:  # Ctrl-C, SIGTERM or SIGHUP: the server is stopped below
        sys.stderr.write("stopped the web viewer\n")
        return EXIT_OK
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if server is not None:
            server.stop()
    sys.stderr.write(f"error: view --web: the web viewer exited by itself (code {code})\n")
    return EXIT_FAILED


# --------------------------------------------------------------------------------------
# sweep | reproduce
# --------------------------------------------------------------------------------------


def _add_sweep(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="run a grid of scene variations x seeds in parallel; results.csv")
    p.add_argument("sweep", help="a sweep file or a shipped sweep name (see `ftcbf-mj scenes`)")
    p.add_argument("--out", required=True, help="output folder (created; re-run to resume)")
    p.add_argument("--workers", type=int, default=None, help="parallel runs (default: the number of CPUs)")
    p.add_argument("--backend", choices=SWEEP_BACKENDS, default="process",
                   help="process pool (default) or Ray (pip install 'ftcbf-mj[ray]')")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local instance)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--dry-run", action="store_true", help="validate and list the runs, run nothing")
    p.set_defaults(handler=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    _check_workers(args.workers)
    if args.address is not None and args.backend != "ray":
        raise UsageError("--address", "only applies to --backend ray")
    plan, caught = _recording_warnings(lambda: sweep.load_sweep(args.sweep))  # every run's scene validated first
    if not args.dry_run:
        check_out_dir(Path(args.out))
    _shown_warnings(caught)
    if args.dry_run:
        for s in plan.runs:
            vals = ", ".join(f"{k}={show_value(v)}" for k, v in s.values.items())
            print(f"{s.index:4d}  runs/{s.run_id}  {vals}{', ' if vals else ''}seed={s.seed}")
        print(f"{len(plan.runs)} runs ({args.sweep}: ok)")
        return EXIT_OK
    flag = StopFlag()
    flag.install()
    try:
        res = sweep.run_sweep(plan, args.out, workers=args.workers, backend=args.backend, address=args.address,
                              progress=not args.quiet, should_stop=flag,
                              before_runs=lambda: _warm_kernel(args.quiet))
    finally:
        flag.uninstall()
    done = res.skipped + res.ran
    print(f"sweep: {res.planned} runs, {done} done ({res.skipped} resumed, {res.ran} now), {res.failed} failed, "
          f"{res.planned - done - res.failed} pending; {res.wall_time_s:.1f} s -> {res.csv_path}")
    if res.interrupted:
        sys.stderr.write(f"interrupted by {flag.signal_name or 'request'}: finished runs kept; "
                         f"run the same command again to resume\n")
        return EXIT_INTERRUPTED
    return EXIT_FAILED if res.failed else EXIT_OK


def _add_reproduce(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser("reproduce", help="regenerate the paper's Figs. 1-5 (+ QP size, arrival vs T) as PNG")
    r.add_argument("--out", required=True, help="output folder (figures, sweeps, report.json; resumable)")
    r.add_argument("--quick", action="store_true", help="fewer seeds and grid points (a smoke test, ~1 min)")
    r.add_argument("--workers", type=int, default=None, help="parallel runs (default: the number of CPUs)")
    r.add_argument("--engines", default=None,
                   help=f"comma list of {','.join(reproduce.CONFIGURATIONS)} (default: all that are available)")
    r.add_argument("--presets", default=None,
                   help=f"comma list of controller presets {','.join(CONTROLLER_PRESETS)} (default: all)")
    r.add_argument("--quiet", action="store_true", help="no progress bars")
    r.set_defaults(handler=cmd_reproduce)


def cmd_reproduce(args: argparse.Namespace) -> int:
    _check_workers(args.workers)
    flag = StopFlag()
    flag.install()
    try:
        report = reproduce.reproduce(args.out, quick=args.quick, workers=args.workers,
                                     engines=_comma_list(args.engines), presets=_comma_list(args.presets),
                                     progress=not args.quiet, should_stop=flag,
                                     before_runs=lambda: _warm_kernel(args.quiet))
    finally:
        flag.uninstall()
    if report.get("interrupted"):
        sys.stderr.write("interrupted: finished runs kept; run the same command again to resume\n")
        return EXIT_INTERRUPTED
    return EXIT_OK


# --------------------------------------------------------------------------------------
# bench
# --------------------------------------------------------------------------------------


def _add_bench(sub: argparse._SubParsersAction) -> None:
    b = sub.add_parser("bench", help="every controller's cost by part on circle swaps, and the ratios between them")
    b.add_argument("--sizes", default="10,100,1000,10000", help="fleet sizes (default 10,100,1000,10000)")
    b.add_argument("--kinds", default=",".join(ROBOT_KINDS), help=f"robot kinds (default {','.join(ROBOT_KINDS)})")
    b.add_argument("--controllers", default=None,
                   help=f"comma list of controllers (default {','.join(CONTROLLERS)}, orca left out when pyrvo is "
                        "not installed; see run --help; orca needs pip install 'ftcbf-mj[bench]')")
    b.add_argument("--solver", default="batched", choices=SOLVERS, help="QP solver of ours")
    b.add_argument("--engine", default="mujoco", choices=ENGINES)
    b.add_argument("--duration", type=float, default=None, help="simulated seconds of every case (default: the "
                   "scene's, --large-duration for N >= 10000 and 1000 diffdrive robots)")
    b.add_argument("--large-duration", type=float, default=2.0,
                   help="simulated seconds of the N >= 10000 and the 1000-diffdrive cases (default 2)")
    b.add_argument("--max-centralized", type=int, default=1000, help="skip the centralised QP above this N")
    b.add_argument("--repeats", type=int, default=1, help="run every case this many times, in turn (medians)")
    b.add_argument("--no-recording", action="store_true", help="skip the distributed controller's recording-on case")
    b.add_argument("--json", default=None, help="also write the rows as JSON to this file")
    b.add_argument("--quiet", action="store_true")
    b.set_defaults(handler=cmd_bench)


def cmd_bench(args: argparse.Namespace) -> int:
    try:
        sizes = [int(x) for x in _comma_list(args.sizes)]
    except ValueError:
        raise UsageError("--sizes", f"must be a comma list of integers, got {args.sizes!r}") from None
    if not sizes or any(not 2 <= n <= MAX_AGENTS for n in sizes):
        raise UsageError("--sizes", f"must be fleet sizes 2..{MAX_AGENTS}, got {args.sizes!r}")
    kinds = _known("--kinds", _comma_list(args.kinds), ROBOT_KINDS, "robot kind")
    if not kinds:
        raise UsageError("--kinds", f"must name at least one of {', '.join(ROBOT_KINDS)}")
    left_out = []
    if args.controllers is None:  # the default: every controller whose dependencies are installed
        left_out = [f"bench: {c} is left out ({_missing(c)})" for c in CONTROLLERS if _missing(c)]
        controllers = [c for c in CONTROLLERS if not _missing(c)]
    else:
        controllers = _known("--controllers", _comma_list(args.controllers), CONTROLLERS, "controller")
        if not controllers:
            raise UsageError("--controllers", f"must name at least one of {', '.join(CONTROLLERS)}")
        for c in controllers:
            check_available(c, "--controllers")
    if args.repeats < 1:
        raise UsageError("--repeats", f"must be >= 1, got {args.repeats}")
    for flag, value in (("--duration", args.duration), ("--large-duration", args.large_duration)):
        if value is not None and not value > 0:
            raise UsageError(flag, f"must be > 0 simulated seconds, got {value:g}")
    if args.json:
        _check_writable_file(Path(args.json), "--json")
    for line in left_out:
        _say(line)

    def log(line: str) -> None:
        sys.stderr.write(line + "\n")

    def on_row(row: dict) -> None:
        if not args.quiet:
            sys.stderr.write(bench_report.format_table([row]).splitlines()[-1] + "\n")

    if "distributed" in controllers and uses_compiled_kernel("distributed", args.solver):
        _warm_kernel(args.quiet)  # once here: every case's child process then loads it from the cache
    rows = bench.run_bench(sizes, kinds, controllers, solver=args.solver, engine=args.engine,
                           duration=args.duration, large_duration=args.large_duration,
                           max_centralized=args.max_centralized, recording=not args.no_recording,
                           repeats=args.repeats, log=log, on_row=on_row)
    print(bench_report.format_table(bench_report.median_rows(rows)))
    print(bench_report.LEGEND)
    print()
    print(bench_report.format_ratios(bench_report.ratios(rows)))
    print(bench_report.RATIO_LEGEND)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return EXIT_OK


def _missing(controller: str) -> str | None:
    """Why ``controller`` cannot run here (a missing optional dependency), or None."""
    try:
        check_available(controller)
    except UsageError as exc:
        return exc.problem
    return None


def _check_writable_file(path: Path, flag: str) -> None:
    """A file a command will write at its end: its folder must exist and be writable, now."""
    if path.is_dir():
        raise UsageError(flag, f"{path} is a folder: give a file name")
    folder = path.parent
    if not folder.is_dir():
        raise UsageError(flag, f"{path}: no folder {folder} (create it first)")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(flag, f"{path}: cannot write in {folder} (permission denied)")


# --------------------------------------------------------------------------------------
# ftcbf-mj
# --------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    """The ``ftcbf-mj`` parser with every subcommand; each sets ``handler``."""
    parser = _Parser(prog="ftcbf-mj", description="Distributed robust fixed-time CBF control of robot fleets on MuJoCo.")
    parser.add_argument("-V", "--version", action="version", version=f"ftcbf-mj {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for add in (_add_run, _add_validate, _add_scenes, _add_view, _add_bench, _add_sweep, _add_reproduce):
        add(sub)
    return parser


def _one_line_warnings() -> None:
    """Scene warnings as one ``warning: src: key: problem`` line each (no source line)."""
    default = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, SceneWarning):
            sys.stderr.write(f"warning: {message}\n")
        else:
            default(message, category, filename, lineno, file, line)

    warnings.showwarning = show


def _write_error(exc: FtcbfError) -> None:
    msg = str(exc)
    sys.stderr.write(msg if msg.startswith("error:") else f"error: {msg}")
    sys.stderr.write("\n")


def main(argv: Sequence[str] | None = None) -> int:
    """``ftcbf-mj``: parse the command line, run the subcommand, return the exit code."""
    _one_line_warnings()
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except FtcbfError as exc:
        _write_error(exc)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return EXIT_OK
    except Exception as exc:  # a bug, not bad input: say so in one line (FTCBF_TRACEBACK=1 for the traceback)
        if os.environ.get("FTCBF_TRACEBACK"):
            raise
        msg = " ".join(str(exc).split())[:300]
        sys.stderr.write(f"error: internal error: {type(exc).__name__}: {msg} (please report it; "
                         f"FTCBF_TRACEBACK=1 shows the traceback)\n")
        return EXIT_INTERNAL_ERROR


# --------------------------------------------------------------------------------------
# python -m ftcbf_mj.experiments.stress
# --------------------------------------------------------------------------------------


def build_stress_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="python -m ftcbf_mj.experiments.stress", description=stress.__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0:1000", help="A:B (half-open range) or a comma list")
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--record-every", type=int, default=20, help="record and verify every k-th seed (0: none)")
    ap.add_argument("--json", default=None, help="write every run's record and the figures here")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a scene key in every seed's scene, e.g. controller.inside_reach=paper")
    return ap


def _stress_seeds(args: argparse.Namespace) -> list[int]:
    try:
        seeds = stress.parse_seeds(args.seeds)
    except ValueError:
        raise UsageError("--seeds", "must be A:B (a half-open range) or a comma list of integers, "
                                    f"got {args.seeds!r}") from None
    if args.set:  # one clear line for a bad override, before any run starts
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                load_scene(apply_overrides(stress.scene_for_seed(seeds[0] if seeds else 0), args.set))
        except SceneError as exc:
            raise UsageError("--set", f"{exc.key}: {exc.problem}") from None
    if args.json:  # written at the end: its folder must be there before the first seed runs
        _check_writable_file(Path(args.json), "--json")
    return seeds


def stress_main(argv: Sequence[str] | None = None) -> int:
    """``python -m ftcbf_mj.experiments.stress``: run the seeds, print failures and the figures (JSON).

    Exit 1 if a seed failed a check, 2 on a bad ``--seeds`` or ``--set`` (one line)."""
    args = build_stress_parser().parse_args(argv)
    try:
        seeds = _stress_seeds(args)
    except FtcbfError as exc:
        _write_error(exc)
        return EXIT_BAD_INPUT
    t0 = time.perf_counter()

    def progress(done: int, total: int, c: stress.RunCheck) -> None:
        if c.problems:
            print(f"seed {c.seed}: " + "; ".join(c.problems), flush=True)
        if done % 50 == 0 or done == total:
            print(f"{done}/{total} runs, {time.perf_counter() - t0:.0f} s", flush=True)

    checks = stress.run_many(seeds, jobs=args.jobs, record_every=args.record_every, progress=progress,
                             overrides=args.set or None)
    figs = stress.figures(checks, time.perf_counter() - t0) | {"environment": environment()}
    print(json.dumps(figs, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps({"figures": figs, "runs": [c.__dict__ for c in checks]}, indent=1,
                                              default=str))
    return EXIT_FAILED if figs["failed_seeds"] else EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
