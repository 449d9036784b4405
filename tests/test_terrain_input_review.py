"""Terrain input review: the slope limit follows the gait's stroke, ``--foothold map`` needs a
terrain that has relief (decided from the terrain that is built), and every terrain error names
one field with a range whose printed ends are accepted (the other keys as given) and just beyond
which the value is refused; where no one key can bring a course into the arena, the error says so.

Fast: configuration validation only (one CLI call, which stops at validation).
"""
from __future__ import annotations

import re
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest

from comet_sim.base.config import ConfigError
from comet_sim.plants import terrain as T
from comet_sim.sim.scenario import walk_config

RANGE = re.compile(r"allowed range \[([-0-9.e+]+), ([-0-9.e+]+)\]")


def _refused(kw) -> ConfigError:
    with pytest.raises(ConfigError) as e:
        walk_config(dict(kw))
    assert "\n" not in str(e.value)
    return e.value


def _beyond(text: str) -> float:
    """One unit of a printed end's last decimal where it has two or more, else a thousandth."""
    n = len(text.partition(".")[2])
    return 10.0 ** -n if n >= 2 else 1e-3


def _check_range(kw, field: str, lo_step: float | None = None) -> tuple[float, float]:
    """kw is refused naming ``field``; both printed ends are accepted (the other keys as given),
    and one printed unit beyond either end is refused (``lo_step``: the lower end's unit, where it
    is rounded to more decimals than it shows)."""
    e = _refused(kw)
    assert e.field == field, str(e)
    hit = RANGE.search(str(e))
    assert hit, str(e)
    lo, hi = (float(x) for x in hit.groups())
    assert lo <= hi
    for end in (lo, hi):
        walk_config({**kw, field: end})                           # accepted
    for out in (lo - (lo_step or _beyond(hit.group(1))), hi + _beyond(hit.group(2))):
        with pytest.raises(ConfigError):
            walk_config({**kw, field: out})
    return lo, hi


# --------------------------------------------------------------------------- 1: the slope follows the stroke
def test_the_default_walks_slope_limit_is_unchanged():
    assert T.stroke_half(T.DEFAULT_STROKE) == 0.17 == T.stroke_half(walk_config({}).gait_config().stroke)
    assert T.max_slope_deg(4.0, 0.10, 10.0) == pytest.approx(31.3187, abs=1e-3)
    assert T.max_slope_deg(4.0, 0.10, 10.0, walk_config({}).gait_config().stroke) == T.max_slope_deg(4.0, 0.10, 10.0)
    walk_config(dict(terrain="slope", slope_deg=30.0))            # the 30 deg slope stays runnable
    e = _refused(dict(terrain="slope", slope_deg=35.0))
    assert e.field == "slope_deg" and "[0, 31.31] deg" in str(e)
    assert "(blend 4 m, step height 0.1 m, stroke 0.333 m)" in str(e)


def test_a_longer_stroke_lowers_the_slope_limit_and_a_shorter_one_raises_it():
    base = T.max_slope_deg(4.0, 0.10, 10.0)
    assert T.max_slope_deg(4.0, 0.10, 10.0, 0.8) < base < T.max_slope_deg(4.0, 0.10, 10.0, 0.2)
    walk_config(dict(terrain="slope", slope_deg=31.0))            # in reach at the default speed
    e = _refused(dict(terrain="slope", slope_deg=31.0, speed=0.2))     # stroke 0.8 m
    assert "stroke 0.8 m" in str(e)
    lo, hi = _check_range(dict(terrain="slope", slope_deg=31.0, speed=0.2), "slope_deg")
    assert (lo, hi) == (0.0, 26.74)
    _check_range(dict(terrain="slope", slope_deg=31.0, cycle_time=12.0), "slope_deg")   # stroke 0.666 m
    _refused(dict(terrain="slope", slope_deg=32.5))
    walk_config(dict(terrain="slope", slope_deg=32.5, speed=0.05))     # stroke 0.2 m


def test_the_slope_limit_is_cached_and_does_not_depend_on_a_long_ramps_length():
    T.max_slope_deg(4.0, 0.10, 10.0, 0.5)
    hits = T.max_slope_deg.cache_info().hits
    T.max_slope_deg(4.0, 0.10, 10.0, 0.5)
    assert T.max_slope_deg.cache_info().hits == hits + 1
    assert T.max_slope_deg(4.0, 0.10, 193.0) == pytest.approx(T.max_slope_deg(4.0, 0.10, 10.0), abs=1e-6)
    assert T.max_slope_deg(2.0, 0.10, 100.0) == pytest.approx(T.max_slope_deg(2.0, 0.10, 12.0), abs=1e-6)


# --------------------------------------------------------------------------- 2: --foothold map needs relief
NO_RELIEF = [dict(terrain="course", slope_deg=0.0, obstacle_density=0.0),
             dict(terrain="course", slope_deg=0.0, obstacle_density=0.03),      # 0.48 boxes on its 4 m
             dict(terrain="slope", slope_deg=0.0), dict(terrain="obstacles", obstacle_density=0.0),
             dict(terrain="rough", terrain_amplitude=0.0),
             dict(terrain="rough", terrain_scale=0.5, terrain_amplitude=0.0), dict(terrain="flat")]
RELIEF = [dict(terrain="course", slope_deg=0.0), dict(terrain="course", obstacle_density=0.0),
          dict(terrain="steps"), dict(terrain="obstacles"), dict(terrain="rough"),
          dict(terrain="rough", terrain_scale=0.5, terrain_amplitude=0.05), dict(terrain="slope", slope_deg=1.0)]


def _built_relief(kw) -> bool:
    t = T.make_terrain(walk_config(dict(kw)).plant_config())
    return any(b.top > 0 for b in t.boxes) or (t.hfield is not None and float(np.ptp(t.hfield[2])) > 0)


@pytest.mark.parametrize("kw", NO_RELIEF, ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()))
def test_map_without_relief_is_refused(kw):
    assert not _built_relief(kw)
    e = _refused(dict(kw, foothold="map"))
    assert e.field == "foothold" and str(e).startswith("foothold: map needs a terrain to map: ")
    assert "allowed: auto, none, blind" in str(e)


@pytest.mark.parametrize("kw", RELIEF, ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()))
def test_map_with_relief_is_accepted(kw):
    assert _built_relief(kw)
    walk_config(dict(kw, foothold="map"))


def test_the_relief_check_is_cheap():
    for kw in (dict(terrain="rough"), dict(terrain="course"),
               dict(terrain="obstacles", obstacle_density=5.0, terrain_length=190.0, duration=7200.0)):
        part = walk_config(dict(kw))._terrain_part()
        best = min(_timed(T.relief_missing, part) for _ in range(3))
        assert best < 0.05, (kw, best)


def _timed(f, *a) -> float:
    t = time.perf_counter()
    f(*a)
    return time.perf_counter() - t


def test_cli_map_on_a_course_without_relief_exits_2_and_writes_nothing(tmp_path):
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "comet_sim", "walk", "--terrain", "course", "--slope-deg", "0",
                        "--obstacle-density", "0", "--foothold", "map", "--duration", "1", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    err = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr
    assert len(err) == 1 and "foothold" in err[0] and "no obstacle" in err[0], err
    assert not out.exists() and list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- 3: the arena error's lower ends
def test_a_slopes_terrain_length_range_starts_at_two_blends():
    assert _check_range(dict(terrain="slope", terrain_length=193.1), "terrain_length") == (8.0, 193.0)
    assert _check_range(dict(terrain="slope", terrain_length=193.1, slope_blend_m=2.0),
                        "terrain_length")[0] == 4.0


def test_an_obstacle_fields_terrain_length_range_starts_at_the_obstacle_size():
    assert _check_range(dict(terrain="obstacles", obstacle_size=2.0, terrain_length=193.1),
                        "terrain_length") == (2.0, 193.0)


def test_a_blend_too_long_for_a_steep_ramp_gets_a_range_that_keeps_it_in_reach():
    lo, hi = _check_range(dict(terrain="slope", slope_deg=20.0, terrain_length=6.0), "slope_blend_m")
    assert lo > 0 and hi == 3.0


@pytest.mark.parametrize("kw,field", [
    (dict(terrain="course", terrain_run_in=185.0), "terrain_run_in"),
    (dict(terrain="course", step_rise=0.02, terrain_run_in=150.0), "step_run"),
    (dict(terrain="course", step_rise=0.01, terrain_run_in=170.0, step_run=0.3), "step_rise"),
    (dict(terrain="steps", terrain_length=190.0, terrain_run_in=20.0), "terrain_length"),
    (dict(terrain="slope", terrain_length=20.0, terrain_run_in=180.0), "terrain_run_in"),
    (dict(terrain="course", slope_deg=25.0, slope_blend_m=2.0), "slope_deg"),
], ids=lambda v: ",".join(f"{k}={x}" for k, x in v.items()) if isinstance(v, dict) else v)
def test_other_terrain_ranges_have_accepted_ends(kw, field):
    _check_range(kw, field, lo_step=0.01 if field == "terrain_run_in" else None)    # 1.9: 1.8954 rounded up


# --------------------------------------------------------------------------- 4: rise and obstacle above the swing
def test_both_above_the_swing_names_step_height():
    lo, hi = _check_range(dict(terrain="course", step_height=0.05), "step_height")
    assert lo == 0.1                                  # the higher of step_rise 0.1 and obstacle_height 0.08
    assert hi > lo


def test_step_heights_upper_end_follows_the_walks_gait():
    """With mirror_every left to its default the walk falls back to the plain gait where the
    mirrored blocks are out of reach; given explicitly, it does not: two upper ends."""
    _, plain = _check_range(dict(terrain="course", step_height=0.05), "step_height")
    _, mirrored = _check_range(dict(terrain="course", step_height=0.05, mirror_every=1), "step_height")
    assert mirrored < plain


def test_step_heights_upper_end_keeps_the_slope_in_reach():
    hi = _check_range(dict(terrain="course", step_height=0.05, slope_deg=30.0), "step_height")[1]
    assert hi < _check_range(dict(terrain="course", step_height=0.05), "step_height")[1]


def test_one_above_the_swing_keeps_naming_it():
    assert _check_range(dict(terrain="course", step_height=0.09), "step_rise") == (0.01, 0.09)
    assert _check_range(dict(terrain="course", step_height=0.07, step_rise=0.05), "obstacle_height") == (0.01, 0.07)
    assert _check_range(dict(terrain="steps", step_rise=0.12), "step_rise") == (0.01, 0.1)
    # fewer steps fit the arena: the lower end rises with the run-in
    assert _check_range(dict(terrain="course", step_rise=0.12, terrain_run_in=150.0), "step_rise")[0] > 0.01


# --------------------------------------------------------------------------- 5: no one key brings a course in
def test_a_course_no_one_key_brings_in_says_which_way_each_key_goes():
    kw = dict(terrain="course", terrain_run_in=180.0, step_run=5.0, step_rise=0.01)
    e = _refused(kw)
    assert e.field == "step_run" and "allowed range" not in str(e)
    assert "make step_run, slope_blend_m, slope_deg or terrain_run_in smaller, or step_rise larger " \
           "(at most 0.1 m)" in str(e)
    assert "shorten it" not in str(e) and "within 195 m" in str(e)
    given = {**vars(walk_config({})._terrain_part()), **kw}     # the claim: no one key, alone, fits it
    room = T.ARENA_MAX_HALF_M - 5.0
    for key, (lo, hi) in {"step_run": (0.3, 5.0), "step_rise": (0.01, 0.1), "slope_blend_m": (0.0, 20.0),
                          "slope_deg": (0.0, 10.0), "terrain_run_in": (1.9, 195.0)}.items():
        for v in np.linspace(lo, hi, 41):
            assert T.terrain_extent(SimpleNamespace(**{**given, key: float(v)})) > room, (key, v)


def test_a_feature_under_the_feet_of_a_course_no_run_in_brings_in_names_no_range():
    e = _refused(dict(terrain="course", terrain_run_in=1.0, step_run=5.0, step_rise=0.01))
    assert e.field == "terrain_run_in" and "allowed range" not in str(e)
    assert "no terrain_run_in is accepted" in str(e) and "step_rise larger" in str(e)


def test_a_course_one_key_brings_in_still_gets_its_range():
    assert _check_range(dict(terrain="course", step_rise=0.01, step_run=5.0, slope_deg=20.0, slope_blend_m=10.0),
                        "step_run") == (0.3, 0.372)
