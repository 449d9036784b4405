#!/usr/bin/env python
"""Mutation testing: a fixed list of realistic bugs in the core maths and the loop, one at a time.

Each mutant replaces one exact piece of source text (it must occur exactly once;
a mutant whose text is gone is reported ``stale`` and counts as neither killed
nor survived, so the list is kept in step with the code). For each mutant the
script

1. applies it to a private copy of the checkout (tracked and untracked,
   non-ignored files: ``git ls-files -co --exclude-standard``),
2. runs the tests chosen for the mutated module (``-x``, so the first failure
   kills it) with ``PYTHONPATH`` pointing at the copy. In the copy,
   ``comet_sim/controllers``, ``comet_sim/gaits`` and ``comet_sim/models`` are
   links to the copy's top-level folders, which is what the install's
   package-dir mapping does; so both the tests and the subprocesses they start
   (``python -m comet_sim ...``) import the mutant, not the installed checkout.
   Before any mutant, the script checks that the copy is what gets imported and
   that every chosen test passes on the unmutated copy.
3. ``killed``: a test failed (or the run passed its time limit); ``survived``:
   every chosen test passed.

Usage::

    python scripts/mutate.py                 # every mutant, 2 at a time
    python scripts/mutate.py --jobs 1 --only dead_zone,metrics_rms
    python scripts/mutate.py --list

Exit 0 when the kill rate is at least ``--target`` (95 %), else 1. Not run by the
test suite (about 8 minutes on 2 cores: 59 mutants x a few seconds of tests each, plus a baseline).
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# test selections per area (pytest arguments; "-k" expressions keep them to a few seconds)
T_BUG = "tests/test_bug_classes.py"
DEADZONE = [T_BUG, "-k", "dead_zone or no_load or closed_loop"]
PRESSURE = [T_BUG, "-k", "pressure or no_load or actuator"]
FALLS = [T_BUG, "-k", "roll or pitch or sag or chassis or push or angles"]
METRICS = [T_BUG, "-k", "tracking or minute or window or drift or speed or attitude or backward"]
RAFC = ["tests/test_rafc.py", T_BUG, "-k", "rafc or theta or adapt or riccati or sigma or fam or incremental "
        "or windup or interface or finite or projection or nan or shapes"]
PID = ["tests/test_pid.py", T_BUG, "-k", "pid or tracks or anti_windup or derivative or gains"]
FAULTS = ["tests/test_reliability.py", "tests/test_reliability_limits.py", "-k",
          "pressure_drop or valve_stuck or dropout or faults_on_one_tick or cannot_act or last_tick"]
HYD = ["tests/test_hydraulics.py", "-k", "dead_zone or force or delay"]
GAIT = ["tests/test_gait.py"]
IK = ["tests/test_ik.py"]
STAB = ["tests/test_stability.py"]
FUZZY = ["tests/test_fuzzy.py", T_BUG, "-k", "fuzzy or basis or membership or rafc_memberships or rafc_incremental"]
LIMITS = [f"tests/test_reliability_limits.py::{t}" for t in (       # the fast ones first (-x)
    "test_sweep_size_cap", "test_absurd_grid_refused_at_once_with_its_size",
    "test_walk_with_absurd_step_count_refused", "test_scheduler_connect_is_bounded_in_the_library",
    "test_scheduler_that_never_answers_times_out")]


@dataclass(frozen=True)
class Mutant:
    name: str
    path: str
    old: str
    new: str
    tests: tuple
    why: str


M = Mutant
MUTANTS = [
    # ---- valve dead zone (comet_sim/hydraulics.py)
    M("dead_zone_no_rescale", "comet_sim/hydraulics.py",
      "return np.sign(u) * np.maximum(np.abs(u) - width, 0.0) / (1.0 - width)",
      "return np.sign(u) * np.maximum(np.abs(u) - width, 0.0)", tuple(DEADZONE), "outside values not rescaled"),
    M("dead_zone_half_width", "comet_sim/hydraulics.py",
      "return np.sign(u) * np.maximum(np.abs(u) - width, 0.0) / (1.0 - width)",
      "return np.sign(u) * np.maximum(np.abs(u) - 0.5 * width, 0.0) / (1.0 - width)", tuple(DEADZONE),
      "zero region half as wide"),
    M("dead_zone_no_clip", "comet_sim/hydraulics.py",
      '''    u = np.clip(np.asarray(u, dtype=float), -1.0, 1.0)
    return np.sign(u) * np.maximum''',
      '''    u = np.asarray(u, dtype=float)
    return np.sign(u) * np.maximum''', tuple(DEADZONE), "commands beyond +-1 not clipped"),
    M("dead_zone_unsigned", "comet_sim/hydraulics.py",
      "return np.sign(u) * np.maximum(np.abs(u) - width, 0.0) / (1.0 - width)",
      "return np.maximum(np.abs(u) - width, 0.0) / (1.0 - width)", tuple(DEADZONE), "sign lost"),
    M("dead_zone_inverse_no_scale", "comet_sim/hydraulics.py",
      "np.sign(u) * (width + (1.0 - width) * np.abs(u))", "np.sign(u) * (width + np.abs(u))",
      (T_BUG, "-k", "inverse"), "pre-compensation not scaled"),
    # ---- supply-pressure scaling (comet_sim/hydraulics.py, comet_sim/plants/comet3.py)
    M("vmax_linear_in_pressure", "comet_sim/hydraulics.py",
      "v_max = p.v_max * math.sqrt(supply_pressure_pa / ps0)", "v_max = p.v_max * (supply_pressure_pa / ps0)",
      tuple(PRESSURE), "speed linear instead of sqrt"),
    M("vmax_not_scaled", "comet_sim/hydraulics.py",
      "v_max = p.v_max * math.sqrt(supply_pressure_pa / ps0)", "v_max = p.v_max",
      tuple(PRESSURE), "speed ignores the pressure"),
    M("gain_not_scaled", "comet_sim/hydraulics.py",
      "gain = p.cap_area * supply_pressure_pa / p.x_sat", "gain = p.cap_area * ps0 / p.x_sat",
      tuple(PRESSURE), "gain ignores the pressure"),
    M("damping_unscaled_vmax", "comet_sim/hydraulics.py",
      '"damping": gain / v_max,', '"damping": gain / p.v_max,', tuple(PRESSURE), "damping with the nominal speed"),
    M("force_caps_swapped", "comet_sim/hydraulics.py",
      '"forcerange": (-supply_pressure_pa * p.rod_area, supply_pressure_pa * p.cap_area),',
      '"forcerange": (-supply_pressure_pa * p.cap_area, supply_pressure_pa * p.rod_area),',
      tuple(PRESSURE), "cap and rod areas swapped"),
    M("set_pressure_ignored", "comet_sim/plants/comet3.py",
      'p = hydraulics.actuator_parameters(hyd.joint(jt), mpa * 1e6, self.m.opt.timestep)',
      'p = hydraulics.actuator_parameters(hyd.joint(jt), hyd.supply_pressure_mpa * 1e6, self.m.opt.timestep)',
      tuple(PRESSURE), "a pressure drop never reaches the valves"),
    M("damping_sign", "comet_sim/plants/comet3.py",
      "self.m.actuator_biasprm[a, :3] = (0.0, 0.0, -p[\"damping\"])",
      "self.m.actuator_biasprm[a, :3] = (0.0, 0.0, -0.5 * p[\"damping\"])", tuple(PRESSURE), "half damping"),
    M("plant_no_dead_zone", "comet_sim/plants/comet3.py",
      "v = hydraulics.dead_zone(u, self.dead_zone)", "v = np.clip(u, -1.0, 1.0)", tuple(DEADZONE),
      "the plant skips the dead zone"),
    # ---- the loop (comet_sim/sim/batch.py)
    M("loop_no_dead_zone", "comet_sim/sim/batch.py",
      "V = hydraulics.dead_zone(Uo, dz)", "V = np.clip(Uo, -1.0, 1.0)", tuple(DEADZONE),
      "the loop skips the dead zone"),
    M("loop_default_dead_zone", "comet_sim/sim/batch.py",
      "V = hydraulics.dead_zone(Uo, dz)", "V = hydraulics.dead_zone(Uo, 0.1)", tuple(DEADZONE),
      "the scenario's dead-zone width ignored"),
    M("loop_stuck_ignored", "comet_sim/sim/batch.py",
      "Uo = np.where(np.isnan(stuck), U, stuck)", "Uo = U", tuple(FAULTS), "a stuck valve keeps following"),
    M("loop_dropout_ignored", "comet_sim/sim/batch.py",
      "Y[:] = np.where(dropout, Yhold, S[:, Y_COL])", "Y[:] = S[:, Y_COL]", tuple(FAULTS),
      "a sensor dropout keeps reading"),
    # ---- faults (comet_sim/sim/faults.py)
    M("one_fault_per_tick", "comet_sim/sim/faults.py",
      "while faults and faults[0].time <= tk + 1e-9:", "if faults and faults[0].time <= tk + 1e-9:",
      tuple(FAULTS), "only one fault per tick"),
    M("fault_one_tick_late", "comet_sim/sim/faults.py",
      "while faults and faults[0].time <= tk + 1e-9:", "while faults and faults[0].time < tk - 1e-9:",
      tuple(FAULTS), "a fault acts one tick late"),
    M("fault_unsorted", "comet_sim/sim/faults.py",
      "self.pending = sorted(faults, key=lambda f: f.time)", "self.pending = list(faults)", tuple(FAULTS),
      "faults applied in file order"),
    # ---- falls (comet_sim/sim/termination.py, comet_sim/plants/comet3.py)
    M("fall_roll_ignored", "comet_sim/sim/termination.py",
      "if abs(roll) > fall or abs(pitch) > fall:", "if abs(pitch) > fall:", tuple(FALLS), "roll never a fall"),
    M("fall_pitch_ignored", "comet_sim/sim/termination.py",
      "if abs(roll) > fall or abs(pitch) > fall:", "if abs(roll) > fall:", tuple(FALLS), "pitch never a fall"),
    M("fall_angle_signed", "comet_sim/sim/termination.py",
      "if abs(roll) > fall or abs(pitch) > fall:", "if roll > fall or pitch > fall:", tuple(FALLS),
      "only positive angles"),
    M("fall_sag_double_limit", "comet_sim/sim/termination.py",
      "if drop > cfg.fall_drop_m:", "if drop > 2 * cfg.fall_drop_m:", tuple(FALLS), "sag limit doubled"),
    M("fall_sag_ignored", "comet_sim/sim/termination.py",
      "if drop > cfg.fall_drop_m:", "if False:", tuple(FALLS), "sag never a fall"),
    M("fall_contact_ignored", "comet_sim/sim/termination.py",
      "if robot.chassis_touches_ground():", "if False:", tuple(FALLS), "chassis contact never a fall"),
    M("contact_never", "comet_sim/plants/comet3.py",
      "return self.d.ncon > 0 and bool((self.d.contact.geom == self.chassis_geom).any())",
      "return False", tuple(FALLS), "chassis contact never detected"),
    M("pitch_formula", "comet_sim/plants/comet3.py",
      "pitch = math.asin(min(1.0, max(-1.0, 2 * (w * y - z * x))))",
      "pitch = math.asin(min(1.0, max(-1.0, 2 * (w * y + z * x))))", tuple(FALLS), "pitch from a wrong term"),
    # ---- metrics (comet_sim/sim/metrics.py)
    M("metrics_rms_is_mean_abs", "comet_sim/sim/metrics.py",
      'rms = lambda e: float(np.sqrt(np.mean(e ** 2))) if e.size else None',
      'rms = lambda e: float(np.mean(np.abs(e))) if e.size else None', tuple(METRICS), "mean |e| for RMS"),
    M("metrics_peak_rms", "comet_sim/sim/metrics.py",
      'return {"rms": float(np.sqrt(np.mean(x ** 2))), "peak": float(np.max(np.abs(x)))}',
      'return {"rms": float(np.sqrt(np.mean(x ** 2))), "peak": float(np.max(x))}', tuple(METRICS),
      "peak without abs"),
    M("metrics_window_from_start", "comet_sim/sim/metrics.py",
      "win = res.t >= res.gait_start + res.gait_period", "win = res.t >= res.gait_start", tuple(METRICS),
      "the first gait cycle counted"),
    M("metrics_window_closed", "comet_sim/sim/metrics.py",
      "m = (res.t >= t0 - 1e-9) & (res.t < t1 - 1e-9)", "m = (res.t >= t0 - 1e-9) & (res.t <= t1 + 1e-9)",
      tuple(METRICS), "window includes its end"),
    M("metrics_speed_whole_run", "comet_sim/sim/metrics.py",
      "mean_speed = float((along[-1] - along[i0]) / (t[-1] - t[i0]))",
      "mean_speed = float((along[-1] - along[i0]) / (t[-1] - t[0]))", tuple(METRICS), "speed over the wrong time"),
    M("metrics_speed_window", "comet_sim/sim/metrics.py",
      "speed_win = t >= res.gait_start + 6.0 + res.gait_period",
      "speed_win = t >= res.gait_start + res.gait_period", tuple(METRICS), "speed includes the start ramp"),
    M("metrics_drift_first_minute", "comet_sim/sim/metrics.py",
      "return {name: (v[-1] / v[1] if v[1] else None) for name, v in per.items()}",
      "return {name: (v[-1] / v[0] if v[0] else None) for name, v in per.items()}", tuple(METRICS),
      "drift against the first minute"),
    M("metrics_lateral_sign", "comet_sim/sim/metrics.py",
      "lateral = -d[:, 0] * s + d[:, 1] * c", "lateral = d[:, 0] * s + d[:, 1] * c", tuple(METRICS),
      "lateral drift rotated wrongly"),
    M("metrics_sim_time", "comet_sim/sim/metrics.py",
      "sim_time = float(t[-1] + CONTROL_PERIOD) if res.n else 0.0", "sim_time = float(t[-1]) if res.n else 0.0",
      tuple(METRICS), "simulated time one period short"),
    M("metrics_mm_scale", "comet_sim/sim/metrics.py",
      "erry = (res.y - res.y_ref)[win] * 1000.0", "erry = (res.y - res.y_ref)[win] * 100.0", tuple(METRICS),
      "cylinder error in cm labelled mm"),
    M("metrics_minutes", "comet_sim/sim/metrics.py",
      "rows = [window_rms(res, 60.0 * i, 60.0 * (i + 1)) for i in range(n)]",
      "rows = [window_rms(res, 60.0 * i, 60.0 * (i + 2)) for i in range(n)]", tuple(METRICS),
      "per-minute windows overlap"),
    # ---- RAFC (controllers/rafc.py)
    M("rafc_positional_output", "controllers/rafc.py",
      "cand = np.minimum(np.maximum(self.u_fb + del_u, -1.0), 1.0)",
      "cand = np.minimum(np.maximum(del_u, -1.0), 1.0)", tuple(RAFC), "u_fb not incremental"),
    M("rafc_adapt_sign", "controllers/rafc.py",
      "return theta + g * (xi * np.asarray(e_bar)[..., None] - s[..., None] * theta)",
      "return theta - g * (xi * np.asarray(e_bar)[..., None] - s[..., None] * theta)", tuple(RAFC),
      "adaptation with the wrong sign"),
    M("rafc_no_leakage", "controllers/rafc.py",
      "return theta + g * (xi * np.asarray(e_bar)[..., None] - s[..., None] * theta)",
      "return theta + g * (xi * np.asarray(e_bar)[..., None])", tuple(RAFC), "sigma-modification dropped"),
    M("rafc_edot_unscaled", "controllers/rafc.py",
      "edot = np.zeros(self.n) if self._e_prev is None else (e - self._e_prev) / self.ts",
      "edot = np.zeros(self.n) if self._e_prev is None else (e - self._e_prev)", tuple(RAFC),
      "error rate not divided by Ts"),
    M("rafc_ebar_no_edot", "controllers/rafc.py",
      "e_bar = self.se * (self.btp[:, 0] * e + self.btp[:, 1] * edot)",
      "e_bar = self.se * (self.btp[:, 0] * e)", tuple(RAFC), "filtered error without edot"),
    M("rafc_adapt_after_output", "controllers/rafc.py",
      '''            del_u = self.os * fuzzy_output(self.theta, xi)
            u_ad = 0.0''',
      '''            del_u = self.os * fuzzy_output(self.theta0 if self.adaptation else self.theta, xi)
            u_ad = 0.0''', tuple(RAFC), "output from the table before adaptation"),
    M("rafc_eq15_current_ref", "controllers/rafc.py",
      "u_hyd = delay_compensation(r[self.d, self._cols], y, self.eta)",
      "u_hyd = delay_compensation(r[0], y, self.eta)", tuple(RAFC), "eq. 15 without the preview"),
    M("rafc_sigma_branch", "controllers/rafc.py",
      "return sigma0 * np.minimum(np.maximum(theta_norm / M0 - 1.0, 0.0), 1.0)",
      "return sigma0 * np.minimum(np.maximum(theta_norm / M0, 0.0), 1.0)", tuple(RAFC), "eq. 14 offset lost"),
    # ---- fuzzy basis (controllers/fuzzy.py)
    # (dropping the normalisation of the two-input basis is an equivalent mutant: triangles with
    # 50 % overlap are a partition of unity, so the rows already sum to 1; not listed)
    M("fuzzy_rules_transposed", "controllers/fuzzy.py",
      "w = (mu[..., 0, :, None] * mu[..., 1, None, :]).reshape(*x.shape[:-1], n_sets * n_sets)",
      "w = (mu[..., 1, :, None] * mu[..., 0, None, :]).reshape(*x.shape[:-1], n_sets * n_sets)", tuple(FUZZY),
      "rule i*7+j pairs the inputs the wrong way round"),
    M("fuzzy_spacing", "controllers/fuzzy.py",
      "s = np.minimum(np.maximum((x - lo) * ((n_sets - 1) / (hi - lo)), 0.0), n_sets - 1.0)",
      "s = np.minimum(np.maximum((x - lo) * (n_sets / (hi - lo)), 0.0), n_sets - 1.0)", tuple(FUZZY),
      "set spacing off by one"),
    # ---- PID (controllers/pid.py)
    M("pid_integral_no_ts", "controllers/pid.py",
      "self.i_state = self.i_state + self.ki * self.ts * e + (self.ts / self.tt) * (u - v)",
      "self.i_state = self.i_state + self.ki * e + (self.ts / self.tt) * (u - v)", tuple(PID),
      "integral without Ts"),
    M("pid_derivative_filter", "controllers/pid.py",
      "a = self.tf / (self.tf + self.ts)", "a = self.ts / (self.tf + self.ts)", tuple(PID),
      "derivative filter pole wrong"),
    M("pid_error_sign", "controllers/pid.py", "        e = r[0] - y\n", "        e = y - r[0]\n", tuple(PID),
      "error sign flipped"),
    # ---- gait and IK (gaits/)
    M("ik_knee_sign", "gaits/ik.py",
      "q2 = _wrap(np.arctan2(w, u) - np.arctan2(b, a))", "q2 = _wrap(np.arctan2(w, u) + np.arctan2(b, a))",
      tuple(IK), "thigh angle from the wrong branch"),
    M("fk_shank_phase", "gaits/ik.py",
      "phi = g.shank_offset + q3 - q2", "phi = g.shank_offset + q3 + q2", tuple(IK), "shank angle sign"),
    M("ik_yaw_offset", "gaits/ik.py",
      "q1 = _wrap(np.arctan2(d[..., 1], d[..., 0]) - yaw0)", "q1 = _wrap(np.arctan2(d[..., 1], d[..., 0]))",
      tuple(IK), "shoulder angle ignores the hip yaw"),
    M("stability_wrong_side", "gaits/stability.py",
      "right = (cr < -eps * np.maximum(L[..., None], 1.0)) & contact[:, None, None, :]",
      "right = (cr > eps * np.maximum(L[..., None], 1.0)) & contact[:, None, None, :]", tuple(STAB),
      "hull edges chosen clockwise"),
    # ---- input limits (comet_sim/experiments/sweep_spec.py and sweep.py, comet_sim/sim/scenario.py)
    M("sweep_cap_off", "comet_sim/experiments/sweep_spec.py",
      "    if size > MAX_RUNS:\n", "    if size > 100 * MAX_RUNS:\n", tuple(LIMITS), "no sweep size cap"),
    M("walk_step_cap_off", "comet_sim/sim/scenario.py",
      "        if steps > MAX_PHYSICS_STEPS:\n", "        if steps > 100 * MAX_PHYSICS_STEPS:\n", tuple(LIMITS),
      "no walk step cap"),
    M("scheduler_unbounded", "comet_sim/experiments/sweep.py",
      'client = _bounded_client(Client)(scheduler, timeout=f"{timeout}s")',
      'client = _bounded_client(Client)(scheduler, timeout=f"{timeout}s") if False else Client(scheduler, '
      'timeout=f"{timeout}s")', tuple(LIMITS), "handshake without a limit (the test's alarm kills it)"),
]


# ----------------------------------------------------------------------------- the copy

def make_copy(dest: Path) -> Path:
    """A copy of the checkout's files (tracked and untracked, not ignored) with the package-dir links."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, check=True,
                           capture_output=True).stdout.decode().split("\0")
    for f in filter(None, files):
        src = ROOT / f
        if not src.is_file():
            continue
        d = dest / f
        d.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, d)
    for sub in ("controllers", "gaits", "models"):   # what setuptools' package-dir does for the install
        (dest / "comet_sim" / sub).symlink_to(Path("..") / sub)
    return dest


def env_for(copy: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(copy), PYTHONDONTWRITEBYTECODE="1", MPLBACKEND="Agg")
    env.pop("MEMS_FULL", None)
    return env


def check_imports(copy: Path) -> None:
    code = ("import comet_sim, comet_sim.controllers.rafc as r, comet_sim.gaits.ik as i, comet_sim.models as m, "
            "comet_sim.sim.metrics as s; print(comet_sim.__file__, r.__file__, i.__file__, list(m.__path__)[0], "
            "s.__file__)")
    out = subprocess.run([sys.executable, "-c", code], cwd=copy, env=env_for(copy), capture_output=True,
                         text=True, check=True).stdout.split()
    bad = [p for p in out if not Path(p).resolve().is_relative_to(copy.resolve())]
    if bad:
        sys.exit(f"mutate: the copy is not what gets imported: {bad}")


def run_tests(copy: Path, tests, timeout: float) -> tuple[str, float, str]:
    """'pass' | 'fail' | 'timeout', wall seconds and the output's tail."""
    cmd = [sys.executable, "-m", "pytest", "-o", "addopts=", "-x", "-q", "-p", "no:cacheprovider", "--rootdir", str(copy), *tests]
    t0 = time.monotonic()
    p = subprocess.Popen(cmd, cwd=copy, env=env_for(copy), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         start_new_session=True)
    try:
        out, _ = p.communicate(timeout=timeout)
        res = "pass" if p.returncode == 0 else "fail"
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, _ = p.communicate()
        res = "timeout"
    tail = out.decode(errors="replace").strip().splitlines()[-3:]
    return res, time.monotonic() - t0, " | ".join(tail)


def apply(copy: Path, mu: Mutant) -> str | None:
    """Apply a mutant in the copy; returns the original text (None: stale)."""
    f = copy / mu.path
    text = f.read_text()
    if text.count(mu.old) != 1:
        return None
    f.write_text(text.replace(mu.old, mu.new))
    return text


def run_one(copy: Path, mu: Mutant, timeout: float) -> dict:
    orig = apply(copy, mu)
    if orig is None:
        return {"name": mu.name, "path": mu.path, "result": "stale", "why": mu.why, "wall_s": 0.0, "tail": ""}
    try:
        res, wall, tail = run_tests(copy, mu.tests, timeout)
    finally:
        (copy / mu.path).write_text(orig)
    result = {"fail": "killed", "timeout": "killed", "pass": "survived"}[res]
    return {"name": mu.name, "path": mu.path, "result": result, "how": res, "why": mu.why,
            "wall_s": round(wall, 1), "tail": tail}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--jobs", type=int, default=2, help="mutants at a time, each in its own copy (default 2)")
    ap.add_argument("--only", default=None, help="comma-separated mutant names")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds per mutant's tests (default 300)")
    ap.add_argument("--target", type=float, default=95.0, help="kill rate [%%] for exit 0 (default 95)")
    ap.add_argument("--json", default=None, help="write the per-mutant results to this file")
    args = ap.parse_args(argv)
    mutants = MUTANTS
    if args.only:
        want = set(args.only.split(","))
        unknown = want - {m.name for m in MUTANTS}
        if unknown:
            ap.error(f"unknown mutants: {', '.join(sorted(unknown))}")
        mutants = [m for m in MUTANTS if m.name in want]
    if args.list:
        for m in mutants:
            print(f"{m.name:28s} {m.path:32s} {m.why}")
        return 0
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="comet-sim-mutate-") as tmp:
        jobs = max(1, min(args.jobs, len(mutants)))
        copies = [make_copy(Path(tmp) / f"copy{i}") for i in range(jobs)]
        check_imports(copies[0])
        selections = sorted({m.tests for m in mutants})
        baseline = [" ".join(t) for t in selections if run_tests(copies[0], t, args.timeout)[0] != "pass"]
        if baseline:
            print("mutate: these selections fail on the unmutated copy (fix them first):", *baseline, sep="\n  ")
            return 2
        print(f"baseline: {len(selections)} test selections pass on the unmutated copy "
              f"({time.monotonic() - t0:.0f} s)")
        free = list(copies)
        results = []
        with cf.ThreadPoolExecutor(jobs) as pool:
            def task(mu):
                copy = free.pop()
                try:
                    return run_one(copy, mu, args.timeout)
                finally:
                    free.append(copy)
            for r in pool.map(task, mutants):
                results.append(r)
                print(f"{r['result']:9s} {r['name']:28s} {r['wall_s']:6.1f} s  {r['why']}", flush=True)
    killed = sum(r["result"] == "killed" for r in results)
    survived = [r for r in results if r["result"] == "survived"]
    stale = [r for r in results if r["result"] == "stale"]
    n = killed + len(survived)
    rate = 100.0 * killed / n if n else 0.0
    print(f"\n{killed} killed, {len(survived)} survived, {len(stale)} stale of {len(results)} mutants: "
          f"kill rate {rate:.1f} % (target {args.target:g} %), {time.monotonic() - t0:.0f} s")
    for r in survived:
        print(f"  survived: {r['name']} ({r['path']}): {r['why']}")
    for r in stale:
        print(f"  stale (its text is gone; update the list): {r['name']} ({r['path']})")
    if args.json:
        Path(args.json).write_text(json.dumps({"kill_rate_pct": rate, "killed": killed, "survived": len(survived),
                                               "stale": len(stale), "results": results}, indent=2) + "\n")
    return 0 if n and rate >= args.target and not stale else 1


if __name__ == "__main__":
    sys.exit(main())
