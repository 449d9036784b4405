"""Terrain vocabulary, footholds, posture, heading hold and the trapezoidal swing.

Generation is deterministic from the seed; the exact height function agrees with
MuJoCo's own ray casts on the built scene; the pure maths of the foothold
tracker, the posture and the heading loop are checked against values worked
by hand; short closed-loop walks check the task in the loop.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from comet_sim.base.config import ConfigError
from comet_sim.controllers.heading import HeadingHold, wrap_angle, yaw_from_quat
from comet_sim.gaits.foothold import FootholdTracker, stance_plane_prediction
from comet_sim.gaits.gait import GaitConfig, cycloid, trapezoid
from comet_sim.gaits.posture import fit_plane, gravity_shift, plane_attitude, rigid_offsets
from comet_sim.gaits.reference import ReferencePipeline
from comet_sim.plants.config import PlantConfig
from comet_sim.plants import terrain as T


def _cfg(**kw) -> PlantConfig:
    return PlantConfig(**kw)


# --------------------------------------------------------------------------- generation
@pytest.mark.parametrize("kind,kw", [("rough", dict(terrain_scale=0.5, terrain_amplitude=0.05)),
                                     ("obstacles", {}), ("course", {}), ("slope", {}), ("steps", {})])
def test_generation_is_deterministic_from_the_seed(kind, kw):
    a, b = T.make_terrain(_cfg(terrain=kind, seed=3, **kw)), T.make_terrain(_cfg(terrain=kind, seed=3, **kw))
    assert a.boxes == b.boxes
    assert (a.hfield is None) == (b.hfield is None)
    if a.hfield is not None:
        assert all(np.array_equal(x, y) for x, y in zip(a.hfield, b.hfield))
    if kind in ("rough", "obstacles", "course"):           # random parts follow the seed
        c = T.make_terrain(_cfg(terrain=kind, seed=4, **kw))
        differs = c.boxes != a.boxes or (a.hfield is not None and not np.array_equal(a.hfield[2], c.hfield[2]))
        assert differs


@pytest.mark.parametrize("kind,kw", [("rough", dict(terrain_scale=0.5, terrain_amplitude=0.05)),
                                     ("obstacles", {}), ("course", {}), ("slope", dict(slope_deg=15.0)),
                                     ("steps", dict(terrain_direction="down"))])
def test_a_backward_walk_meets_the_feature_behind_it(kind, kw):
    """The feature lies along the walk: for a backward walk it is the forward one mirrored onto -x
    (the scenario sets terrain_behind from the gait's direction); the benchmark's field is not."""
    from comet_sim.sim.scenario import walk_config
    keys = dict(terrain=kind, seed=3, **kw)
    ahead = T.make_terrain(walk_config(dict(keys)).plant_config())
    behind = T.make_terrain(walk_config(dict(keys, direction="backward")).plant_config())
    x = np.linspace(-11.0, 11.0, 441)
    ys = (-1.3, 0.0, 0.7)
    if ahead.hfield is not None:       # on the grid's nodes (a mirrored cell splits along the other diagonal)
        gx, gy = ahead.hfield[0], ahead.hfield[1]
        x = gx[np.abs(gx) <= 11.0]
        ys = tuple(gy[[0, len(gy) // 3, -1]])
    for y in ys:
        assert np.allclose(behind.height(-x, y), ahead.height(x, y), atol=1e-9)
    assert not np.allclose(behind.height(x, 0.0), ahead.height(x, 0.0))
    legacy = [T.make_terrain(walk_config(dict(terrain="rough", direction=d)).plant_config()).hfield[2]
              for d in ("forward", "backward")]
    assert np.array_equal(*legacy)


def test_fractal_rough_has_its_amplitude_and_starts_flat():
    t = T.make_terrain(_cfg(terrain="rough", terrain_scale=0.5, terrain_amplitude=0.05, seed=1, terrain_run_in=2.5))
    xs, ys, z = t.hfield
    ahead = xs > 4.0
    assert np.isclose(np.abs(z[:, ahead]).max(), 0.05, rtol=0.02)   # the peak of the field itself
    assert np.all(z[:, xs < 2.5] == 0.0)                             # flat run-in under the robot
    assert t.start_height == 0.0


def test_slope_profile_has_the_angle_and_rounded_ends():
    c = _cfg(terrain="slope", slope_deg=20.0, terrain_length=10.0, slope_blend_m=4.0, terrain_run_in=2.5,
             terrain_half_m=20.0)
    t = T.make_terrain(c)
    tan = math.tan(math.radians(20.0))
    x = np.array([7.4, 7.6])                          # mid-ramp (the straight part is 6.5 .. 8.5)
    assert np.isclose(np.diff(t.profile(x))[0] / 0.2, tan, rtol=1e-6)
    assert np.isclose(t.profile(2.5 + 10.0 + 3.0), tan * (10.0 - 4.0))     # plateau height t (L - Lb)
    assert t.profile(2.0) == 0.0
    down = T.make_terrain(dataclasses.replace(c, terrain_direction="down"))
    assert np.isclose(down.start_height, tan * 6.0) and np.isclose(down.profile(20.0), 0.0, atol=1e-12)


def test_steps_up_and_down():
    up = T.make_terrain(_cfg(terrain="steps", step_rise=0.1, step_run=1.0, terrain_length=5.0, terrain_run_in=2.5))
    assert np.allclose(up.profile([2.4, 2.6, 3.6, 7.6, 11.0]), [0.0, 0.1, 0.2, 0.5, 0.5])
    dn = T.make_terrain(_cfg(terrain="steps", step_rise=0.1, step_run=1.0, terrain_length=5.0,
                             terrain_run_in=2.5, terrain_direction="down"))
    assert np.allclose(dn.profile([0.0, 2.6, 3.6, 7.6]), [0.5, 0.4, 0.3, 0.0])


def test_height_function_matches_mujoco():
    mujoco = pytest.importorskip("mujoco")
    from comet_sim.plants.comet3 import Comet3
    rng = np.random.default_rng(0)
    for kw in (dict(terrain="rough", terrain_scale=0.5, terrain_amplitude=0.05), dict(terrain="rough"),
               dict(terrain="course"), dict(terrain="slope", terrain_direction="down", slope_deg=20.0)):
        r = Comet3(PlantConfig(**kw))
        xs, ys = rng.uniform(3.0, 11.5, 60), rng.uniform(-2.0, 2.0, 60)
        g = np.zeros(1, np.int32)
        ray = np.array([10.0 - mujoco.mj_ray(r.m, r.d, np.array([x, y, 10.0]), np.array([0.0, 0.0, -1.0]),
                                              None, 1, -1, g) for x, y in zip(xs, ys)])
        assert np.abs(ray - r.terrain.height(xs, ys)).max() < 1e-6, kw      # float32 heightfield data


def test_robot_starts_standing_on_the_terrain():
    from comet_sim.plants.comet3 import Comet3
    r = Comet3(PlantConfig(terrain="steps", terrain_direction="down", step_rise=0.1, terrain_length=5.0))
    flat = Comet3(PlantConfig())
    assert np.isclose(r.chassis_pos()[2] - flat.chassis_pos()[2], 0.5)


# --------------------------------------------------------------------------- limits
def test_limits():
    down, up = T.leg_reach()
    assert 0.15 < down < 0.3 and 0.1 < up < 0.25
    assert T.max_slope_deg(4.0, 0.10) > T.max_slope_deg(2.0, 0.10) > T.max_slope_deg(0.0, 0.10)
    with pytest.raises(ConfigError, match=r"slope_deg: .*allowed range \[0, "):
        T.check_terrain(_cfg(terrain="slope", slope_deg=40.0), step_height=0.10)
    T.check_terrain(_cfg(terrain="slope", slope_deg=30.0), step_height=0.10)     # 30 deg with a 4 m blend
    with pytest.raises(ConfigError, match=r"step_rise: .*allowed range \[0.01, 0.1\] m"):
        T.check_terrain(_cfg(terrain="steps", step_rise=0.12), step_height=0.10)
    with pytest.raises(ConfigError, match="obstacle_height"):
        T.check_terrain(_cfg(terrain="obstacles", obstacle_height=0.15), step_height=0.10)
    with pytest.raises(ConfigError, match=r"terrain_length: .*beyond the arena.*allowed range \[0.5, 175\] m"):
        T.check_terrain(_cfg(terrain="steps", terrain_length=190.0, terrain_run_in=20.0), step_height=0.10)


# --------------------------------------------------------------------------- swing profile
def test_trapezoid_profile():
    tau = np.linspace(0.0, 1.0, 20001)
    p = trapezoid(tau)
    v = np.gradient(p, tau)
    assert p[0] == 0.0 and np.isclose(p[-1], 1.0) and np.all(np.diff(p) >= 0)
    assert abs(v[0]) < 1e-3 and abs(v[-1]) < 1e-3
    assert np.isclose(v.max(), 4.0 / 3.0, rtol=1e-4)                      # cycloid peaks at 2
    assert np.isclose(np.gradient(cycloid(tau), tau).max(), 2.0, rtol=1e-4)


def test_trapezoid_cuts_the_peak_shoulder_rate():
    rates = {}
    for prof in ("cycloid", "trapezoid"):
        pipe = ReferencePipeline(GaitConfig(swing_profile=prof), duration=30.0, start_time=1.0)
        rates[prof] = np.abs(np.diff(pipe.joint[:, 0::3], axis=0)).max() / pipe.ts
    assert math.degrees(rates["cycloid"]) == pytest.approx(41.05, abs=0.05)
    assert 0.35 < 1 - rates["trapezoid"] / rates["cycloid"] < 0.40        # 37 %


# --------------------------------------------------------------------------- footholds
def test_stance_plane_prediction():
    xy = np.array([[1.8, 0.9], [0.0, 0.9], [-1.8, 0.9], [1.8, -0.9], [0.0, -0.9], [-1.8, -0.9]])
    o = 0.1 * xy[:, 0] + 0.02                                         # a plane rising forward
    stance = np.array([True, False, True, True, True, False])
    assert np.allclose(stance_plane_prediction(xy, o, stance, xy), o)
    assert np.allclose(stance_plane_prediction(xy, o, np.array([1, 0, 0, 0, 0, 0], bool), xy[:2]), o[0])


def test_foothold_tracker_swing_landing_search_and_loss():
    tr = FootholdTracker("blind", reach_down=0.2, search_speed=0.1, contact_n=50.0)
    sw = np.array([True, False, False, False, False, False])
    none = np.zeros(6)
    tr.update(sw, np.full(6, 0.25), none, none, np.full(6, 0.05), 0.06)   # lift-off, halfway to +5 cm
    assert tr.o[0] == pytest.approx(0.05 * (0.25 ** 3 * (10 - 15 * 0.25 + 6 * 0.25 ** 2)))
    force = np.array([100.0, 0, 0, 0, 0, 0])
    tr.update(sw, np.full(6, 0.4), force, np.full(6, 0.03), np.full(6, 0.05), 0.06)
    assert not tr.landed[0]                                            # contact before mid-swing: ignored
    tr.update(sw, np.full(6, 0.7), force, np.full(6, 0.031), np.full(6, 0.05), 0.06)
    assert tr.landed[0] and tr.o[0] == 0.031 and tr.landings[-1] == (0, 0.05, 0.031)
    tr.update(sw, np.full(6, 0.9), none, none, np.full(6, 0.05), 0.06)
    assert tr.landed[0] and tr.o[0] == 0.031                         # pinned where it landed
    stance = np.zeros(6, bool)
    tr.update(stance, none, force, np.full(6, 0.031), none, 0.06)
    assert not tr.holding
    # a swing that ends in the air: search down, the gait holds, then lost at the reach limit
    for tau in (0.2, 0.6, 1.0):
        tr.update(sw, np.full(6, tau), none, none, np.zeros(6), 0.06)
    assert tr.o[0] == pytest.approx(0.0)                              # reached the predicted height
    tr.update(stance, none, none, none, np.zeros(6), 0.06)
    assert tr.holding and tr.searching[0] and tr.o[0] == pytest.approx(-0.1 * 0.06)
    for _ in range(40):
        tr.update(stance, none, none, none, np.zeros(6), 0.06)
    assert tr.lost[0] and not tr.holding and tr.o[0] == pytest.approx(-0.2)


# --------------------------------------------------------------------------- posture and heading
def test_posture_maths():
    pts = np.array([[1.8, 0.9, 0.2], [0.0, 0.9, 0.1], [-1.8, 0.9, 0.0], [1.8, -0.9, 0.2], [-1.8, -0.9, 0.0]])
    a, b, c = fit_plane(pts)
    assert np.allclose([a, b, c], [0.1, 0.1 / 1.8, 0.0])
    roll, pitch = plane_attitude(b, c)
    assert pitch == pytest.approx(-math.atan(0.1 / 1.8)) and roll == pytest.approx(0.0, abs=1e-12)  # nose up
    # pitching the body nose-up by -b (first order) levels the feet's plane in the chassis frame
    o = pts[:, 2] + rigid_offsets(pts[:, :2], 0.0, 0.0, -b)
    assert np.allclose(fit_plane(np.column_stack([pts[:, :2], o]))[1:], 0.0, atol=1e-12)
    s = gravity_shift(0.0, math.radians(-20.0), 0.63)                            # climbing 20 deg
    assert s[0] == pytest.approx(-0.63 * math.tan(math.radians(20.0))) and s[1] == pytest.approx(0.0, abs=1e-12)


def test_heading_hold():
    h = HeadingHold(kp=0.05, ki=0.002, omega_max=0.02)
    assert h.step(0.1, 0.06) == pytest.approx(-(0.05 * 0.1 + 0.002 * 0.1 * 0.06))   # turns back
    h2 = HeadingHold(kp=1.0, ki=1.0, omega_max=0.02)
    for _ in range(100):
        assert h2.step(1.0, 0.06) == -0.02                                             # saturated
    assert h2.integral < 0.1                                                           # no wind-up
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert yaw_from_quat([math.cos(0.2), 0, 0, math.sin(0.2)]) == pytest.approx(0.4)


# --------------------------------------------------------------------------- bad input (CLI)
BAD = {
    "slope beyond the joint ranges": (["--terrain", "slope", "--slope-deg", "35"], "slope_deg", "[0, 31.31] deg"),
    "rise higher than the swing clears": (["--terrain", "steps", "--step-rise", "0.12"], "step_rise",
                                          "[0.01, 0.1] m"),
    "terrain longer than the arena": (["--terrain", "steps", "--terrain-length", "250"], "terrain_length",
                                      "[0.5, 193.1]"),
    "stairs ending beyond the arena": (["--terrain", "steps", "--terrain-length", "190", "--terrain-run-in", "20"],
                                       "terrain_length", "[0.5, 175] m"),
    "course ending beyond the arena": (["--terrain", "course", "--step-rise", "0.01", "--step-run", "5",
                                        "--slope-deg", "20", "--slope-blend-m", "10"], "step_run", "[0.3, 0.372] m"),
    "unknown terrain": (["--terrain", "ice"], "terrain", "allowed: flat, rough, slope"),
    "map without a terrain": (["--foothold", "map"], "foothold", "needs a terrain"),
    "map of a field without relief": (["--terrain", "rough", "--terrain-amplitude", "0", "--foothold", "map"],
                                      "foothold", "terrain_amplitude is 0"),
    "map of a field without obstacles": (["--terrain", "obstacles", "--obstacle-density", "0", "--foothold", "map"],
                                         "foothold", "no obstacle"),
    "feature under the standing feet": (["--terrain", "obstacles", "--terrain-run-in", "1"], "terrain_run_in",
                                        "[1.9, 185] m"),
    "obstacles larger than their field": (["--terrain", "obstacles", "--obstacle-size", "1.01",
                                           "--terrain-length", "1"], "obstacle_size", "[0.05, 1] m"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_terrain_input_exits_2_with_one_line_and_writes_nothing(case, tmp_path, capsys):
    from comet_sim import cli
    args, field, allowed = BAD[case]
    out = tmp_path / "run"
    try:
        rc = cli.main(["walk", "--duration", "1", "--out", str(out), "--quiet", *args])
    except SystemExit as e:
        rc = int(e.code or 0)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and field in err[0] and allowed in err[0], err
    assert not out.exists() and list(tmp_path.iterdir()) == []


#: terrains whose error names a key and a range: each end of the printed range must be accepted
RANGE_CASES = [
    dict(terrain="slope", slope_blend_m=1.0, slope_deg=18.8),
    dict(terrain="slope", slope_blend_m=0.5, slope_deg=17.6),
    dict(terrain="course", step_rise=0.01, step_run=5.0, slope_deg=20.0, slope_blend_m=10.0),
    dict(terrain="course", step_rise=0.01, step_run=2.0),
    dict(terrain="course", terrain_run_in=190.0),
    dict(terrain="slope", terrain_length=100.0, terrain_run_in=150.0),
    dict(terrain="obstacles", obstacle_size=2.0, terrain_length=0.5),
    dict(terrain="steps", terrain_run_in=1.0),
]


@pytest.mark.parametrize("kw", RANGE_CASES, ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()))
def test_a_terrain_errors_printed_range_is_accepted_at_both_ends(kw):
    """The range a terrain error prints is one the user can meet: both its ends pass (the other
    keys as given)."""
    import re

    from comet_sim.sim.scenario import walk_config
    with pytest.raises(ConfigError) as e:
        walk_config(kw)
    hit = re.search(r"allowed range \[([-0-9.e+]+), ([-0-9.e+]+)\]", str(e.value))
    assert hit, str(e.value)
    key = e.value.field
    for end in hit.groups():
        walk_config({**kw, key: float(end)})          # accepted


def test_fractal_rough_does_not_depend_on_the_walks_length():
    """The field is a function of the place, the seed and the keys: a longer walk (a larger arena)
    stands on the same ground where both grids have the same cells."""
    from comet_sim.sim.scenario import walk_config
    x = np.linspace(1.0, 9.0, 33)
    prof = {}
    for d in (60.0, 120.0, 200.0):
        t = T.make_terrain(walk_config(dict(terrain="rough", terrain_scale=0.5, terrain_amplitude=0.05, seed=3,
                                            duration=d)).plant_config())
        prof[d] = np.array([t.profile(x, y) for y in (-0.7, 0.0, 0.9)])
    assert len({T.make_terrain(walk_config(dict(terrain="rough", terrain_scale=0.5, duration=d)).plant_config())
                .half for d in prof}) == 3                     # three arenas
    assert np.allclose(prof[60.0], prof[120.0], atol=1e-12) and np.allclose(prof[60.0], prof[200.0], atol=1e-12)
    other = T.make_terrain(walk_config(dict(terrain="rough", terrain_scale=0.5, terrain_amplitude=0.05,
                                            seed=4)).plant_config())
    assert not np.allclose(other.profile(x, 0.0), prof[60.0][1])       # another seed, other ground


# --------------------------------------------------------------------------- closed loop
def _walk(**kw):
    from comet_sim.sim.scenario import walk_config
    from comet_sim.sim.walk import run_walk
    from comet_sim.sim.metrics import compute_metrics
    res = run_walk(walk_config(kw))
    return res, compute_metrics(res)


def test_flat_default_walk_uses_the_plain_task():
    from comet_sim.plants.comet3 import Comet3
    from comet_sim.sim.scenario import walk_config
    from comet_sim.sim.tasks import WalkTask, make_task
    from comet_sim.controllers.registry import make_controller
    for kw in ({}, {"terrain": "rough"}):             # flat and the benchmark's field: records unchanged
        cfg = walk_config(dict(duration=2.0, **kw))
        robot = Comet3(cfg.plant_config())
        assert type(make_task(cfg, robot, make_controller("rafc"))) is WalkTask


def test_terrain_task_with_every_feature_off_gives_the_plain_references():
    from comet_sim.plants.comet3 import Comet3
    from comet_sim.sim.scenario import walk_config
    from comet_sim.sim.terrain_task import TerrainTask
    from comet_sim.controllers.registry import make_controller
    cfg = walk_config(dict(duration=20.0, foothold="none", posture="none", heading_hold="off"))
    robot = Comet3(cfg.plant_config())
    task = TerrainTask(cfg, robot, make_controller("rafc"))
    s = robot.sensors()
    for k in (0, 50, 200, 300):
        task.p = k
        task.before_step(k, task.pipe.t[k], robot, s)
        r = task.reference(k, task.pipe.t[k], robot, s)
        assert np.allclose(r, task.pipe.sensor[k:k + task.horizon + 1], atol=1e-12, rtol=0)


def test_short_blind_walk_onto_a_slope():
    # 25 s: the front feet climb the foot of a 20 deg ramp that starts 0.2 m ahead of them
    res, m = _walk(terrain="slope", slope_deg=20.0, slope_blend_m=2.5, terrain_run_in=2.0, duration=25.0)
    assert m["status"] == "ok", m["cause"]
    assert m["foothold_mode"] == "blind" and m["posture_mode"] == "plane" and m["heading_hold"]
    assert m["height_gained_m"] > 0.01
    assert m["attitude_error_deg"]["rms"] < 2.0
    assert m["touchdown_height_error_m"]["n"] > 10 and m["touchdown_height_error_m"]["median"] < 0.01
    assert m["hydraulic_power_w"]["mean"] > 0 and m["cost_of_transport"] > 0


def test_short_backward_walk_onto_a_slope():
    res, m = _walk(terrain="slope", slope_deg=15.0, slope_blend_m=2.5, terrain_run_in=2.0, duration=25.0,
                   direction="backward")
    assert m["status"] == "ok", m["cause"]
    assert m["height_gained_m"] > 0.01 and m["progress_m"] > 0.5


def test_report_has_the_side_view_and_terrain_targets(tmp_path):
    from comet_sim import cli
    out = tmp_path / "run"
    assert cli.main(["walk", "--terrain", "steps", "--duration", "3", "--out", str(out), "--quiet", "--no-rrd"]) == 0
    page = (out / "report.html").read_text()
    assert "Side view over the terrain" in page
    assert "attitude error &lt;= 2 deg RMS" in page and "roll/pitch RMS &lt;= 1 deg" not in page
    import json
    m = json.loads((out / "metrics.json").read_text())
    assert m["foothold_mode"] == "blind" and "hydraulic_power_w" in m and "foot_slip_m" in m


def test_mirror_every_default_follows_the_heading_hold():
    from comet_sim.sim.scenario import walk_config
    g = lambda **kw: walk_config(kw).gait_config().mirror_every
    assert g() == 0 and g(terrain="rough") == 0                  # the paper's gait, records unchanged
    assert g(heading_hold="on") == 1 and g(terrain="slope", slope_deg=10.0) == 1
    assert g(heading_hold="on", mirror_every=0) == 0 and g(mirror_every=2) == 2
    assert g(heading_hold="on", yaw_rate=0.01) == 0              # turning: the order that keeps the margin
    assert g(heading_hold="on", gait="wave") == 0
    assert g(heading_hold="on", speed=0.19) == 0                 # out of reach mirrored: the plain gait
    with pytest.raises(ConfigError, match="speed"):
        walk_config(dict(mirror_every=1, speed=0.19))


@pytest.mark.parametrize("kind, kw", [("flat", {}), ("rough", {}), ("rough", {"terrain_amplitude": 0.03}),
                                      ("rough", {"terrain_scale": 0.5}), ("slope", {"slope_deg": 10.0}),
                                      ("steps", {}), ("obstacles", {}), ("course", {})])
def test_the_scenario_and_the_terrain_agree_on_what_is_adaptive(kind, kw):
    from comet_sim.sim.scenario import walk_config
    cfg = walk_config(dict(terrain=kind, **kw))
    assert cfg.terrain_adaptive() == T.make_terrain(cfg.plant_config()).adaptive


@pytest.mark.parametrize("controller", ["pid", "fuzzy-fixed"])
def test_mirrored_blocks_cancel_the_sideways_crab_under_heading_hold(controller):
    # 4 min flat with the IMU heading hold: the tetrapod's fixed order crabs sideways (pid to
    # the right, fuzzy-fixed to the left, about 0.25-0.35 m here), which no yaw loop sees;
    # its mirror image every other cycle cancels it
    lat = {}
    for mirror in (0, 1):
        _, m = _walk(controller=controller, heading_hold="on", mirror_every=mirror, duration=240.0)
        assert m["status"] == "ok"
        assert abs(m["yaw_drift_deg"]) < 4.0                     # <= 1 deg/min either way
        lat[mirror] = m["lateral_drift_m"]
    assert abs(lat[0]) > 0.2
    assert abs(lat[1]) < 0.4 * abs(lat[0])


def test_speed_hold_default_follows_the_terrain():
    from comet_sim.sim.scenario import walk_config
    from comet_sim.sim.terrain_task import needs_terrain_task
    on = lambda **kw: walk_config(kw).speed_hold_on()
    assert not on() and not on(terrain="rough") and not on(heading_hold="on")   # flat records unchanged
    assert on(terrain="slope", slope_deg=10.0) and on(terrain="steps")
    assert not on(terrain="slope", speed_hold="off") and on(speed_hold="on")
    assert needs_terrain_task(walk_config(dict(speed_hold="on", heading_hold="off")))
    with pytest.raises(ConfigError, match="speed_hold_max"):
        walk_config(dict(speed_hold_max=0.5))
    _, m = _walk(terrain="slope", slope_deg=10.0, speed=0.0, yaw_rate=0.01, duration=3.0)
    assert m["status"] == "ok" and not m["speed_hold"]            # turning in place: no travel to hold


def test_speed_hold_recovers_the_travel_on_the_default_20_deg_slope():
    """The walk's default 20 deg slope run (60 s, rafc): progress >= 80 % with the speed hold
    (measured 0.88), which only ever adds stroke speed, within its cap; 0.77 without it."""
    on_res, on_m = _walk(terrain="slope", slope_deg=20.0, duration=60.0)
    off_res, off_m = _walk(terrain="slope", slope_deg=20.0, duration=60.0, speed_hold="off")
    assert on_m["status"] == "ok" and off_m["status"] == "ok"
    assert on_m["speed_hold"] and not off_m["speed_hold"]
    extra = on_res.task_log["speed_extra"]
    assert extra.min() >= 0.0 and extra.max() <= 0.03 + 1e-12 and extra.max() > 0.0
    assert on_m["progress_ratio"] >= 0.8, on_m["progress_ratio"]
    assert on_m["progress_ratio"] > off_m["progress_ratio"] + 0.05
    assert on_m["attitude_error_deg"]["rms"] <= 2.0


def test_terrain_targets_heading_ensemble_checks_every_perturbed_run():
    """scripts/terrain_targets.py runs the heading walk as an ensemble: run i perturbed by
    i x 1e-9 rad on the first shoulder pot at tick 3; the targets hold only if every run meets them."""
    import importlib.util
    from pathlib import Path

    import numpy as np

    from comet_sim.sim.metrics import compute_metrics
    from comet_sim.sim.scenario import walk_config
    from comet_sim.sim.walk import run_walk
    path = Path(__file__).resolve().parents[1] / "scripts" / "terrain_targets.py"
    spec = importlib.util.spec_from_file_location("_terrain_targets", path)
    tt = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tt)
    from comet_sim.sim.walk import perturbed_readings
    y = np.arange(18, dtype=float)
    assert perturbed_readings(0)(3, y) is y and perturbed_readings(2)(2, y) is y
    bumped = perturbed_readings(2)(3, y)
    assert bumped[0] == 2e-9 and np.array_equal(bumped[1:], y[1:]) and y[0] == 0.0
    cfg = walk_config(dict(duration=6.0, heading_hold="on", controller="pid"))
    first = compute_metrics(run_walk(cfg))
    ens, checks = tt.heading_ensemble(cfg, 2, first)
    assert ens["runs"] == 2 and len(ens["lateral_drift_m"]) == 2 and ens["lateral_drift_m"][0] == first["lateral_drift_m"]
    assert ens["lateral_drift_m"][1] != ens["lateral_drift_m"][0]          # the perturbed run is another trajectory
    assert set(checks) == {"yaw drift <= 1 deg/min in all 2 runs", "lateral drift <= 0.3 m in all 2 runs"}
    assert checks["lateral drift <= 0.3 m in all 2 runs"] == all(abs(v) <= 0.3 for v in ens["lateral_drift_m"])


def test_lateral_drift_split_separates_slide_from_stepping():
    from comet_sim.sim.metrics import lateral_drift_split
    n = 5
    feet = np.zeros((n, 6, 3))
    loaded = np.ones((n, 6), bool)
    xyz = np.zeros((n, 3))
    xyz[:, 1] = np.linspace(0.0, 0.1, n)                 # the body steps 0.1 m sideways over planted feet
    sp = lateral_drift_split(xyz, feet, loaded, 0.0)
    assert sp["stepping"] == pytest.approx(0.1) and sp["slide"] == pytest.approx(0.0)
    feet[:, :, 1] = xyz[:, 1:2]                          # the loaded feet slide with it
    sp = lateral_drift_split(xyz, feet, loaded, 0.0)
    assert sp["slide"] == pytest.approx(0.1) and sp["stepping"] == pytest.approx(0.0)
    loaded[2:] = False                                   # no foot loaded on ticks 2..4: unloaded
    sp = lateral_drift_split(xyz, feet, loaded, 0.0)
    assert sp["unloaded"] == pytest.approx(0.075) and sp["slide"] == pytest.approx(0.025)
    sp = lateral_drift_split(xyz[:, [1, 0, 2]] * [-1, 1, 1], feet[..., [1, 0, 2]] * [-1, 1, 1], loaded,
                             np.pi / 2)                  # the same walk heading +y: the same split
    assert sp["unloaded"] == pytest.approx(0.075) and sp["slide"] == pytest.approx(0.025)


def test_lateral_drift_split_sums_to_the_lateral_drift():
    from comet_sim.sim.metrics import compute_metrics
    from comet_sim.sim.scenario import walk_config
    from comet_sim.sim.walk import run_walk
    m = compute_metrics(run_walk(walk_config(duration=8.0, heading_hold="on")))
    sp = m["lateral_drift_split_m"]
    assert sp["slide"] + sp["stepping"] + sp["unloaded"] == pytest.approx(m["lateral_drift_m"], abs=1e-12)


def test_posture_time_constant_spans_a_tripod_support_phase():
    from comet_sim.sim.terrain_task import POSTURE_TAU, posture_time_constant
    assert posture_time_constant(4, 2.0) == POSTURE_TAU == posture_time_constant(5, 1.0)
    assert posture_time_constant(3, 3.0) == 3.0 and posture_time_constant(3, 1.0) == POSTURE_TAU


def test_tripod_keeps_the_attitude_target_on_the_default_20_deg_slope():
    """The tripod's stance plane passes through exactly three touch-down heights and jumps at every
    support switch; with the posture loop averaging over one support phase rafc's body error on the
    walk's default 20 deg slope is 1.21 deg RMS (2.07 when the loop followed each jump)."""
    res, m = _walk(terrain="slope", slope_deg=20.0, duration=60.0, gait="tripod")
    assert m["status"] == "ok", m["cause"]
    assert m["attitude_error_deg"]["rms"] <= 2.0, m["attitude_error_deg"]
    assert m["progress_ratio"] >= 0.8, m["progress_ratio"]
