"""Recording tests on synthetic data: files verify, values read back, kill-safety for real."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import warnings

import numpy as np
import pytest
import rerun as rr

from ftcbf_mj import recording as R
from ftcbf_mj.testing.runs import synthetic_run


@pytest.fixture(autouse=True)
def _strict():
    rr.set_strict_mode(True)  # bad data raises instead of being dropped with a warning
    yield
    rr.set_strict_mode(False)


def _record(path, n=6, steps=90, chunk=30, **kw):
    static, chunks, events = synthetic_run(n, steps, chunk=chunk)
    with R.Recorder(path, static, recording_id="test", **kw) as rec:
        for c in chunks:
            rec.log_chunk(c)
        rec.log_events(events)
    return static, chunks, events


def _batches(path, entity, is_static=False):
    out = []
    for c in R._chunks(path, "/" + entity.strip("/"), is_static):
        if str(c.entity_path).strip("/") == entity.strip("/"):
            out.append(c.to_record_batch())
    return out


def test_written_rrd_verifies(tmp_path):
    p = tmp_path / "run.rrd"
    _record(p)
    ok, out = R.verify(p)  # footers checked too: a closed recording is complete
    assert ok, out


def test_min_distance_round_trip_and_safety_line(tmp_path):
    p = tmp_path / "run.rrd"
    static, chunks, _ = synthetic_run(5, 60, chunk=20)
    chunks[1].min_distance[3:7] = np.nan  # nan steps are not logged
    with R.Recorder(p, static) as rec:
        for c in chunks:
            rec.log_chunk(c)
    t_all = np.concatenate([c.t for c in chunks])
    md_all = np.concatenate([c.min_distance for c in chunks])
    ok = np.isfinite(md_all)
    t, v = R.read_scalar_series(p, "metrics/min_distance")
    np.testing.assert_allclose(t, t_all[ok], atol=1e-9)
    np.testing.assert_array_equal(v, md_all[ok])
    t, v = R.read_scalar_series(p, "metrics/safety_distance")
    assert len(t) == len(t_all) and np.all(v == static.safety_distance)


def test_every_agent_has_its_entities_and_series(tmp_path):
    p = tmp_path / "run.rrd"
    static, chunks, _ = _record(p, n=7)
    n = len(static.agent_names)
    ents = set(R.list_entities(p))
    for e in ["/world", "/world/arena", "/world/goals/outline", "/world/safe_sets", "/world/obstacles/outline",
              "/world/starts", "/world/fleet/bodies", "/world/fleet/points", "/world/fleet/headings",
              "/world/fleet/commands", "/world/fleet/sensing", "/world/trails", "/world/links/constrained",
              "/world/links/dropped", "/metrics/min_distance", "/metrics/safety_distance", "/events",
              "/scene/toml", "/scene/params"]:
        assert e in ents, e
    for q in list(R.SERIES_QUANTITIES) + ["input_bound"]:
        assert f"/agents/{q}" in ents
        names = [x.removesuffix(" bound") for x in R._series_names(p, f"/agents/{q}")]
        assert names == static.agent_names
    # every agent's body is an instance, every step; class id = agent index (static style)
    rows = 0
    for rb in _batches(p, "world/fleet/bodies"):
        for centres in rb.column("Ellipses2D:centers").to_pylist():
            assert len(centres) == n
            rows += 1
    assert rows == sum(len(c.step) for c in chunks)
    (style,) = _batches(p, "world/fleet/bodies", is_static=True)
    assert style.column("Ellipses2D:class_ids").to_pylist()[-1] == list(range(n))
    np.testing.assert_allclose(np.array(style.column("Ellipses2D:half_sizes").to_pylist()[-1])[:, 0], static.radii)
    # headings only for differential-drive agents
    dd = [i for i, k in enumerate(static.kinds) if k == "diffdrive"]
    for rb in _batches(p, "world/fleet/headings"):
        assert {len(x) for x in rb.column("LineStrips2D:strips").to_pylist()} == {len(dd)}
    # per-agent read-back through the agents/<name>/<q> alias equals what was logged
    V = np.concatenate([c.V for c in chunks])
    for i, name in enumerate(static.agent_names):
        t, v = R.read_scalar_series(p, f"agents/{name}/V")
        np.testing.assert_allclose(v, V[:, i])
    t, v = R.read_scalar_series(p, "agents/input_bound")
    assert v.shape == (len(V), n) and np.allclose(v, static.input_bound[None, :])
    # the annotation context names and colours every agent
    ctx = _batches(p, "world", is_static=True)
    assert any("AnnotationContext:context" in rb.schema.names for rb in ctx)


def test_margin_alone_is_a_gap_and_links_may_be_empty(tmp_path):
    p = tmp_path / "run.rrd"
    static, chunks, _ = synthetic_run(3, 20, chunk=20)
    c = chunks[0]
    c.margin[:, 2] = np.inf  # agent 2 alone
    keep = c.link_step >= 10  # no links in the first 10 steps
    c.link_step, c.link_i, c.link_j, c.link_constrained = (a[keep] for a in
                                                             (c.link_step, c.link_i, c.link_j, c.link_constrained))
    with R.Recorder(p, static) as rec:
        rec.log_chunk(c)
    t, v = R.read_scalar_series(p, "agents/agent_2/margin")
    assert len(t) == 20 and np.all(np.isnan(v))
    t, v = R.read_scalar_series(p, "agents/agent_0/margin")
    np.testing.assert_allclose(v, c.margin[:, 0])
    t, v = R.read_scalar_series(p, "metrics/links_constrained")
    assert np.all(v[:10] == 0)
    assert R.verify(p)[0]


def test_single_agent_and_many_agents(tmp_path):
    p1 = tmp_path / "one.rrd"
    _record(p1, n=1, steps=20, chunk=10)
    assert R.verify(p1)[0]
    assert R.read_scalar_series(p1, "metrics/min_distance")[0].size == 0  # nan when alone: not logged
    p2 = tmp_path / "many.rrd"
    _record(p2, n=120, steps=20, chunk=10)
    ents = set(R.list_entities(p2))
    assert "/world/fleet/sensing" not in ents  # skipped above 50 agents
    assert "/world/links/constrained" in ents
    assert R.verify(p2)[0]


def test_events_are_text_log_entries_with_levels(tmp_path):
    p = tmp_path / "run.rrd"
    static, _, _ = synthetic_run(3, 10, chunk=10)
    evs = [R.Event(0.5, 25, 1, "contact", "agent_1 touched agent_2"),
           R.Event(0.1, 5, None, "deadlock", "stalled"),
           R.Event(0.7, 35, 0, "goal_reached", "in goal"),
           R.Event(0.8, 40, 2, "fault", "NaN state"),
           R.Event(0.9, 45, 2, "something_new", "unknown kind")]
    with R.Recorder(p, static) as rec:
        rec.log_events(evs)
    rows = []
    for rb in _batches(p, "events"):
        rows += list(zip(rb.column("TextLog:text").to_pylist(), rb.column("TextLog:level").to_pylist()))
    texts = [r[0][0] for r in rows]
    levels = [r[1][0] for r in rows]
    assert texts[0].startswith("[deadlock] fleet") and levels[0] == "WARN"
    assert dict(zip([t.split("]")[0][1:] for t in texts], levels)) == {
        "deadlock": "WARN", "contact": "ERROR", "goal_reached": "INFO", "fault": "CRITICAL", "something_new": "INFO"}


def test_line_strips_are_the_arrays_the_sdk_builds():
    from ftcbf_mj.recording.arrow import line_strips
    rng = np.random.default_rng(3)
    for k, m in ((0, 2), (1, 2), (7, 2), (5, 4)):
        pts = rng.normal(size=(k, m, 2))
        sdk = rr.components.LineStrip2DBatch(pts.astype(np.float32)).as_arrow_array()
        assert line_strips(pts).equals(sdk), (k, m)


def _rows_by_step(path, entity, column):
    rows = {}
    for rb in _batches(path, entity):
        for k, v in zip(rb.column("step").to_pylist(), rb.column(column).to_pylist()):
            rows[k] = v
    return rows


def test_strips_and_annotation_context_read_back_as_rebuilt_here(tmp_path):
    """Trails, links and headings (built in columns, not by the SDK's per-strip loop) hold the points
    rebuilt here from the chunks; the annotation context equals the SDK's own from ClassDescriptions."""
    p = tmp_path / "run.rrd"
    static, chunks, _ = _record(p, n=5, steps=40, chunk=20)  # trail stride 1 at 5 agents
    n = len(static.agent_names)
    pos = np.concatenate([c.position for c in chunks]).astype(np.float32)
    trails = _rows_by_step(p, "world/trails", "LineStrips2D:strips")
    assert sorted(trails) == list(range(len(pos)))
    for k, strips in trails.items():  # agent i's segment: its position one step before (itself at 0) -> now
        np.testing.assert_array_equal(np.array(strips, np.float32), np.stack([pos[max(k - 1, 0)], pos[k]], axis=1))
    for name, want in (("constrained", True), ("dropped", False)):
        links = _rows_by_step(p, f"world/links/{name}", "LineStrips2D:strips")
        for c in chunks:
            for row, k in enumerate(c.step):
                m = (c.link_step == row) & (c.link_constrained == want)
                expect = np.stack([pos[k, c.link_i[m]], pos[k, c.link_j[m]]], axis=1)
                np.testing.assert_array_equal(np.array(links[k], np.float32).reshape(-1, 2, 2), expect)
    dd = [i for i, kind in enumerate(static.kinds) if kind == "diffdrive"]
    heading = np.concatenate([c.heading for c in chunks]).astype(np.float32)
    r = static.radii[dd].astype(np.float32)
    for k, strips in _rows_by_step(p, "world/fleet/headings", "LineStrips2D:strips").items():
        tip = pos[k, dd] + 1.6 * np.stack([np.cos(heading[k, dd]) * r, np.sin(heading[k, dd]) * r], axis=-1)
        np.testing.assert_allclose(np.array(strips), np.stack([pos[k, dd], tip], axis=1), rtol=1e-6)
    (ctx,) = [rb for rb in _batches(p, "world", is_static=True) if "AnnotationContext:context" in rb.schema.names]
    colors = R.agent_colors(n)
    sdk = rr.AnnotationContext([rr.ClassDescription(info=rr.AnnotationInfo(id=i, label=a, color=colors[i]))
                                for i, a in enumerate(static.agent_names)])
    (want,) = [b.as_arrow_array() for b in sdk.as_component_batches() if "context" in str(b.component_descriptor())]
    assert ctx.column("AnnotationContext:context").to_pylist()[-1] == want.to_pylist()  # one batch of one context


def test_blueprint_builds_for_all_sizes():
    for n in (1, 10, 300):
        static, _, _ = synthetic_run(n, 2, chunk=2)
        assert R.make_blueprint(static) is not None


CHILD = textwrap.dedent("""
    import sys, time
    from ftcbf_mj import recording as R
    from ftcbf_mj.testing.runs import synthetic_run
    static, chunks, _ = synthetic_run(10, 300, chunk=50)
    rec = R.Recorder(sys.argv[1], static, recording_id="killed")
    for k, c in enumerate(chunks):
        rec.log_chunk(c)
        print(k, int(c.step[-1]), flush=True)
        if k == 2:
            time.sleep(120)  # killed here, with three chunks logged
""")


def test_sigkill_leaves_a_readable_recording_with_every_logged_chunk(tmp_path):
    p = tmp_path / "killed.rrd"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(p)], stdout=subprocess.PIPE, text=True)
    try:
        lines = [proc.stdout.readline().split() for _ in range(3)]
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert [int(x[0]) for x in lines] == [0, 1, 2]
    last_step = int(lines[-1][1])
    # A killed writer cannot write the RRD footer (an index appended on close); the data must load.
    ok, out = R.verify(p, check_footers=False)
    assert ok, out
    ok_strict, out_strict = R.verify(p)
    assert ok_strict or "footer" in out_strict.lower(), out_strict
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "RRD file has no footer" from the reader
        t, v = R.read_scalar_series(p, "metrics/safety_distance")
        steps_logged = 3 * 50
        assert len(t) == steps_logged == last_step + 1
        t, v = R.read_scalar_series(p, "agents/agent_4/V")
        assert len(t) == steps_logged
        assert "/world/fleet/bodies" in R.list_entities(p)
