"""Controller presets (scene/presets.py): the table, the order keys resolve in, the warning, and
what the paper preset's QP looks like (checked against the printed rows, written out here)."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest

from ftcbf_mj.cli import main
from ftcbf_mj.control import FleetController
from ftcbf_mj.errors import SceneError
from ftcbf_mj.inputs import fleet_params
from ftcbf_mj.options import CONTROLLER_PRESETS
from ftcbf_mj.scene import ControllerParams, SceneWarning, load_scene
from ftcbf_mj.scene.presets import PRESET_WARNINGS, PRESETS
from ftcbf_mj.sensing import Observations

ROOT = Path(__file__).resolve().parents[1]
PAPER_SCENE = ROOT / "scenes" / "paper_antipodal.toml"

# The printed QP (11), key by key, written out independently of scene/presets.py.
PRINTED = {
    "weight_smoothing": 0.0, "clf_normalization": "paper", "estimator": "raw",
    "velocity_filter": 0.0, "neighbor_velocity": "filtered", "inside_reach": "paper",
    "neighbor_policy": "noncooperative_plain", "tracking_margin": 0.0, "holonomic_accel_limit": 0.0,
    "diffdrive_accel_limit": 0.0, "speed_limit": 0.0, "goal_damping": 0.0, "deadlock_bias": 0.0,
    "deadlock_anticipation": 0.0, "deadlock_anticipation_rate_limited": 0.0, "yield_margin": 0.0,
    "safe_set_tightening": False, "surprise_margin": False, "slack_bounds": "free", "row_reachability": "none",
    "pair_braking": "symmetric",
}


def _load(*overrides: str, source=PAPER_SCENE):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        return load_scene(source, list(overrides))


def test_the_table_names_only_controller_keys_with_their_types():
    assert tuple(PRESETS) == CONTROLLER_PRESETS
    fields = {f.name: f for f in dataclasses.fields(ControllerParams)}
    defaults = ControllerParams()
    for name, table in PRESETS.items():
        for key, value in table.items():
            assert key in fields and key != "preset", (name, key)
            default = getattr(defaults, key)  # "auto" stands for a number resolved by the reader
            assert type(value) is (float if default == "auto" else type(default)), (name, key)
    assert PRESETS["default"] == {}


def test_paper_preset_turns_every_addition_off():
    sc = _load("controller.preset=paper")
    for a in sc.agents:
        c = a.controller
        assert c.preset == "paper"
        for key, value in PRINTED.items():
            assert getattr(c, key) == value, key
    assert set(PRESETS["paper"]) == set(PRINTED)  # no addition forgotten on either side
    # the paper's own parameters are the scene's, untouched
    c = sc.agents[0].controller
    assert (c.fixed_time, c.safety_distance, c.sensing_radius, c.measurement_error, c.input_limit) == (5, .5, 1.5, .2, 10)


def test_default_preset_is_todays_controller():
    c = _load().agents[0].controller
    assert _load("controller.preset=default").agents[0].controller == c and c.preset == "default"
    d = ControllerParams()
    for key in PRINTED:
        # "auto" resolves to 0 in the paper scene (no differential drives): test_scene_reader checks it
        assert getattr(c, key) == (0.0 if getattr(d, key) == "auto" else getattr(d, key)), key


def test_keys_beside_the_preset_win_wherever_they_are_set():
    sc = _load("controller.preset=paper", "controller.weight_smoothing=0.3")  # --set beside it
    assert sc.agents[0].controller.weight_smoothing == 0.3
    assert sc.agents[0].controller.velocity_filter == 0.0  # the rest stays the preset's
    text = PAPER_SCENE.read_text().replace("[controller]\n", '[controller]\npreset = "paper"\nslack_bounds = "discrete"\n')
    c = _load(source=text).agents[0].controller
    assert c.preset == "paper" and c.slack_bounds == "discrete" and c.weight_smoothing == 0.0


def test_an_agent_preset_applies_to_that_agent_and_scene_keys_still_win():
    data = {
        "duration": 1.0,
        "controller": {"measurement_error": 0.1, "weight_smoothing": 0.2},
        "agents": [
            {"start": [0.0, 0.0], "goal": [5.0, 0.0], "preset": "paper"},
            {"start": [0.0, 2.0], "goal": [5.0, 2.0], "preset": "paper", "velocity_filter": 0.05},
            {"start": [0.0, 4.0], "goal": [5.0, 4.0]},
        ],
    }
    a0, a1, a2 = (a.controller for a in _load(source=data).agents)
    assert a0.preset == a1.preset == "paper" and a2.preset == "default"
    assert a0.weight_smoothing == 0.2  # the scene's key beats the agent's preset
    assert a0.inside_reach == "paper" and a0.velocity_filter == 0.0
    assert a1.velocity_filter == 0.05  # the agent's key beats everything
    assert a2.inside_reach == "robust" and a2.weight_smoothing == 0.2


@pytest.mark.parametrize("bad, hint", [("papr", " (did you mean 'paper'?)"), ("Paper", " (did you mean 'paper'?)"),
                                       ("mpc", "")])
def test_an_unknown_preset_is_one_line_with_a_suggestion(bad, hint):
    with pytest.raises(SceneError) as info:
        _load(f"controller.preset={bad}")
    assert str(info.value) == (f"{PAPER_SCENE}: controller.preset: must be one of 'default', 'paper', got '{bad}'"
                               f"{hint} (the value given by --set)")


def test_the_cli_refuses_an_unknown_preset_with_exit_2(tmp_path, capsys):
    code = main(["run", str(PAPER_SCENE), "--engine", "ideal", "--out", str(tmp_path / "r"),
                 "--set", "controller.preset=papr"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error: ") and "did you mean 'paper'" in err[0]
    assert not (tmp_path / "r").exists()


def test_the_paper_preset_warns_once_with_its_figure(tmp_path, capsys):
    code = main(["validate", str(PAPER_SCENE), "--set", "controller.preset=paper"])
    err = [x for x in capsys.readouterr().err.splitlines() if x.startswith("warning:")]
    assert code == 0 and len(err) == 1
    assert "controller.preset: " + PRESET_WARNINGS["paper"] in err[0]
    assert "unsafe in discrete time" in err[0] and " m " in err[0] and "collisions" in err[0]
    main(["validate", str(PAPER_SCENE)])
    assert "warning:" not in capsys.readouterr().err


def _two_agents(preset: str, **controller):
    return _load(source={
        "duration": 1.0,
        "controller": {"preset": preset, "measurement_error": 0.1, **controller},
        "agents": [
            {"start": [0.0, 0.0], "goal": [5.0, 0.0],
             "safe_set": {"ellipse": {"center": [2.5, 0.0], "semi_axes": [4.0, 2.0]}}},
            {"start": [1.0, 0.0], "goal": [-5.0, 0.0], "avoids_agents": False},
        ],
    })


def _obs(x, v_own, est_j, v_j):
    return Observations(own_position=np.asarray(x, float), own_velocity=np.asarray(v_own, float),
                        own_heading=np.zeros(2), pair_i=np.array([0]), pair_j=np.array([1]),
                        est_position=np.asarray([est_j], float), est_velocity=np.asarray([v_j], float),
                        est_velocity_recent=np.asarray([[9.0, 9.0]]))


def test_the_paper_presets_qp_is_the_printed_one():
    """Agent 0 next to an agent that does not avoid, its estimate inside the reach: under the paper
    preset the QP is (11) as printed (one row (11e) with a free slack, D = d_s + eps, no cone rows,
    (11d) with right-hand side 0, cost 1/2 w_u |v|^2 only); under the default the additions show."""
    x = np.array([[0.0, 0.0], [0.55, 0.1]])
    est, vj = [0.55, 0.0], [-1.0, 0.5]
    ctrl = FleetController(fleet_params(_two_agents("paper")))
    ctrl._u_prev[:] = 3.0  # a previous command: the smoothing cost would pull toward it
    qp, _ = ctrl.assemble(_obs(x, np.zeros((2, 2)), est, vj))
    p = ctrl.p
    col = p.pair_base
    r = np.array([0.0, 0.0]) - np.array(est)
    D = 0.5 + 0.1
    assert qp.active[0, col] and not qp.active[0, col + 1]  # one row, no cone pair
    np.testing.assert_allclose(qp.A[0, col], -2 * r)
    assert qp.c[0, col] == pytest.approx(D ** 2 - r @ r)  # reach d_s + eps: no surprise margin
    assert qp.b[0, col] == pytest.approx(-2 * r @ np.array(vj))  # the factor 2, the one estimate
    assert qp.slack_lo[0, col] == -np.inf and qp.slack_hi[0, col] == np.inf  # free slack
    k = p.safe_base
    assert qp.b[0, k] == 0.0 and qp.slack_lo[0, k] == -np.inf and qp.slack_hi[0, k] == np.inf
    np.testing.assert_allclose(qp.v_w[0], [0.1, 0.1])  # w_u only
    np.testing.assert_allclose(qp.v_f[0], [0.0, 0.0])  # no pull toward the previous command

    ctrl = FleetController(fleet_params(_two_agents("default")))
    ctrl._u_prev[:] = 3.0
    qp, _ = ctrl.assemble(_obs(x, np.zeros((2, 2)), est, vj))
    assert qp.active[0, col] and qp.active[0, col + 1]  # cone rows inside the (larger) reach
    assert qp.b[0, k] < 0.0 and qp.slack_lo[0, k] == 0.0 and np.isfinite(qp.slack_hi[0, k])
    np.testing.assert_allclose(qp.v_w[0], [0.4, 0.4])
    np.testing.assert_allclose(qp.v_f[0], [-0.9, -0.9])
