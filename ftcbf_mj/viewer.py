"""The one place that opens a recording: Rerun's native viewer, or its web viewer served on localhost.

Contract:

* :func:`recording_files` turns a run folder or a ``.rrd`` path into the files to show
  (:class:`~ftcbf_mj.errors.UsageError` if there are none).
* :func:`open_native` starts the native viewer (the ``rerun`` executable of rerun-sdk). On Linux it
  needs a display (``DISPLAY``, ``WAYLAND_DISPLAY`` or ``WAYLAND_SOCKET``); without one it raises a
  one-line UsageError that points at ``ftcbf-mj view DIR --web`` or copying the ``.rrd`` elsewhere,
  instead of the viewer's own failure.
* :func:`serve_web` runs ``rerun FILES --serve-web`` bound to 127.0.0.1: an HTTP server for the web
  viewer on ``port`` and a gRPC proxy that streams the recording on ``grpc_port`` (0 picks a free
  port). It returns once both ports answer, with a :class:`WebViewer` whose ``url`` opens the
  recording in a browser; the server runs until :meth:`WebViewer.stop` (or the context manager
  exits). A browser on another machine needs both ports forwarded (:meth:`WebViewer.instructions`).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO
from urllib.parse import quote

from .errors import FtcbfError, UsageError
from . import recording as _recording  # its names load on first use: rerun only when a viewer opens

HOST = "127.0.0.1"
DEFAULT_WEB_PORT = 9090  # Rerun's own default for the web viewer's HTTP server
DEFAULT_GRPC_PORT = 9877  # one above Rerun's 9876, which a native viewer on the same machine may hold
DISPLAY_VARS = ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")
_MIN_SERVER_MEMORY = 1 << 30  # Rerun's default --server-memory-limit (1 GiB)


def recording_files(path: str | os.PathLike[str]) -> list[Path]:
    """The ``.rrd`` files to open: ``path`` itself, or every ``*.rrd`` in the run folder ``path``."""
    p = Path(path)
    if p.is_dir():
        files = sorted(p.glob("*.rrd"))
        if not files:
            raise UsageError("view", f"{p}: no recording there (run without --no-recording, or pass the .rrd file)")
        return files
    if not p.is_file():
        raise UsageError("view", f"{p}: no such run folder or .rrd file (no recording there to open)")
    return [p]


def has_display(env: dict[str, str] | None = None) -> bool:
    """True if a native window can open: always off Linux/BSD, else when a display variable is set."""
    if sys.platform in ("darwin", "win32", "cygwin"):
        return True
    env = dict(os.environ) if env is None else env
    return any(env.get(name) for name in DISPLAY_VARS)


def _rerun_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("RERUN_ANALYTICS", "0")
    return env


def open_native(path: str | os.PathLike[str], *, wait: bool = True) -> int:
    """Open the native Rerun viewer on a recording (a ``.rrd`` file or a run folder).

    wait=True blocks and returns the viewer's exit code; wait=False returns the viewer's process id
    at once. Without a display raises UsageError (one line: use ``--web`` or copy the ``.rrd``).
    """
    files = recording_files(path)
    if not has_display():
        shown = files[0] if len(files) == 1 else Path(path)
        raise UsageError("view", f"no display here (none of {', '.join(DISPLAY_VARS)} is set): serve it to a browser "
                                 f"with `ftcbf-mj view {path} --web`, or copy {shown} to a machine with a display "
                                 "and open it there with `rerun`")
    proc = subprocess.Popen([_recording.rerun_executable(), *map(str, files)], env=_rerun_env())
    return proc.wait() if wait else proc.pid


@dataclass
class WebViewer:
    """A running ``rerun --serve-web`` process serving one recording on localhost."""

    url: str  #: open this in a browser: the web viewer, already pointed at the recording
    port: int  #: the web viewer's HTTP port
    grpc_port: int  #: the gRPC proxy the page streams the recording from
    files: list[Path]
    process: subprocess.Popen[bytes]
    _log: IO[bytes] = field(repr=False)

    def __str__(self) -> str:
        return self.url

    def running(self) -> bool:
        return self.process.poll() is None

    def instructions(self) -> str:
        """What to print for a user: the address, how to stop, and how to reach it from another machine."""
        return (f"Rerun web viewer for {', '.join(map(str, self.files))}:\n  {self.url}\n"
                f"Ctrl-C stops it. From another machine, forward both ports and open the same address there:\n"
                f"  ssh -N -L {self.port}:{HOST}:{self.port} -L {self.grpc_port}:{HOST}:{self.grpc_port} USER@THIS_HOST")

    def wait(self) -> int:
        """Block until the server exits (returns its exit code); Ctrl-C stops it and re-raises."""
        try:
            return self.process.wait()
        except KeyboardInterrupt:
            self.stop()
            raise

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the server and its children (SIGTERM, then SIGKILL after ``timeout`` seconds).

        The ``rerun`` on PATH is a Python wrapper that runs the real binary as a child, so on POSIX
        the whole process group (started as a new session) is signalled, not only the wrapper.
        """
        if os.name != "posix":
            if self.process.poll() is None:
                self.process.terminate()
                try:
                    self.process.wait(timeout)
                except subprocess.TimeoutExpired:
                    self.process.kill()
                    self.process.wait()
        elif _signal_group(self.process.pid, signal.SIGTERM):
            deadline = time.monotonic() + timeout
            while _signal_group(self.process.pid, 0) and time.monotonic() < deadline:
                self.process.poll()  # reap the wrapper so the group can empty
                time.sleep(0.05)
            _signal_group(self.process.pid, signal.SIGKILL)
            self.process.wait()
        self._log.close()

    def __enter__(self) -> WebViewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _signal_group(pgid: int, sig: int) -> bool:
    """Send ``sig`` to a process group; False if no process of it is left."""
    try:
        os.killpg(pgid, sig)
    except ProcessLookupError:
        return False
    except PermissionError:  # a reaped leader's pgid reused by another user's group: not ours
        return False
    return True


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((HOST, port))
        except OSError:
            return False
    return True


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def _answers(port: int) -> bool:
    try:
        with socket.create_connection((HOST, port), timeout=0.5):
            return True
    except OSError:
        return False


def _choose_port(port: int, what: str) -> int:
    if not 0 <= port <= 65535:
        raise UsageError("view --web", f"{what} {port} is not a port number (0..65535; 0 picks a free port)")
    if port == 0:
        return _free_port()
    if not _port_free(port):
        fix = "pass another --port, or --port 0 for any free one" if what.startswith("web") else \
            "pass another port, or 0 for any free one"
        raise UsageError("view --web", f"{what} {port} on {HOST} is in use (another viewer?): {fix}")
    return port


def _last_line(log: IO[bytes]) -> str:
    log.flush()
    log.seek(0)
    lines = [ln.strip() for ln in log.read().decode("utf-8", "replace").splitlines() if ln.strip()]
    return lines[-1] if lines else "(no output)"


def serve_web(path: str | os.PathLike[str], port: int = DEFAULT_WEB_PORT, *, grpc_port: int | None = None,
              timeout: float = 30.0) -> WebViewer:
    """Serve a recording (``.rrd`` file or run folder) through Rerun's web viewer on 127.0.0.1.

    ``port`` is the web viewer's HTTP port and ``grpc_port`` the recording's gRPC proxy (0: any free
    port; None: :data:`DEFAULT_GRPC_PORT` if it is free and not ``port``, else any free port).
    Returns once both answer; raises UsageError for a port in use, FtcbfError if the server exits
    or does not answer within ``timeout`` seconds.
    """
    files = recording_files(path)
    web = _choose_port(port, "web viewer port")
    if grpc_port is None:
        grpc_port = DEFAULT_GRPC_PORT if web != DEFAULT_GRPC_PORT and _port_free(DEFAULT_GRPC_PORT) else 0
    grpc = _choose_port(grpc_port, "gRPC port")
    if grpc == web:
        raise UsageError("view --web", f"the gRPC port must differ from the web viewer's port {web}")
    # The proxy buffers the whole recording for late-joining browsers: never drop part of it.
    memory = max(_MIN_SERVER_MEMORY, 2 * sum(f.stat().st_size for f in files))
    cmd = [_recording.rerun_executable(), *map(str, files), "--serve-web", "--bind", HOST, "--web-viewer-port", str(web),
           "--port", str(grpc), "--server-memory-limit", f"{memory}B"]
    log = tempfile.TemporaryFile()
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=_rerun_env(),
                            start_new_session=os.name == "posix")
    viewer = WebViewer(url=f"http://{HOST}:{web}/?url=" + quote(f"rerun+http://{HOST}:{grpc}/proxy", safe=""),
                       port=web, grpc_port=grpc, files=files, process=proc, _log=log)
    deadline = time.monotonic() + timeout
    try:
        while not (_answers(web) and _answers(grpc)):
            if proc.poll() is not None:
                detail = _last_line(log)
                raise FtcbfError(f"view --web: `rerun --serve-web` exited with code {proc.returncode}: {detail}")
            if time.monotonic() > deadline:
                raise FtcbfError(f"view --web: `rerun --serve-web` did not answer on ports {web} and {grpc} "
                                 f"within {timeout:g} s")
            time.sleep(0.1)
    except BaseException:  # an error, or Ctrl-C while it starts: no server left behind
        viewer.stop()
        raise
    return viewer
