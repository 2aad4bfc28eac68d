"""The ``ftcbf-mj`` command line as a newcomer meets it (issue 17).

Shipped scenes by name, ``scenes``, ``--version``, the summary table's ``check:`` line, the
compile notice, ``view --web`` and Ctrl-C, and for every subcommand: bad input exits 2 with one
line that names the fix, and leaves the file system as it was (no output folder, or the old one
unchanged, and nothing else written in the working folder).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import tomllib
import urllib.request
from pathlib import Path

import pytest
import rerun as rr

import ftcbf_mj
from ftcbf_mj import viewer, warmup
from ftcbf_mj.cli import main, stress_main
from ftcbf_mj.scene import load_scene

REPO = Path(__file__).resolve().parents[1]
TINY = ["--engine", "ideal", "--set", "duration=0.3", "--no-recording"]  # a 0.3 s run: nobody arrives


def cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def snapshot(folder: Path) -> dict[str, tuple[int, int, bytes]]:
    """Every file and folder under ``folder``: kind, size, mtime and content."""
    seen = {}
    for p in sorted(folder.rglob("*")):
        st = p.stat()
        seen[str(p.relative_to(folder))] = (st.st_mode, st.st_mtime_ns, p.read_bytes() if p.is_file() else b"")
    return seen


@pytest.fixture
def cwd(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A working folder outside the clone."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


def one_error_line(err: str) -> str:
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    assert not re.search(r"<[a-z]+>", err), f"an internal label in {err!r}"
    return err.strip()


# ------------------------------------------------------------------------------ --version, help, scenes


@pytest.mark.parametrize("flag", ["--version", "-V"])
def test_version(flag: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main([flag])
    assert info.value.code == 0
    declared = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    assert capsys.readouterr().out.strip() == f"ftcbf-mj {declared}" == f"ftcbf-mj {ftcbf_mj.__version__}"


def test_run_help_says_a_scene_is_a_file_or_a_shipped_name(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = "".join(capsys.readouterr().out.split())  # argparse wraps lines, at hyphens too
    assert "ascenefileorashippedscenename(see`ftcbf-mjscenes`)" in text
    assert "pipinstall'ftcbf-mj[bench]'" in text  # --controller orca's dependency


def test_scenes_lists_every_shipped_scene_with_its_size_and_description(cwd: Path,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = cli(capsys, "scenes")
    assert code == 0
    rows = {line.split()[0]: line for line in out.splitlines() if line.startswith("  ")}
    files = sorted((REPO / "scenes").glob("*.toml"))
    assert files
    for f in files:  # rebuilt from the scene reader itself, not from the listing code
        scene = load_scene(f)
        row = rows[f.stem]
        assert f"{scene.n_agents} agents, {scene.duration:g} s" in row, row
        description = tomllib.loads(f.read_text())["description"]
        assert row.endswith(" ".join(description.split())), row
    for f in sorted((REPO / "scenes" / "sweeps").glob("*.toml")):
        assert f.stem in rows
    assert str(REPO / "scenes") in out
    assert not any(cwd.iterdir())


def test_scenes_name_prints_the_file(cwd: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = cli(capsys, "scenes", "paper_antipodal")
    assert code == 0 and out == (REPO / "scenes" / "paper_antipodal.toml").read_text()
    code, out, _ = cli(capsys, "scenes", "smoke")
    assert code == 0 and out == (REPO / "scenes" / "sweeps" / "smoke.toml").read_text()


# ------------------------------------------------------------------------------ shipped scenes by name


def test_validate_and_run_a_shipped_scene_by_name_outside_the_clone(cwd: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = cli(capsys, "validate", "paper_antipodal")
    assert code == 0 and "ok (10 agents, 6 s, engine mujoco)" in out
    code, out, _ = cli(capsys, "run", "paper_antipodal", "--out", "D", *TINY)
    assert code == 0
    summary = json.loads((cwd / "D" / "summary.json").read_text())
    assert summary["scene"] == "paper_antipodal" and summary["n_agents"] == 10
    assert Path(summary["scene_file"]) == REPO / "scenes" / "paper_antipodal.toml"


def test_a_file_in_the_working_folder_wins_over_the_shipped_name(cwd: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    (cwd / "paper_antipodal").write_text("duration = 2\n[[agents]]\nstart = [0, 0]\ngoal = [1, 0]\n")
    code, out, _ = cli(capsys, "validate", "paper_antipodal")
    assert code == 0 and out.startswith("paper_antipodal: ok (1 agents, 2 s")


def test_an_unknown_name_lists_the_shipped_scenes(cwd: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = cli(capsys, "run", "paper_antipodl", "--out", "D")
    line = one_error_line(err)
    assert code == 2
    assert "(did you mean 'paper_antipodal'?)" in line
    for f in (REPO / "scenes").glob("*.toml"):
        assert f.stem in line
    assert not (cwd / "D").exists()


# ------------------------------------------------------------------------------ nothing written on bad input


BAD_SCENE = "duraton = 5\n[[agents]]\nstart = [0, 0]\ngoal = [1, 0]\n"
BAD_SWEEP = 'scene = "paper_antipodal"\nsede = [1]\n'

# (name, argv with OUT for the output path, the fix the one line must name)
BAD_INPUT = [
    ("run orca without pyrvo", ["run", "paper_antipodal", "--out", "OUT", "--controller", "orca"],
     "error: --controller: orca needs pyrvo, which is not installed: pip install 'ftcbf-mj[bench]'"),
    ("run unknown scene", ["run", "nothing_like_it", "--out", "OUT"], "shipped scenes: "),
    ("run misspelled key", ["run", "bad.toml", "--out", "OUT"],
     "error: bad.toml: duraton: unknown key (did you mean 'duration'?)"),
    ("run bad --set", ["run", "paper_antipodal", "--out", "OUT", "--set", "controller.fixd_time=3"],
     "controller.fixd_time: unknown key (did you mean 'fixed_time'?)"),
    ("run bad --seed", ["run", "paper_antipodal", "--out", "OUT", "--seed", "-1"], "error: --seed: must be >= 0"),
    ("run --out is a file", ["run", "paper_antipodal", "--out", "afile"], "exists and is not a folder"),
    ("sweep ray without Ray", ["sweep", "smoke", "--out", "OUT", "--backend", "ray"],
     "error: --backend: ray: Ray is not installed: pip install 'ftcbf-mj[ray]'"),
    ("sweep --address without ray", ["sweep", "smoke", "--out", "OUT", "--address", "x:1"],
     "error: --address: only applies to --backend ray"),
    ("sweep --workers 0", ["sweep", "smoke", "--out", "OUT", "--workers", "0"], "error: --workers: must be >= 1"),
    ("sweep misspelled key", ["sweep", "bad_sweep.toml", "--out", "OUT"],
     "sede: unknown key (did you mean 'seeds'?)"),
    ("sweep unknown name", ["sweep", "smok", "--out", "OUT"], "(did you mean 'smoke'?)"),
    ("reproduce --engines", ["reproduce", "--out", "OUT", "--engines", "idael"], "error: --engines: idael: unknown"),
    ("reproduce --workers 0", ["reproduce", "--out", "OUT", "--workers", "0"], "error: --workers: must be >= 1"),
    ("bench orca without pyrvo", ["bench", "--controllers", "orca", "--sizes", "10", "--json", "OUT"],
     "error: --controllers: orca needs pyrvo, which is not installed: pip install 'ftcbf-mj[bench]'"),
    ("bench --sizes", ["bench", "--sizes", "0", "--json", "OUT"], "error: --sizes: must be fleet sizes 2.."),
    ("bench --sizes text", ["bench", "--sizes", "ten", "--json", "OUT"], "error: --sizes: must be a comma list"),
    ("bench --kinds", ["bench", "--kinds", "holonomc", "--json", "OUT"], "error: --kinds: holonomc: unknown robot kind"),
    ("bench --duration", ["bench", "--sizes", "10", "--duration", "-1", "--json", "OUT"],
     "error: --duration: must be > 0"),
    ("bench --json folder missing", ["bench", "--sizes", "10", "--json", "no/such/folder.json"],
     "error: --json: no/such/folder.json: no folder no/such (create it first)"),
    ("view --port without --web", ["view", "OUT", "--port", "9090"], "error: --port: only applies with --web"),
    ("view nothing there", ["view", "OUT"], "error: view: OUT: no "),  # no such folder / no recording there
    ("validate misspelled key", ["validate", "bad.toml"], "duraton: unknown key (did you mean 'duration'?)"),
    ("scenes unknown name", ["scenes", "paper_antipodl"], "(did you mean 'paper_antipodal'?)"),
]


@pytest.mark.parametrize("existing", [False, True], ids=["no-out", "out-exists"])
@pytest.mark.parametrize(("name", "argv", "fix"), BAD_INPUT, ids=[c[0] for c in BAD_INPUT])
def test_bad_input_exits_2_in_one_line_and_writes_nothing(name: str, argv: list[str], fix: str, existing: bool,
                                                          cwd: Path, monkeypatch: pytest.MonkeyPatch,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "pyrvo", None)  # as without the bench extra
    monkeypatch.setitem(sys.modules, "ray", None)  # as without the ray extra
    (cwd / "bad.toml").write_text(BAD_SCENE)
    (cwd / "bad_sweep.toml").write_text(BAD_SWEEP)
    (cwd / "afile").write_text("not a folder\n")
    out = cwd / "OUT"
    if existing:  # an earlier run's folder: must stay as it was
        (out / "runs" / "old").mkdir(parents=True)
        (out / "summary.json").write_text('{"old": true}\n')
        (out / "runs" / "old" / "summary.json").write_text("{}\n")
    before = snapshot(cwd)
    code, _, err = cli(capsys, *argv)
    line = one_error_line(err)
    assert code == 2
    assert fix in line, line
    assert snapshot(cwd) == before  # nothing created, removed or changed
    assert out.exists() == existing


def test_api_run_with_orca_but_no_pyrvo_creates_no_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyrvo", None)
    with pytest.raises(ftcbf_mj.FtcbfError, match=r"orca needs pyrvo, which is not installed: pip install 'ftcbf-mj\[bench\]'"):
        ftcbf_mj.run("paper_antipodal", out_dir=tmp_path / "D", controller="orca")
    assert not (tmp_path / "D").exists()


# ------------------------------------------------------------------------------ the table and the compile notice


def test_check_line_only_with_check_and_who_did_not_arrive(cwd: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = cli(capsys, "run", "paper_antipodal", "--out", "D", *TINY)
    assert code == 0
    assert "check:" not in out
    names = [f"agent_{i}" for i in range(10)]
    goals = next(line for line in out.splitlines() if "goals reached" in line)
    assert "0/10: none arrived" in goals and "last at" not in goals
    assert ", ".join(names[:8]) + " and 2 more" in goals
    code, out, _ = cli(capsys, "run", "paper_antipodal", "--out", "D", *TINY, "--check")
    assert code == 1
    assert "  check: FAILED" in out and "10 agent(s) never reached their goal" in out
    assert "and 2 more" in out.split("check: FAILED")[1]


def test_every_pair_uncovered_shows_the_uncovered_minimum(cwd: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (cwd / "blind.toml").write_text("duration = 0.5\nengine = 'ideal'\n"
                                    "[[agents]]\nstart = [0, 0]\ngoal = [2, 0]\navoids_agents = false\n"
                                    "[[agents]]\nstart = [0, 1]\ngoal = [2, 1]\navoids_agents = false\n")
    code, out, _ = cli(capsys, "run", "blind.toml", "--out", "D", "--no-recording")
    assert code == 0
    summary = json.loads((cwd / "D" / "summary.json").read_text())
    assert summary["min_pair_distance_m"] is None
    row = next(line for line in out.splitlines() if "min pair distance" in line)
    assert f"{summary['min_pair_distance_uncovered_m']:.3f} m, uncovered" in row and "n/a" not in row


@pytest.mark.parametrize(("extra", "said"), [([], True), (["--quiet"], False), (["--controller", "centralized"], False),
                                             (["--solver", "osqp"], False)])
def test_run_says_when_the_kernel_compiles(extra: list[str], said: bool, cwd: Path, monkeypatch: pytest.MonkeyPatch,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    calls = []
    monkeypatch.setattr(warmup, "kernel_cache_cold", lambda: True)
    monkeypatch.setattr(warmup, "warm_up", lambda: calls.append("warm") or 12.34)
    code, _, err = cli(capsys, "run", "paper_antipodal", "--out", "D", *TINY, *extra)
    assert code == 0
    lines = [ln for ln in err.splitlines() if "QP kernel" in ln]
    if said:
        assert lines == [f"compiling the QP kernel once (numba; about {warmup.COLD_COMPILE_S} s on an idle machine, "
                         "longer on a busy one; cached for later runs) ...",
                         "compiled the QP kernel in 12.3 s; later runs load it from numba's cache"]
    else:
        assert lines == []
    assert calls == (["warm"] if "--controller" not in extra and "osqp" not in extra else [])


def test_a_warm_cache_says_nothing(cwd: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(warmup, "kernel_cache_cold", lambda: False)
    monkeypatch.setattr(warmup, "warm_up", lambda: 0.9)
    code, _, err = cli(capsys, "run", "paper_antipodal", "--out", "D", *TINY)
    assert code == 0 and "QP kernel" not in err


# ------------------------------------------------------------------------------ view


@pytest.fixture
def run_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "run"
    folder.mkdir()
    rec = rr.RecordingStream("ftcbf-mj-test", recording_id="cli-view-test")
    rec.save(str(folder / "recording.rrd"))
    rec.log("arena/agent_0", rr.Points2D([[0.0, 0.0]]), static=True)
    rec.flush()
    rec.disconnect()
    return folder


def test_view_without_a_display_says_so_in_one_line(run_dir: Path, monkeypatch: pytest.MonkeyPatch,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(viewer.sys, "platform", "linux")
    for name in viewer.DISPLAY_VARS:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(viewer.subprocess, "Popen", lambda *a, **k: pytest.fail("started a viewer without a display"))
    before = snapshot(run_dir)
    code, _, err = cli(capsys, "view", str(run_dir))
    line = one_error_line(err)
    assert code == 2
    assert f"`ftcbf-mj view {run_dir} --web`" in line and "copy " in line
    assert snapshot(run_dir) == before


def test_view_web_prints_the_address_serves_it_and_ctrl_c_exits_0(run_dir: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-m", "ftcbf_mj.cli", "view", str(run_dir), "--web", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout is not None
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if "ssh -N -L" in line:
                break
        text = "".join(lines)
        url = re.search(r"http://127\.0\.0\.1:\d+/\?url=\S+", text)
        assert url, text
        ports = [int(p) for p in re.findall(r"-L (\d+):127\.0\.0\.1:\d+", text)]
        assert len(ports) == 2
        with urllib.request.urlopen(url.group(0), timeout=30) as page:
            assert page.status == 200
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    for port in ports:  # the server (a process group of its own) is gone too
        assert viewer._port_free(port), port


def test_stress_json_in_a_missing_folder_is_refused_before_any_seed_runs(cwd: Path,
                                                                         capsys: pytest.CaptureFixture[str]) -> None:
    assert stress_main(["--seeds", "0:1", "--json", "no/such/figures.json"]) == 2
    _, err = capsys.readouterr()
    assert one_error_line(err) == "error: --json: no/such/figures.json: no folder no/such (create it first)"
    assert not any(cwd.iterdir())
