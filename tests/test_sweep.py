"""experiments/sweep/: identical rows on every backend, resume without re-running, one-line errors
before any run. (reproduce, which builds on sweeps, is tests/test_reproduce.py.)"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ftcbf_mj.cli import main
from ftcbf_mj.errors import SceneError
from ftcbf_mj.experiments.sweep import (WALL_TIME_FIELDS, comparable, is_wall_time_field, load_sweep, read_csv, run_sweep)


ROOT = Path(__file__).resolve().parents[1]


SCENE = ROOT / "scenes" / "paper_antipodal.toml"


SMALL = f"""
scene = "{SCENE.as_posix()}"
seeds = [1, 2]
[set]
engine = "ideal"
duration = {{duration}}
[grid]
"fleet.noncooperative" = [0, 4]
"controller.measurement_error" = [0.1, 0.3]
"""


def small_sweep(tmp_path: Path, duration: float = 1.0, name: str = "small.toml") -> Path:
    p = tmp_path / name
    p.write_text(SMALL.replace("{duration}", repr(duration)))
    return p


def identity(rows):
    return [comparable(r) for r in rows]


def test_sweep_file_builds_every_run_in_order(tmp_path):
    sw = load_sweep(small_sweep(tmp_path))
    assert len(sw.runs) == 8
    assert [(r.values["fleet.noncooperative"], r.values["controller.measurement_error"], r.seed) for r in sw.runs] == [
        (0, 0.1, 1), (0, 0.1, 2), (0, 0.3, 1), (0, 0.3, 2), (4, 0.1, 1), (4, 0.1, 2), (4, 0.3, 1), (4, 0.3, 2)]
    assert len({r.run_id for r in sw.runs}) == 8
    # ids depend on the run, not on its place in the grid
    again = load_sweep(small_sweep(tmp_path, name="again.toml"))
    assert [r.run_id for r in again.runs] == [r.run_id for r in sw.runs]


def test_wall_time_fields_are_the_only_exclusions():
    assert is_wall_time_field("wall_time_s") and is_wall_time_field("timing_us_per_agent_step.solve")
    assert not is_wall_time_field("total_path_length_m") and not is_wall_time_field("qp_rows_mean")
    assert set(WALL_TIME_FIELDS) == {"wall_time_s", "real_time_factor", "controller_us_per_agent_step",
                                     "qp_solve_us_mean"}


def test_process_pool_and_ray_give_identical_rows(tmp_path, monkeypatch):
    ray = pytest.importorskip("ray")
    path = small_sweep(tmp_path)
    a = run_sweep(path, tmp_path / "pool", workers=2, backend="process", progress=False)
    assert a.ran == 8 and a.failed == 0 and not a.interrupted
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        b = run_sweep(path, tmp_path / "ray", backend="ray", progress=False)
    finally:
        ray.shutdown()
    assert b.ran == 8 and b.failed == 0
    rows_a, rows_b = read_csv(a.csv_path), read_csv(b.csv_path)
    assert [r["status"] for r in rows_a] == ["done"] * 8
    # the row order is the sweep's, whatever order the runs finished in
    assert [r["index"] for r in rows_b] == [str(i) for i in range(8)]
    assert list(rows_a[0]) == list(rows_b[0])  # same columns
    assert identity(rows_a) == identity(rows_b)  # every field but the wall-time ones, as text
    # the runs differ from each other, so the comparison means something
    assert len({r["total_path_length_m"] for r in rows_a}) > 1
    for r in rows_a:
        assert r["engine"] == "ideal" and r["interrupted"] == "false"
        assert float(r["min_pair_distance_m"]) >= 0.5
        assert (tmp_path / "pool" / r["run_dir"] / "trajectory.npz").is_file()
        assert not (tmp_path / "pool" / r["run_dir"] / "recording.rrd").exists()  # off by default


def test_interrupted_sweep_resumes_without_rerunning(tmp_path):
    path = small_sweep(tmp_path)
    out = tmp_path / "out"
    finished = []
    stop = {"now": False}

    def on_result(spec, reply):
        if reply["status"] == "done":
            finished.append(spec.run_id)
        if len(finished) >= 3:
            stop["now"] = True

    first = run_sweep(path, out, workers=2, progress=False, should_stop=lambda: stop["now"], on_result=on_result)
    assert first.interrupted and 3 <= first.ran < 8
    rows = read_csv(first.csv_path)
    assert len(rows) == 8
    assert sorted(r["run_id"] for r in rows if r["status"] == "done") == sorted(finished)
    assert {r["status"] for r in rows if r["status"] != "done"} == {"pending"}
    stamps = {rid: (out / "runs" / rid / "summary.json").stat().st_mtime_ns for rid in finished}

    second_ran = []
    second = run_sweep(path, out, workers=2, progress=False, on_result=lambda s, r: second_ran.append(s.run_id))
    assert second.skipped == len(finished) and second.ran == 8 - len(finished) and not second.interrupted
    assert not set(second_ran) & set(finished)  # finished runs were not run again
    for rid, st in stamps.items():
        assert (out / "runs" / rid / "summary.json").stat().st_mtime_ns == st
    assert [r["status"] for r in read_csv(second.csv_path)] == ["done"] * 8

    third = run_sweep(path, out, workers=2, progress=False)
    assert third.ran == 0 and third.skipped == 8


def test_sigterm_ends_the_cli_cleanly_and_it_resumes(tmp_path):
    path = small_sweep(tmp_path, duration=2.0)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "ftcbf_mj.cli", "sweep", str(path), "--out", str(out), "--workers", "1", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not list(out.glob("runs/*/summary.json")):
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "interrupted by SIGTERM" in stderr and "Traceback" not in stderr
    done = [p.parent.name for p in out.glob("runs/*/summary.json")]
    assert 1 <= len(done) < 8
    for rid in done:  # only finished runs were stored
        assert json.loads((out / "runs" / rid / "summary.json").read_text())["interrupted"] is False
    rows = read_csv(out / "results.csv")
    assert sum(r["status"] == "done" for r in rows) == len(done)
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert f"({len(done)} resumed, {8 - len(done)} now)" in res.stdout


def test_unknown_key_fails_before_any_run(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(SMALL.replace("{duration}", "1.0") + '"controller.no_such_key" = [1, 2]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
    assert "controller.no_such_key: unknown key" in err
    assert not out.exists()  # nothing ran, nothing was written
    # the same through a real process: exit 2, one line, no traceback
    res = subprocess.run([sys.executable, "-m", "ftcbf_mj.cli", "sweep", str(bad), "--out", str(out)],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "Traceback" not in res.stderr
    assert not out.exists()


@pytest.mark.parametrize("text, key", [
    ('seeds = [1]\nbogus = 1\n', "bogus: unknown key"),
    ('seeds = [-1]\n', "seeds: must be a non-empty list of integers >= 0"),
    ('[grid]\n"controller.mu" = []\n', "grid.controller.mu: must be a non-empty list"),
    ('[grid]\n"controller.mu" = 2.0\n', "grid.controller.mu: must be a non-empty list"),
    ('[grid]\n"seed" = [1, 2]\n', "seed: use the top-level 'seeds"),
    ('[grid]\n"controller.mu" = [0.5]\n', "controller.mu"),  # mu must be > 1
])
def test_bad_sweep_files_are_one_line(tmp_path, text, key):
    p = tmp_path / "s.toml"
    p.write_text(f'scene = "{SCENE.as_posix()}"\n' + text)
    with pytest.raises(SceneError) as e:
        load_sweep(p)
    assert key in str(e.value) and "\n" not in str(e.value)


def test_missing_base_scene_is_one_line(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('scene = "nowhere.toml"\n')
    with pytest.raises(SceneError, match="scene: no such scene file"):
        load_sweep(p)


def test_shipped_sweep_files_validate():
    for p in sorted((ROOT / "scenes" / "sweeps").glob("*.toml")):
        assert load_sweep(p).runs
