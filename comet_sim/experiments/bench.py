"""The benchmark suite: what the simulator costs, as ratios that travel across machines.

All in one process (the sweep part also uses Dask worker processes):

(a) closed-loop walking throughput: physics steps per second of the full loop
    (gait and IK precomputation, sensors, controller, valves, logging into
    arrays, fall checks; :func:`comet_sim.sim.walk.run_walk`) divided by those of
    raw physics, :func:`comet_sim.plants.comet3.step_period` (``mj_step`` over the
    period, sensors on its last step), on the same model from the same state. The raw
    loop replays the valve openings the closed loop wrote (one ``d.ctrl``
    write per control period, the zero-order hold), so both integrate the same
    trajectory with the same contacts; ``replay_matches`` checks it. Once with
    logging off (no recording) and once with the rerun recording on
    (run_walk + :func:`comet_sim.output.recording.write_walk_rrd`, both timed).
(b) one 18-joint RAFC control tick [us], vectorised library against the plain
    per-joint, per-rule Python loop of ``scripts/bench_rafc_tick.py``
    (checked to give the same command first).
(c) sweep throughput, 2 Dask workers against 1, on the same small sweep (one
    2-worker LocalCluster; the 1-worker case pins every task to one worker),
    workers warmed up first, cluster start-up excluded. ``two_core_ceiling``
    (2 x a run's time alone / its time beside another) is what the machine's two
    busy cores can give at most, the bound on (c) and (f): on a shared machine
    it falls well below 2.
(d) real-time factor of the default walk (60 s; 10 s with ``--quick``).
(e) the MEMS runtime (MuJoCo RK4 at h, controller held per step, Theta by
    forward Euler) against ``scipy.integrate.solve_ivp`` (RK45) of the same
    closed-loop ODE (plant eq. 2 + fuzzy control + tanh compensator +
    adaptive law, state [q, q_dot, Theta]) at equal accuracy: both measured
    against a tight DOP853 reference (rtol 1e-11; 1e-9 with ``--quick``); the loosest RK45 rtol whose
    error is at most the MEMS run's is timed. Ratio = t(solve_ivp) / t(MEMS).

(f) batched throughput: N = 8 scenarios (speed, seed and supply pressure varied)
    in lock step on 2 threads (:func:`comet_sim.sim.batch.run_walk_batch`)
    against the same 8 run one after another with ``run_walk``; the batched
    results are checked to equal the serial ones (``identical``).
(g) the vectorisation's overhead: the closed loop at N = 16 on 2 threads
    against N x raw ``mj_step`` replaying each scenario's valve openings on
    the same threads (the same pool, each thread taking the next scenario as it frees
    up, :func:`comet_sim.sim.batch.run_period`), ratio raw time / loop time.
(h) raw steps/s of the walking model as shipped (``step_period``) against the same
    model with the previous physics settings (:data:`PREVIOUS_PHYSICS`, set
    on the compiled model, stepped with a plain ``mj_step(m, d, nstep)``),
    replaying the same valve openings, interleaved. The opt-in fast solver
    (``[plant] solver = "fast"``) is timed beside them, for information: (h)
    measures the default.
    Memory per batched scenario (``memory``): the growth of a fresh process's
    resident set from a batch of 1 to a batch of 16 default-length walks with
    their logs, divided by 15 (full mode; the quick mode uses short walks).

Timings are best-of-``repeat`` (the machine may be shared).
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from comet_sim.base.constants import CONTROL_PERIOD

TARGETS = {"a_logging_off": 0.9, "a_logging_on": 0.7, "c_sweep_speedup": 1.8, "d_realtime_factor": 50.0,
           "f_batch_speedup": 1.8, "g_batch_vs_raw": 0.95, "h_physics_speedup": 1.3, "memory_mb_per_scenario": 5.0}

#: the physics settings the model had before its cheaper step (restored on a compiled model by
#: :func:`previous_physics` for (h)): every geom of the legs collided with the ground, the
#: constraint islands were discovered each step (``disableflags`` 0) and the sensors were
#: evaluated on every step (a plain ``mj_step(m, d, nstep)``)
PREVIOUS_PHYSICS = {"cone": 1, "solver": 2, "iterations": 100, "ls_iterations": 50, "tolerance": 1e-8,
                    "disableflags": 0, "leg_links_collide": True, "sensors_every_step": True}

#: Sizes per mode.
SIZES = {
    "quick": dict(walk_s=8.0, repeat=1, ticks=200, sweep_runs=4, sweep_s=6.0, mems_s=0.5, mems_ref_rtol=1e-9, rtf_s=8.0,
                  batch_s=2.0, mem_s=2.0),
    "full": dict(walk_s=60.0, repeat=3, ticks=2000, sweep_runs=12, sweep_s=15.0, mems_s=5.0, mems_ref_rtol=1e-11, rtf_s=60.0,
                 batch_s=20.0, mem_s=60.0),
}


def _say(quiet: bool, msg: str) -> None:
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- raw model speed

def replay_valves(robot, v, step=None, clock=time.perf_counter) -> float:
    """Write each row of the valve openings ``v`` (K, 18) into ``robot``'s model for one control
    period and step it (``step(m, d, nstep)``, default :func:`comet_sim.plants.comet3.step_period`);
    the time it took by ``clock`` [s]."""
    from comet_sim.plants.comet3 import step_period
    step = step_period if step is None else step
    m, d, act, n = robot.m, robot.d, robot.act_id, robot.nstep
    t0 = clock()
    for row in v:
        d.ctrl[act] = row
        step(m, d, n)
    return clock() - t0


def raw_model_speed(seconds: float = 10.0, walking: bool = True, timestep: float | None = None) -> dict:
    """Raw ``mj_step`` speed of the COMET-III model at its default timestep.

    ``walking``: replay the valve openings of a short closed-loop walk (the
    contacts of walking); otherwise the valves stay closed (standing).
    """
    from comet_sim import hydraulics
    from comet_sim.plants.comet3 import Comet3
    from comet_sim.sim.scenario import WalkConfig
    from comet_sim.sim.walk import run_walk
    cfg = WalkConfig(duration=seconds) if timestep is None else WalkConfig(duration=seconds, timestep=timestep)
    robot = Comet3(cfg.plant_config())
    ticks = int(round(seconds / robot.control_period))
    if walking:
        res = run_walk(cfg, robot=Comet3(cfg.plant_config()))
        v = hydraulics.dead_zone(res.u, cfg.dead_zone)
        ticks = res.n
    else:
        v = np.zeros((ticks, 18))
    wall = replay_valves(robot, v[:ticks])
    steps = ticks * robot.nstep
    return {"timestep_s": robot.m.opt.timestep, "steps": steps, "wall_s": wall, "steps_per_s": steps / wall,
            "realtime_factor": steps * robot.m.opt.timestep / wall, "walking": walking}


# ----------------------------------------------------------------------------- (a) and (d)

def bench_closed_loop(duration: float, repeat: int = 3, quiet: bool = True) -> dict:
    """(a): closed loop vs raw mj_step replay, logging off and on; (d) from the same runs."""
    from comet_sim import hydraulics
    from comet_sim.output.recording import write_walk_rrd
    from comet_sim.plants.comet3 import Comet3
    from comet_sim.sim.scenario import WalkConfig
    from comet_sim.sim.walk import run_walk
    cfg = WalkConfig(duration=duration)
    t_raw, t_loop, t_rrd, t_loop_rec = [], [], [], []
    res = None
    match = True
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(repeat):
            robot = Comet3(cfg.plant_config())
            t0 = time.perf_counter()
            res = run_walk(cfg, quiet=True, robot=robot)
            t_loop.append(time.perf_counter() - t0)
            q_end = robot.d.qpos.copy()
            nstep = robot.nstep
            # raw: same model, same initial state, the same valve openings held per period
            raw = Comet3(cfg.plant_config())
            v = hydraulics.dead_zone(res.u, cfg.dead_zone)
            t_raw.append(replay_valves(raw, v[:res.n]))
            match = match and bool(np.array_equal(raw.d.qpos, q_end))
            # logging on: the run again, then the recording
            robot = Comet3(cfg.plant_config())
            t0 = time.perf_counter()
            res2 = run_walk(cfg, quiet=True, robot=robot)
            t1 = time.perf_counter()
            write_walk_rrd(Path(tmp) / f"run{rep}.rrd", res2, robot.m, res2.contact)
            t2 = time.perf_counter()
            t_loop_rec.append(t1 - t0)
            t_rrd.append(t2 - t1)
            _say(quiet, f"  (a) rep {rep + 1}/{repeat}: raw {t_raw[-1]:.3f} s, loop {t_loop[-1]:.3f} s, "
                        f"loop {t_loop_rec[-1]:.3f} s + rrd {t_rrd[-1]:.3f} s")
    steps = res.n * nstep
    best_raw, best_loop = min(t_raw), min(t_loop)
    best_on = min(a + b for a, b in zip(t_loop_rec, t_rrd))
    sim_time = res.n * cfg.plant_config().timestep * nstep
    return {
        "scenario": "default walk (WalkConfig defaults)", "duration_s": duration, "status": res.status,
        "ticks": res.n, "physics_steps": steps, "timestep_s": cfg.timestep,
        "raw_wall_s": best_raw, "loop_wall_s": best_loop, "loop_plus_rrd_wall_s": best_on,
        "rrd_write_s": min(t_rrd),
        "raw_steps_per_s": steps / best_raw, "loop_steps_per_s": steps / best_loop,
        "loop_rrd_steps_per_s": steps / best_on,
        "ratio_logging_off": best_raw / best_loop, "ratio_logging_on": best_raw / best_on,
        "replay_matches": match, "sim_time_s": sim_time,
        "realtime_factor_loop": sim_time / best_loop, "realtime_factor_raw": sim_time / best_raw,
        "repeats": repeat,
    }


def bench_realtime(duration: float, repeat: int = 1) -> dict:
    """(d): real-time factor of the default walk, run_walk including building the robot."""
    from comet_sim.experiments.protocol import EXPERIMENTS
    walk = EXPERIMENTS["walk"]
    cfg = walk.config({"duration": duration})
    best, res = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = walk.simulate(cfg)
        best = min(best, time.perf_counter() - t0)
    m = walk.metrics(res)
    return {"duration_s": duration, "status": res.status, "sim_time_s": m["sim_time_s"], "wall_s": best,
            "realtime_factor": m["sim_time_s"] / best}


# ----------------------------------------------------------------------------- (b)

def bench_rafc_tick(ticks: int = 2000, controller: str = "rafc-preview") -> dict:
    """(b): one 18-joint tick, vectorised vs the Python loop (same commands checked first)."""
    from comet_sim.controllers.registry import default_params, make_controller
    from comet_sim.controllers.synthetic_plant import GaitReference
    # the plain reference loop implements Fig. 9's incremental form without the projection
    params = dataclasses.replace(default_params(controller), adaptation_form="incremental", adaptation_bound=None)
    vec = make_controller(controller, params=params)
    ref = GaitReference()(np.arange(ticks + vec.horizon + 1) * vec.ts)
    rng = np.random.default_rng(0)
    ys = ref[:ticks] + rng.normal(0, 0.01, (ticks, 18)) * np.tile([1, 0.1, 0.1], 6)
    vec.reset(ref[0])
    from comet_sim.experiments.loop_rafc import LoopRAFC
    out = {"controller": controller, "ticks": ticks, "budget_us": vec.ts * 1e6}
    loop = LoopRAFC(vec)
    same = True
    for k in range(min(50, ticks)):
        uv = vec.step(ys[k], ref[k:k + vec.horizon + 1]).u
        if loop is not None:
            ul = loop.step(ys[k].tolist(), ref[k:k + vec.horizon + 1].tolist())
            same = same and bool(np.allclose(uv, ul, atol=1e-9))
    t0 = time.perf_counter()
    for k in range(ticks):
        vec.step(ys[k], ref[k:k + vec.horizon + 1])
    out["vectorised_us"] = (time.perf_counter() - t0) / ticks * 1e6
    if loop is not None:
        rl, yl = ref.tolist(), ys.tolist()
        t0 = time.perf_counter()
        for k in range(ticks):
            loop.step(yl[k], rl[k:k + vec.horizon + 1])
        out["python_loop_us"] = (time.perf_counter() - t0) / ticks * 1e6
        out["speedup"] = out["python_loop_us"] / out["vectorised_us"]
    else:
        out["python_loop_us"] = out["speedup"] = None
    out["same_command"] = same if loop is not None else None
    return out


# ----------------------------------------------------------------------------- (c)

def _warm_worker() -> int:
    """Import the walking stack and build the model once in a worker (not timed)."""
    from comet_sim.plants.comet3 import Comet3
    from comet_sim.sim.walk import run_walk
    return Comet3().nstep


def bench_sweep(runs: int = 8, duration: float = 15.0, quiet: bool = True) -> dict:
    """(c): the same small sweep on 1 worker and on 2 (one 2-worker LocalCluster, started as a
    sweep starts it: :func:`~comet_sim.experiments.sweep_cluster.connect`, a signal meanwhile
    held until it has started and then acted on, with the cluster closed)."""
    import comet_sim.experiments.sweep as sweep
    from comet_sim.experiments.sweep_cluster import _close_client, connect
    t0 = time.perf_counter()
    client, cluster = connect(workers=2)
    try:
        client.wait_for_workers(2)
        client.run(_warm_worker)
        startup = time.perf_counter() - t0
        workers = sorted(client.scheduler_info()["workers"])
        # same scenarios (flat default walk: the seed changes nothing the cost depends on),
        # distinct seeds so no result can be reused between the two passes
        mk = lambda off: [sweep._normalise("walk", {"duration": duration, "seed": off + i}) for i in range(runs)]
        t0 = time.perf_counter()
        rows1 = sweep.execute(client, "walk", mk(0), workers=workers[:1])
        t1 = time.perf_counter() - t0
        t0 = time.perf_counter()
        rows2 = sweep.execute(client, "walk", mk(1000), workers=None)
        t2 = time.perf_counter() - t0
    finally:
        _close_client(client, cluster)
    _say(quiet, f"  (c) 1 worker {t1:.2f} s, 2 workers {t2:.2f} s")
    bad = [r["error"] for r in rows1 + rows2 if r["status"] == "error"]
    busy = lambda rows: sum(r.get("wall.wall_time_s") or 0.0 for r in rows)
    return {"runs": runs, "run_duration_s": duration, "cluster_startup_s": startup,
            # time inside run_walk per run, and the share of the workers' wall time spent there:
            # a per-run time that grows with 2 workers means the cores are not free (shared machine)
            "mean_run_wall_1_s": busy(rows1) / runs, "mean_run_wall_2_s": busy(rows2) / runs,
            "busy_fraction_1": busy(rows1) / t1, "busy_fraction_2": busy(rows2) / (2 * t2),
            "load_avg": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
            "t_1_worker_s": t1, "t_2_workers_s": t2, "runs_per_s_1": runs / t1, "runs_per_s_2": runs / t2,
            "speedup": t1 / t2, "errors": len(bad), "first_error": bad[0] if bad else None,
            "cores": sweep.default_workers(),
            # what two busy cores can give at most, from the runs' own slowdown: 2 x wall_1 / wall_2
            "two_core_ceiling": 2.0 * busy(rows1) / busy(rows2) if busy(rows2) > 0 else None}


# ----------------------------------------------------------------------------- (e)

def mems_closed_loop_rhs(cfg, params=None):
    """The continuous-time closed loop of a gyro scenario: f(t, z), z = [q(2), q_dot(2), Theta(72)],
    built from the same functions the runtime's controller calls."""
    from comet_sim.controllers import mems_afc as afc

    import comet_sim.plants.gyro as mems
    p = params if params is not None else mems.vary_params(mems.NOMINAL, cfg.variation, cfg.seed)
    ctrl = afc.MemsAFC(cfg.controller, afc.AFCParams(gamma=cfg.gamma, kd=cfg.kd, fuzzy_input=cfg.fuzzy_input))
    P, ap, mode = ctrl.P, ctrl.params, ctrl.mode
    dist = mems.disturbance(cfg.disturbance)
    K, D, wz2 = p.K(), p.D(), 2.0 * p.omega_z
    nr = afc.N_RULES

    def f(t, z):
        q, qd = z[0:2], z[2:4]
        qm, qmd = mems.reference(t)
        e, ed = qm - q, qmd - qd
        s = afc.sliding_variable(e, ed, P)
        dz = np.empty_like(z)
        if mode is None:
            u = np.zeros(2)
            dz[4:] = 0.0
        else:
            theta = z[4:].reshape(2, nr)
            xi = afc.fuzzy_basis(afc.fuzzy_inputs(ap.fuzzy_input, q, qd, e, ed, ap.qdot_scale))
            u = afc.fuzzy_control(theta, xi) + afc.supervisory_compensator(s, ap.kd, mode)
            dz[4:] = afc.adaptive_law(s, xi, ap.gamma).ravel()
        dz[0:2] = qd
        dz[2:4] = u + dist(t) + wz2 * np.array([qd[1], -qd[0]]) - D @ qd - K @ q
        return dz

    z0 = np.concatenate([mems.Q0, mems.QD0, np.zeros(2 * nr)])
    return f, z0, p


def bench_mems(duration: float = 5.0, quiet: bool = True, ref_rtol: float = 1e-11) -> dict:
    """(e): MEMS runtime vs solve_ivp (RK45) of the same closed loop, at equal error vs DOP853 ``ref_rtol``."""
    from scipy.integrate import solve_ivp

    from comet_sim.experiments.protocol import EXPERIMENTS
    gyro = EXPERIMENTS["gyro"]
    cfg = gyro.config({"duration": duration, "t0": min(5.0, duration / 2)})
    t0 = time.perf_counter()
    r = gyro.simulate(cfg)
    t_mems = time.perf_counter() - t0
    t0 = time.perf_counter()
    r = gyro.simulate(cfg)
    t_mems = min(t_mems, time.perf_counter() - t0)
    f, z0, _ = mems_closed_loop_rhs(cfg)
    stride = 4
    te = r.arrays["t"][::stride]
    q_m = r.arrays["q"][::stride]
    t0 = time.perf_counter()
    ref = solve_ivp(f, (0.0, te[-1]), z0, method="DOP853", rtol=ref_rtol, atol=ref_rtol * 0.1, t_eval=te)
    t_ref = time.perf_counter() - t0
    q_ref = ref.y[:2].T
    err_mems = float(np.abs(q_m - q_ref).max())
    tried = []
    chosen = None
    for ex in np.arange(2.5, 11.01, 0.5):
        rtol = 10.0 ** -ex
        t0 = time.perf_counter()
        sol = solve_ivp(f, (0.0, te[-1]), z0, method="RK45", rtol=rtol, atol=rtol * 1e-2, t_eval=te)
        wall = time.perf_counter() - t0
        err = float(np.abs(sol.y[:2].T - q_ref).max()) if sol.success else math.inf
        tried.append({"rtol": rtol, "error": err, "wall_s": wall, "nfev": int(sol.nfev)})
        if err <= err_mems:
            chosen = tried[-1]
            break
    if chosen is not None:   # time the chosen tolerance once more (best of two)
        t0 = time.perf_counter()
        solve_ivp(f, (0.0, te[-1]), z0, method="RK45", rtol=chosen["rtol"], atol=chosen["rtol"] * 1e-2, t_eval=te)
        chosen = dict(chosen, wall_s=min(chosen["wall_s"], time.perf_counter() - t0))
    _say(quiet, f"  (e) MEMS {t_mems:.3f} s error {err_mems:.3g}; solve_ivp "
                f"{chosen['wall_s'] if chosen else float('nan'):.3f} s")
    return {"scenario": f"{cfg.controller}, {cfg.disturbance}, variation {cfg.variation:g}, seed {cfg.seed}",
            "duration": duration, "timestep": cfg.timestep, "steps": int(len(r.arrays["t"])),
            "mems_wall_s": t_mems, "mems_error": err_mems, "reference": f"solve_ivp DOP853 rtol {ref_rtol:g} atol {ref_rtol * 0.1:g}",
            "reference_wall_s": t_ref, "reference_nfev": int(ref.nfev),
            "ivp_method": "RK45", "ivp_rtol": chosen["rtol"] if chosen else None,
            "ivp_error": chosen["error"] if chosen else None, "ivp_wall_s": chosen["wall_s"] if chosen else None,
            "ivp_nfev": chosen["nfev"] if chosen else None,
            "speedup": chosen["wall_s"] / t_mems if chosen else None, "scan": tried}



# ----------------------------------------------------------------------------- (f), (g), (h), memory

def batch_scenarios(n: int, duration: float) -> list:
    """n default-walk scenarios with speed, seed and supply pressure varied (one controller family)."""
    from comet_sim.sim.scenario import walk_config
    return [walk_config(duration=duration, speed=0.06 + 0.005 * (i % 5), seed=i,
                        supply_pressure=12.0 + 0.5 * (i % 4)) for i in range(n)]


def bench_batch(n: int = 8, threads: int = 2, duration: float = 20.0, repeat: int = 3, quiet: bool = True) -> dict:
    """(f): n scenarios batched on ``threads`` threads against the same n run one after another."""
    from comet_sim.plants.comet3 import Comet3
    from comet_sim.sim.batch import run_walk_batch
    from comet_sim.sim.walk import run_walk
    cfgs = batch_scenarios(n, duration)
    t_ser, t_bat, same = [], [], True
    for rep in range(repeat):
        robots = [Comet3(c.plant_config()) for c in cfgs]
        t0 = time.perf_counter()
        ser = [run_walk(c, robot=r) for c, r in zip(cfgs, robots)]
        t_ser.append(time.perf_counter() - t0)
        robots = [Comet3(c.plant_config()) for c in cfgs]
        t0 = time.perf_counter()
        bat = run_walk_batch(cfgs, threads=threads, robots=robots)
        t_bat.append(time.perf_counter() - t0)
        same = same and all(np.array_equal(a.qpos, b.qpos) and np.array_equal(a.u, b.u) for a, b in zip(ser, bat))
        _say(quiet, f"  (f) rep {rep + 1}/{repeat}: serial {t_ser[-1]:.2f} s, batch {t_bat[-1]:.2f} s")
    sim_s = sum(r.n for r in ser) * CONTROL_PERIOD
    return {"n": n, "threads": threads, "duration_s": duration, "serial_wall_s": min(t_ser),
            "batch_wall_s": min(t_bat), "speedup": min(t_ser) / min(t_bat), "identical": same,
            "scenario_s_per_wall_s_serial": sim_s / min(t_ser), "scenario_s_per_wall_s_batch": sim_s / min(t_bat),
            "statuses": sorted({r.status for r in bat}), "repeats": repeat}


def bench_batch_vs_raw(n: int = 16, threads: int = 2, duration: float = 20.0, repeat: int = 3,
                       quiet: bool = True) -> dict:
    """(g): the closed loop at batch n against n x raw mj_step (the same valve openings replayed)
    on the same threads, scheduled as the loop schedules them (run_period)."""
    from concurrent.futures import ThreadPoolExecutor

    from comet_sim import hydraulics
    from comet_sim.plants.comet3 import Comet3
    from comet_sim.sim.batch import run_period, run_walk_batch
    cfgs = batch_scenarios(n, duration)
    t_loop, t_raw, match = [], [], True
    for rep in range(repeat):
        robots = [Comet3(c.plant_config()) for c in cfgs]
        t0 = time.perf_counter()
        res = run_walk_batch(cfgs, threads=threads, robots=robots)
        t_loop.append(time.perf_counter() - t0)
        raws = [Comet3(c.plant_config()) for c in cfgs]
        vs = [hydraulics.dead_zone(r.u, c.dead_zone) for r, c in zip(res, cfgs)]
        K = max(r.n for r in res)
        pool = ThreadPoolExecutor(threads) if threads > 1 else None
        t0 = time.perf_counter()
        for k in range(K):
            live = [j for j in range(n) if k < res[j].n]
            for j in live:
                raws[j].d.ctrl[raws[j].act_id] = vs[j][k]
            run_period(pool, [(raws[j].m, raws[j].d, raws[j].nstep) for j in live], threads)
        t_raw.append(time.perf_counter() - t0)
        if pool is not None:
            pool.shutdown()
        match = match and all(np.array_equal(a.d.qpos, b.d.qpos) for a, b in zip(robots, raws))
        _say(quiet, f"  (g) rep {rep + 1}/{repeat}: raw {t_raw[-1]:.2f} s, loop {t_loop[-1]:.2f} s")
    steps = sum(r.n for r in res) * raws[0].nstep
    return {"n": n, "threads": threads, "duration_s": duration, "raw_wall_s": min(t_raw),
            "loop_wall_s": min(t_loop), "ratio": min(t_raw) / min(t_loop), "replay_matches": match,
            "raw_steps_per_s": steps / min(t_raw), "loop_steps_per_s": steps / min(t_loop), "repeats": repeat}


def previous_physics(robot) -> None:
    """Put :data:`PREVIOUS_PHYSICS` on a robot's compiled model (the step before it was made cheaper)."""
    import mujoco
    m = robot.m
    for k in ("cone", "solver", "iterations", "ls_iterations", "tolerance", "disableflags"):
        setattr(m.opt, k, PREVIOUS_PHYSICS[k])
    if PREVIOUS_PHYSICS["leg_links_collide"]:
        floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        for g in range(m.ngeom):
            if g != floor and m.geom_group[g] == 3:      # the collision geoms (class "collision")
                m.geom_contype[g], m.geom_conaffinity[g] = 2, 1


def bench_physics(duration: float = 10.0, repeat: int = 3, quiet: bool = True) -> dict:
    """(h): raw steps/s of the shipped model against :func:`previous_physics`, the same valves replayed."""
    import mujoco

    from comet_sim import hydraulics
    from comet_sim.plants.comet3 import Comet3
    from comet_sim.sim.scenario import WalkConfig
    from comet_sim.sim.walk import run_walk
    cfg = WalkConfig(duration=duration)
    fast = WalkConfig(duration=duration, solver="fast")
    res = run_walk(cfg)
    v = hydraulics.dead_zone(res.u, cfg.dead_zone)
    best = {"now": math.inf, "previous": math.inf, "fast": math.inf}
    for rep in range(repeat):
        for which in ("previous", "now", "fast"):
            robot = Comet3((fast if which == "fast" else cfg).plant_config())
            if which == "previous":
                previous_physics(robot)
            step = mujoco.mj_step if which == "previous" else None        # None: step_period
            best[which] = min(best[which], replay_valves(robot, v[:res.n], step))
        _say(quiet, f"  (h) rep {rep + 1}/{repeat}: previous {best['previous']:.3f} s, now {best['now']:.3f} s, "
                    f"opt-in fast solver {best['fast']:.3f} s")
    steps = res.n * robot.nstep
    now = Comet3(cfg.plant_config()).m.opt
    return {"duration_s": duration, "steps": steps, "steps_per_s_now": steps / best["now"],
            "steps_per_s_previous": steps / best["previous"], "speedup": best["previous"] / best["now"],
            "steps_per_s_fast": steps / best["fast"], "speedup_fast": best["previous"] / best["fast"],
            "fast_note": "the opt-in [plant] solver = \"fast\" (not the default, so not what (h) measures)",
            "previous": dict(PREVIOUS_PHYSICS),
            "now": {"cone": int(now.cone), "solver": int(now.solver), "iterations": int(now.iterations),
                    "ls_iterations": int(now.ls_iterations), "tolerance": float(now.tolerance),
                    "disableflags": int(now.disableflags), "leg_links_collide": False, "sensors_every_step": False},
            "repeats": repeat}


_MEM_SCRIPT = """
import sys
from comet_sim.experiments.bench import batch_scenarios
from comet_sim.sim.batch import run_walk_batch
def rss():
    with open('/proc/self/statm') as f:
        return int(f.read().split()[1]) * 4096
n, dur = int(sys.argv[1]), float(sys.argv[2])
keep = run_walk_batch(batch_scenarios(1, dur))
r0 = rss()
keep = run_walk_batch(batch_scenarios(n, dur))
print((rss() - r0) / (n - 1))
"""


def bench_memory(n: int = 16, duration: float = 60.0) -> dict:
    """Resident memory per batched scenario [MB] with its logs (a fresh process; Linux /proc)."""
    import subprocess
    if not Path("/proc/self/statm").exists():
        return {"n": n, "duration_s": duration, "mb_per_scenario": None, "note": "no /proc on this system"}
    p = subprocess.run([sys.executable, "-c", _MEM_SCRIPT, str(n), str(duration)], capture_output=True,
                       text=True, timeout=600)
    mb = float(p.stdout.strip().splitlines()[-1]) / 1e6 if p.returncode == 0 else None
    return {"n": n, "duration_s": duration, "mb_per_scenario": mb,
            "error": None if p.returncode == 0 else p.stderr.strip().splitlines()[-1:]}

# ----------------------------------------------------------------------------- all

def run_all(quick: bool = False, quiet: bool = True) -> dict:
    """Every part, in order; returns the JSON document."""
    import mujoco
    sz = SIZES["quick" if quick else "full"]
    wall0 = time.perf_counter()
    doc: dict = {"mode": "quick" if quick else "full",
                 "machine": {"platform": platform.platform(), "python": platform.python_version(),
                             "mujoco": mujoco.__version__, "cores": os.cpu_count(),
                             "load_avg_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}}
    _say(quiet, "(a) closed loop vs raw mj_step ...")
    doc["a_closed_loop"] = bench_closed_loop(sz["walk_s"], sz["repeat"], quiet)
    _say(quiet, "(b) RAFC tick ...")
    doc["b_rafc_tick"] = bench_rafc_tick(sz["ticks"])
    _say(quiet, "(c) sweep 2 workers vs 1 ...")
    doc["c_sweep"] = bench_sweep(sz["sweep_runs"], sz["sweep_s"], quiet)
    _say(quiet, "(d) real-time factor ...")
    if sz["rtf_s"] == sz["walk_s"]:
        a = doc["a_closed_loop"]
        doc["d_realtime"] = {"duration_s": a["duration_s"], "status": a["status"], "sim_time_s": a["sim_time_s"],
                             "wall_s": a["loop_wall_s"], "realtime_factor": a["realtime_factor_loop"],
                             "raw_mj_step_realtime_factor": a["realtime_factor_raw"],
                             "note": "the (a) logging-off runs (robot built outside the timing)"}
    else:
        doc["d_realtime"] = bench_realtime(sz["rtf_s"])
    _say(quiet, "(e) MEMS vs solve_ivp ...")
    doc["e_mems"] = bench_mems(sz["mems_s"], quiet, sz["mems_ref_rtol"])
    _say(quiet, "(f) batch of 8 on 2 threads vs serial ...")
    doc["f_batch"] = bench_batch(8, 2, sz["batch_s"], sz["repeat"], quiet)
    _say(quiet, "(g) batch of 16 vs 16 x raw mj_step ...")
    doc["g_batch_vs_raw"] = bench_batch_vs_raw(16, 2, sz["batch_s"], sz["repeat"], quiet)
    _say(quiet, "(h) raw steps/s, physics now vs before ...")
    doc["h_physics"] = bench_physics(sz["batch_s"], sz["repeat"], quiet)
    doc["memory"] = bench_memory(16, sz["mem_s"])
    a, b, c, d, e = (doc[k] for k in ("a_closed_loop", "b_rafc_tick", "c_sweep", "d_realtime", "e_mems"))
    f, g, h, mem = (doc[k] for k in ("f_batch", "g_batch_vs_raw", "h_physics", "memory"))
    doc["ratios"] = {"a_logging_off": a["ratio_logging_off"], "a_logging_on": a["ratio_logging_on"],
                     "b_rafc_tick_speedup": b["speedup"], "b_rafc_tick_us": b["vectorised_us"],
                     "c_sweep_speedup": c["speedup"], "d_realtime_factor": d["realtime_factor"],
                     "e_mems_vs_solve_ivp": e["speedup"], "f_batch_speedup": f["speedup"],
                     "g_batch_vs_raw": g["ratio"], "h_physics_speedup": h["speedup"],
                     "memory_mb_per_scenario": mem["mb_per_scenario"]}
    doc["targets"] = dict(TARGETS)
    lower_is_better = ("memory_mb_per_scenario",)
    doc["targets_met"] = {k: (doc["ratios"][k] is not None and (doc["ratios"][k] <= v if k in lower_is_better
                                                                 else doc["ratios"][k] >= v))
                          for k, v in TARGETS.items()}
    doc["wall"] = {"total_s": time.perf_counter() - wall0,
                   "load_avg_end": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}
    return doc


def _f(v, fmt="{:.3g}"):
    return "n/a" if v is None else fmt.format(v)


def table(doc: dict) -> str:
    """The human summary of :func:`run_all`'s document."""
    a, b, c, d, e = (doc[k] for k in ("a_closed_loop", "b_rafc_tick", "c_sweep", "d_realtime", "e_mems"))
    t = doc["targets"]
    ok = lambda k: "met" if doc["targets_met"].get(k) else "MISSED"
    lines = [
        f"comet-sim bench ({doc['mode']}; {doc['machine']['cores']} cores, load {doc['machine']['load_avg_start']})",
        f"{'measure':44s} {'value':>12s}  target",
        f"{'(a) closed loop / raw mj_step, logging off':44s} {_f(a['ratio_logging_off']):>12s}  "
        f">= {t['a_logging_off']} {ok('a_logging_off')}",
        f"{'(a) closed loop / raw mj_step, rrd on':44s} {_f(a['ratio_logging_on']):>12s}  "
        f">= {t['a_logging_on']} {ok('a_logging_on')}",
        f"{'    raw / loop / loop+rrd steps/s':44s} {_f(a['raw_steps_per_s'], '{:.0f}'):>12s}  "
        f"{_f(a['loop_steps_per_s'], '{:.0f}')} / {_f(a['loop_rrd_steps_per_s'], '{:.0f}')}",
        f"{'(b) RAFC 18-joint tick [us] (python loop)':44s} {_f(b['vectorised_us'], '{:.1f}'):>12s}  "
        f"({_f(b['python_loop_us'], '{:.1f}')} us, {_f(b['speedup'], '{:.1f}')}x faster)",
        f"{'(c) sweep throughput 2 workers / 1':44s} {_f(c['speedup']):>12s}  "
        f">= {t['c_sweep_speedup']} {ok('c_sweep_speedup')} (two busy cores: at most "
        f"{_f(c.get('two_core_ceiling'))}x)",
        f"{'(d) real-time factor, default walk':44s} {_f(d['realtime_factor'], '{:.1f}'):>12s}  "
        f">= {t['d_realtime_factor']:g} {ok('d_realtime_factor')}",
        f"{'(e) solve_ivp time / MEMS time, equal error':44s} {_f(e['speedup']):>12s}  "
        f"(error {_f(e['mems_error'])}; rk45 rtol {_f(e['ivp_rtol'])})",
    ]
    if "f_batch" in doc:
        f, g, h, mem = (doc[k] for k in ("f_batch", "g_batch_vs_raw", "h_physics", "memory"))
        lines += [
            f"{'(f) batch N=8, 2 threads / serial':44s} {_f(f['speedup']):>12s}  "
            f">= {t['f_batch_speedup']} {ok('f_batch_speedup')} (identical {f['identical']}; two busy "
            f"cores: at most {_f(c.get('two_core_ceiling'))}x, from (c))",
            f"{'(g) closed loop N=16 / N x raw mj_step':44s} {_f(g['ratio']):>12s}  "
            f">= {t['g_batch_vs_raw']} {ok('g_batch_vs_raw')}",
            f"{'(h) raw steps/s now / previous physics':44s} {_f(h['speedup']):>12s}  "
            f">= {t['h_physics_speedup']} {ok('h_physics_speedup')} "
            f"({_f(h['steps_per_s_now'], '{:.0f}')} vs {_f(h['steps_per_s_previous'], '{:.0f}')})",
            f"{'    opt-in --solver fast / previous physics':44s} {_f(h.get('speedup_fast')):>12s}  "
            f"(no target: not the default; {_f(h.get('steps_per_s_fast'), '{:.0f}')} steps/s)",
            f"{'    memory per batched scenario [MB]':44s} {_f(mem['mb_per_scenario']):>12s}  "
            f"<= {t['memory_mb_per_scenario']:g} {ok('memory_mb_per_scenario')} ({mem['duration_s']:g} s walks)",
        ]
    return "\n".join(lines)


#: the file written in a claimed run directory when no output file is given
DEFAULT_NAME = "bench.json"


def main_run(out: str | Path | None, quick: bool = False, quiet: bool = False) -> dict:
    """Run everything, print the table (unless quiet), write the JSON.

    ``out`` None: the JSON goes to ``runs/<timestamp>/bench.json``, a new directory claimed
    (:func:`comet_sim.output.outdir.claim_out_dir`) before anything runs."""
    from comet_sim.experiments.sweep_cluster import require_distributed
    from comet_sim.output.jsonio import write_json
    from comet_sim.output.outdir import claim_out_dir
    require_distributed()            # (c) runs a Dask cluster: refused before anything is measured
    if out is None:
        with claim_out_dir(None, markers=(DEFAULT_NAME,), names=(DEFAULT_NAME,)) as od:
            return main_run(od.path / DEFAULT_NAME, quick=quick, quiet=quiet)
    doc = run_all(quick=quick, quiet=quiet)
    out = Path(out)
    write_json(out, doc)
    if not quiet:
        print(table(doc))
        print(f"-> {out}")
    return doc
