"""``ftcbf-mj``: run | check | view (and sweep | reproduce | bench). A thin layer over ftcbf_mj.api.

Exit codes: 0 done; 1 ``--check`` found a safety or arrival problem; 2 bad input (one
line on stderr, no traceback); 3 internal error (one line; ``FTCBF_TRACEBACK=1`` shows the
traceback); 130 interrupted (outputs flushed, marked interrupted).  Scene warnings
(:class:`~ftcbf_mj.scene.SceneWarning`, e.g. a goal unreachable before T) are one
``warning: ...`` line each on stderr and do not change the exit code.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import Sequence

from .errors import FtcbfError

EXIT_OK, EXIT_CHECK_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
EXIT_INTERNAL_ERROR = 3


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad command line in one line (exit 2)."""

    def error(self, message: str):  # noqa: D401
        self.exit(EXIT_BAD_INPUT, f"error: {self.prog}: {message} (see --help)\n")


class _StopFlag:
    """Set by SIGINT/SIGTERM: the loop ends at the next step and flushes its outputs."""

    def __init__(self) -> None:
        self.stop = False
        self.signal_name = ""

    def __call__(self) -> bool:
        return self.stop

    def install(self) -> None:
        def handler(signum, frame):
            if self.stop:  # a second Ctrl-C: give up at once
                raise KeyboardInterrupt
            self.stop = True
            self.signal_name = signal.Signals(signum).name

        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)


def _add_run_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", help="scene TOML file (see scenes/)")
    p.add_argument("--out", required=True, help="output folder (created)")
    p.add_argument("--engine", choices=("mujoco", "ideal"), default=None,
                   help="physics engine (default: the scene's 'engine', else mujoco)")
    p.add_argument("--seed", type=int, default=None, help="override the scene seed")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key by dotted path, e.g. controller.measurement_error=0.3 (repeatable)")
    p.add_argument("--solver", choices=("osqp", "batched"), default=None, help="QP solver (default: the scene's)")
    p.add_argument("--controller", choices=("distributed", "centralized", "orca"), default="distributed",
                   help="the paper's distributed QPs (default), or a baseline: one centralised barrier-certificate "
                        "QP over all agents, or ORCA (needs pyrvo)")
    p.add_argument("--check", action="store_true",
                   help="exit 1 if safety broke (pair under d_s, collision, safe-set exit) or an agent did not arrive")
    p.add_argument("--no-recording", action="store_true", help="do not write recording.rrd")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no table")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ftcbf-mj", description="Distributed robust fixed-time CBF control of robot fleets on MuJoCo.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_run_args(sub.add_parser("run", help="simulate a scene, write summary.json, trajectory.npz, recording.rrd"))
    v = sub.add_parser("validate", help="check a scene file without running it")
    v.add_argument("scene")
    v.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    w = sub.add_parser("view", help="open a run's recording in the Rerun viewer")
    w.add_argument("path", help="a run folder or a .rrd file")
    from .bench import add_bench_parser

    add_bench_parser(sub)
    from . import sweep

    sweep.add_parsers(sub)
    return parser


def _print_table(summary: dict, problems: list[str], out: Path, stream=sys.stdout) -> None:
    mp = summary["min_pair_distance_m"]
    arr = [t for t in summary["arrival_time_s"] if t is not None]
    ft = summary["fixed_time_s"]
    ft_s = f"{ft:g}" if isinstance(ft, float) else f"{min(ft):g}-{max(ft):g}"
    rows = [
        ("scene", f"{summary['scene']}  ({summary['n_agents']} agents, engine {summary['engine']}, "
                  f"solver {summary['solver']}, seed {summary['seed']})"),
        ("simulated", f"{summary['simulated_s']:.2f} s in {summary['steps']} steps"
                      + ("  (INTERRUPTED)" if summary["interrupted"] else "")),
        ("min pair distance", f"{mp:.3f} m  (d_s = {summary['safety_distance_m']:g} m)" if mp is not None else "n/a"),
        ("collisions", str(summary["collisions"])),
        ("safe-set exits", str(summary["safe_set_violations"])),
        ("goals reached", f"{summary['goals_reached']}/{summary['n_agents']}"
                          + (f", last at {max(arr):.2f} s (T = {ft_s} s)" if arr else "")),
        ("input limit violations", str(summary["input_limit_violations"])),
        ("QP failures (fallbacks)", f"{summary['qp_failures']} of {summary['qp_solves']}"),
        ("deadlocks resolved", f"{summary['deadlocks']} detected, {summary['deadlocked_at_end']} still stalled at end"),
        ("tracking error", f"max {summary['tracking_error_max']:.3f} m/s, p99 {summary['tracking_error_p99']:.3f} m/s"),
        ("speed", f"{summary['real_time_factor']:.1f}x real time, controller "
                  f"{summary['controller_us_per_agent_step']:.1f} us per agent-step"
         if summary["real_time_factor"] else "n/a"),
        ("outputs", str(out)),
    ]
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        stream.write(f"  {k:<{width}}  {v}\n")
    if problems:
        stream.write("  check: FAILED\n" + "".join(f"    - {p}\n" for p in problems))
    else:
        stream.write("  check: safe, every agent arrived, inputs within limits\n")


def cmd_run(args: argparse.Namespace) -> int:
    from .api import prepare_out_dir, run
    from .scene import load_scene
    from .simulation import terminal_progress

    overrides = list(args.overrides)
    if args.seed is not None:
        if args.seed < 0:
            raise FtcbfError(f"error: --seed: must be >= 0, got {args.seed}")
        overrides.append(f"seed={args.seed}")
    if not str(args.out).strip():
        raise FtcbfError("error: --out: must be a folder path, got an empty string")
    import warnings

    with warnings.catch_warnings(record=True) as caught:  # shown once the input is known good
        warnings.simplefilter("always")
        scene = load_scene(Path(args.scene), overrides or None)
        out = Path(args.out)
        prepare_out_dir(out)
    for w in caught:
        warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    stop = _StopFlag()
    stop.install()
    progress = None if args.quiet else terminal_progress()
    result = run(scene, engine=args.engine, out_dir=out, recording=not args.no_recording, solver=args.solver,
                 progress=progress, should_stop=stop, controller=args.controller)
    if not args.quiet:
        _print_table(result.summary, result.problems, out)
    if result.summary["interrupted"]:
        sys.stderr.write(f"interrupted by {stop.signal_name or 'request'}: outputs flushed to {out}\n")
        return EXIT_INTERRUPTED
    if args.check and result.problems:
        return EXIT_CHECK_FAILED
    return EXIT_OK


def cmd_validate(args: argparse.Namespace) -> int:
    from .scene import load_scene

    scene = load_scene(Path(args.scene), args.overrides or None)
    print(f"{args.scene}: ok ({scene.n_agents} agents, {scene.duration:g} s, engine {scene.engine})")
    return EXIT_OK


def cmd_bench(args: argparse.Namespace) -> int:
    from .bench import main_bench

    return main_bench(args)


def cmd_view(args: argparse.Namespace) -> int:
    from .recording import open_viewer

    path = Path(args.path)
    rrd = path / "recording.rrd" if path.is_dir() else path
    if not rrd.is_file():
        raise FtcbfError(f"{rrd}: no recording there (run with a recording, or pass the .rrd file)")
    return open_viewer(rrd)


def _one_line_warnings() -> None:
    """Scene warnings as one ``warning: src: key: problem`` line each (no source line)."""
    import warnings

    from .scene import SceneWarning

    default = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, SceneWarning):
            sys.stderr.write(f"warning: {message}\n")
        else:
            default(message, category, filename, lineno, file, line)

    warnings.showwarning = show


def main(argv: Sequence[str] | None = None) -> int:
    _one_line_warnings()
    parser = build_parser()
    args = parser.parse_args(argv)
    handlers = {"run": cmd_run, "validate": cmd_validate, "view": cmd_view, "bench": cmd_bench}
    from .sweep import HANDLERS as sweep_handlers

    handlers.update(sweep_handlers)
    try:
        return handlers[args.command](args)
    except FtcbfError as exc:
        msg = str(exc)
        sys.stderr.write(msg if msg.startswith("error:") else f"error: {msg}")
        sys.stderr.write("\n")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return EXIT_OK
    except Exception as exc:  # a bug, not bad input: say so in one line (FTCBF_TRACEBACK=1 for the traceback)
        import os

        if os.environ.get("FTCBF_TRACEBACK"):
            raise
        msg = " ".join(str(exc).split())[:300]
        sys.stderr.write(f"error: internal error: {type(exc).__name__}: {msg} (please report it; "
                         f"FTCBF_TRACEBACK=1 shows the traceback)\n")
        return EXIT_INTERNAL_ERROR


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
