"""Opening a recording (ftcbf_mj.viewer): the no-display message, and the web viewer served on localhost."""

from __future__ import annotations

import socket
import urllib.parse
import urllib.request
from pathlib import Path

import pytest
import rerun as rr

from ftcbf_mj import viewer
from ftcbf_mj.errors import FtcbfError, UsageError


@pytest.fixture
def run_dir(tmp_path: Path) -> Path:
    """A run folder with a tiny but real recording (one static point)."""
    folder = tmp_path / "run"
    folder.mkdir()
    rec = rr.RecordingStream("ftcbf-mj-test", recording_id="viewer-test")
    rec.save(str(folder / "recording.rrd"))
    rec.log("arena/agent_0", rr.Points2D([[0.0, 0.0]]), static=True)
    rec.flush()
    rec.disconnect()
    return folder


def _no_display(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(viewer.sys, "platform", "linux")
    for name in viewer.DISPLAY_VARS:
        monkeypatch.delenv(name, raising=False)


def test_recording_files_of_a_folder_a_file_and_nothing(run_dir: Path, tmp_path: Path) -> None:
    assert viewer.recording_files(run_dir) == [run_dir / "recording.rrd"]
    assert viewer.recording_files(run_dir / "recording.rrd") == [run_dir / "recording.rrd"]
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(UsageError, match=r"empty: no recording there \(run without --no-recording"):
        viewer.recording_files(empty)
    with pytest.raises(UsageError, match="nowhere.rrd: no such run folder or .rrd file"):
        viewer.recording_files(tmp_path / "nowhere.rrd")


def test_has_display_reads_the_display_variables(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(viewer.sys, "platform", "linux")
    assert not viewer.has_display({})
    assert not viewer.has_display({"DISPLAY": ""})
    assert viewer.has_display({"DISPLAY": ":0"})
    assert viewer.has_display({"WAYLAND_DISPLAY": "wayland-0"})
    monkeypatch.setattr(viewer.sys, "platform", "darwin")
    assert viewer.has_display({})


def test_without_a_display_open_native_says_so_in_one_line(run_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _no_display(monkeypatch)

    def must_not_start(*args: object, **kwargs: object) -> None:
        raise AssertionError("the viewer was started without a display")

    monkeypatch.setattr(viewer.subprocess, "Popen", must_not_start)
    with pytest.raises(UsageError) as info:
        viewer.open_native(run_dir)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("view: no display here (none of DISPLAY, WAYLAND_DISPLAY, WAYLAND_SOCKET is set)")
    assert f"`ftcbf-mj view {run_dir} --web`" in message
    assert f"copy {run_dir / 'recording.rrd'} to a machine with a display" in message


def test_with_a_display_open_native_starts_rerun_on_the_files(run_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(viewer.sys, "platform", "linux")
    monkeypatch.setenv("DISPLAY", ":99")
    started: list[list[str]] = []

    class FakeViewer:
        pid = 4242

        def __init__(self, cmd: list[str], **kwargs: object) -> None:
            started.append(cmd)

        def wait(self) -> int:
            return 0

    monkeypatch.setattr(viewer.subprocess, "Popen", FakeViewer)
    assert viewer.open_native(run_dir) == 0
    assert viewer.open_native(run_dir, wait=False) == 4242
    assert started[0][1:] == [str(run_dir / "recording.rrd")]


def _can_bind_localhost() -> bool:
    try:
        with socket.socket() as s:
            s.bind((viewer.HOST, 0))
        return True
    except OSError:
        return False


@pytest.fixture
def served(run_dir: Path):
    if not _can_bind_localhost():
        pytest.skip("cannot bind a port on 127.0.0.1 here")
    try:
        server = viewer.serve_web(run_dir, 0, grpc_port=0, timeout=60)
    except FtcbfError as exc:
        pytest.skip(f"rerun cannot serve here: {exc}")
    yield server
    server.stop()


def test_serve_web_returns_a_localhost_url_whose_ports_answer(served: viewer.WebViewer) -> None:
    url = urllib.parse.urlsplit(served.url)
    assert (url.scheme, url.hostname, url.port) == ("http", "127.0.0.1", served.port)
    (proxy,) = urllib.parse.parse_qs(url.query)["url"]
    assert proxy == f"rerun+http://127.0.0.1:{served.grpc_port}/proxy"
    with urllib.request.urlopen(served.url, timeout=10) as page:
        assert page.status == 200
        assert b"re_viewer" in page.read()  # Rerun's web viewer bundle
    with socket.create_connection((viewer.HOST, served.grpc_port), timeout=5):
        pass
    text = served.instructions()
    assert served.url in text and f"-L {served.port}:127.0.0.1:{served.port}" in text
    assert f"-L {served.grpc_port}:127.0.0.1:{served.grpc_port}" in text


def test_stop_ends_the_server_and_frees_its_ports(served: viewer.WebViewer) -> None:
    served.stop()
    assert not served.running()
    for port in (served.port, served.grpc_port):
        with pytest.raises(OSError):
            socket.create_connection((viewer.HOST, port), timeout=2).close()


def test_a_port_in_use_is_a_usage_error(run_dir: Path) -> None:
    if not _can_bind_localhost():
        pytest.skip("cannot bind a port on 127.0.0.1 here")
    with socket.socket() as busy:
        busy.bind((viewer.HOST, 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(UsageError, match=f"^view --web: web viewer port {port} on 127.0.0.1 is in use"):
            viewer.serve_web(run_dir, port, grpc_port=0)
        with pytest.raises(UsageError, match=f"^view --web: gRPC port {port} on 127.0.0.1 is in use"):
            viewer.serve_web(run_dir, 0, grpc_port=port)
    with pytest.raises(UsageError, match="web viewer port 70000 is not a port number"):
        viewer.serve_web(run_dir, 70000)
    with pytest.raises(UsageError, match="the gRPC port must differ"):
        viewer.serve_web(run_dir, 45678, grpc_port=45678)
