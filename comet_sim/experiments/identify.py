r"""Joint identification: excite one joint of the standing robot, measure its FRF, fit eq. 17.

Procedure (``comet-sim identify --joint L2_thigh --out DIR``):

1. start from the standing keyframe under the proportional hold of
   :mod:`comet_sim.experiments.stand` (dead zone pre-compensated, loop gain
   ``JointHydraulics.loop_gain``: :math:`u = K_p (r - y)`, :math:`K_p =
   K / v_{max}`);
2. lift the tested leg's foot off the ground (thigh +12 deg, shank +15 deg,
   a smooth 3 s ramp), so the joint moves its own link and not the body;
3. add a multisine to that joint's sensor reference: 12 harmonics
   :math:`\omega_k = k\,2\pi/T_p` of a period :math:`T_p = 126` s (2100
   control periods), log-spaced over 0.1-3 rad/s, Schroeder phases, equal
   amplitudes of 0.4 deg (converted to cylinder length by the moment arm);
4. after a settling period, record one whole period and take the ratio of the
   DFT bins of the sensor reading and the reference: :math:`G(j\omega_k)`;
5. fit eq. 17, :math:`G(s) = \frac{\omega_n^2}{s^2 + 2\zeta\omega_n s +
   \omega_n^2}\frac{1 - sT/2}{1 + sT/2}`, by least squares on magnitude [dB]
   and phase [deg] (:func:`fit_eq17`).

Outputs ``frf.csv`` (``omega_rad_s,magnitude_db,phase_deg``), ``fit.json``
(``zeta``, ``wn_rad_s``, ``T_s``, plus the target and the errors against it; each key names its
unit; files of before the units named ``wn`` and ``T``),
``bode.png`` (the measured response against eq. 17 with the paper's and the
fitted parameters) and ``report.html`` (that plot and the fit as tables).
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from comet_sim.base.constants import JOINT_TYPES

from comet_sim.base.constants import EQ17

from comet_sim.hydraulics import eq17_response
from comet_sim.base.constants import JOINT_NAMES
from comet_sim.plants.config import PlantConfig, joint_index
from comet_sim.plants.comet3 import Comet3
from comet_sim.experiments.stand import HoldController
from comet_sim.output.jsonio import write_json

#: eq. 17's parameters as the fit, its target and fit.json name them (their units by suffix), in
#: the order of :func:`comet_sim.hydraulics.eq17_response`'s arguments and of EQ17's rows
PARAMS = ("zeta", "wn_rad_s", "T_s")
#: the unit of each of fit.json's parameters (its ``units``)
UNITS = {"T_s": "s", "wn_rad_s": "rad/s", "zeta": "1 (damping ratio)"}

HARMONICS = np.array([2, 3, 4, 6, 8, 11, 15, 20, 27, 36, 48, 60])
PERIOD_TICKS = 2100
LIFT_DEG = {"thigh": 12.0, "shank": 15.0}


def multisine(n_ticks: int, ts: float, amplitude: float, harmonics=HARMONICS, period_ticks=PERIOD_TICKS):
    """Schroeder-phased multisine (n_ticks,) and its frequencies [rad/s]."""
    w = 2 * np.pi * harmonics / (period_ticks * ts)
    n = len(harmonics)
    phase = -np.pi * np.arange(1, n + 1) * np.arange(n) / n
    t = np.arange(n_ticks) * ts
    return amplitude * np.sin(np.outer(t, w) + phase).sum(axis=1), w


def fit_eq17(omega, G, x0=(2.0, 3.0, 0.2)) -> dict:
    """Least-squares fit of eq. 17's (zeta, wn, T) to a measured response G(j omega):
    ``{"zeta": [1], "wn_rad_s": [rad/s], "T_s": [s]}``."""
    from scipy.optimize import least_squares

    def res(p):
        c = eq17_response(omega, *p) / G
        return np.r_[20 * np.log10(np.abs(c)), np.angle(c, deg=True) / 7.5]

    r = least_squares(res, x0, bounds=([0.2, 0.1, 0.0], [20.0, 50.0, 2.0]))
    return dict(zip(PARAMS, map(float, r.x)))


def identify(joint: str, cfg: PlantConfig | None = None, settle_s: float = 15.0,
             amplitude_deg: float = 0.4, *, stop: Callable[[], bool] | None = None,
             on_tick: Callable | None = None) -> dict:
    """Run the identification experiment; returns omega, G, the fit and the target comparison.

    ``on_tick(k, t, robot, hold)`` is called after each control period (it must not change
    the run); ``stop()``, if given, is polled then too and, once true, ends the run by raising
    :class:`comet_sim.base.signals.Interrupted` (the fit needs the whole excitation period).
    """
    j = joint_index(joint if "_" in joint else f"L2_{joint}")
    jt = JOINT_TYPES[j % 3]
    robot = Comet3(cfg)
    ts = robot.control_period
    hold = HoldController(robot)
    q_lift = robot.geom.stand_q.ravel().copy()
    leg0 = 3 * (j // 3)
    q_lift[leg0 + 1] += np.deg2rad(LIFT_DEG["thigh"])
    q_lift[leg0 + 2] += np.deg2rad(LIFT_DEG["shank"])
    y_stand, y_lift = robot.to_sensor(robot.geom.stand_q.ravel()), robot.to_sensor(q_lift)
    arm = 1.0 if jt == "shoulder" else abs(float(
        (robot.to_sensor(q_lift + np.eye(18)[j] * 1e-6) - y_lift)[j] / 1e-6))
    n_lift = int(round(3.0 / ts))
    n_settle = int(round(settle_s / ts))
    n_total = n_lift + n_settle + PERIOD_TICKS
    excite, omega = multisine(n_settle + PERIOD_TICKS, ts, np.deg2rad(amplitude_deg) * arm)
    r_log, y_log = np.zeros(PERIOD_TICKS), np.zeros(PERIOD_TICKS)
    for k in range(n_total):
        if k < n_lift:
            s = k / n_lift
            r = y_stand + (y_lift - y_stand) * (3 * s * s - 2 * s ** 3)
        else:
            r = y_lift.copy()
            r[j] += excite[k - n_lift]
        y = robot.sensors()["y"]
        if k >= n_lift + n_settle:
            r_log[k - n_lift - n_settle], y_log[k - n_lift - n_settle] = r[j], y[j]
        robot.write_valves(hold.command(y, r))
        robot.step_period()
        if on_tick is not None:
            on_tick(k, robot.time, robot, hold)
        if stop is not None and stop():
            import signal

            from comet_sim.base.signals import Interrupted
            raise Interrupted(signal.SIGINT)
    cause = robot.diverged()
    if cause:
        raise RuntimeError(f"identification diverged at t={robot.time:.2f} s: {cause}")
    R, Y = np.fft.rfft(r_log - r_log.mean()), np.fft.rfft(y_log - y_log.mean())
    # y(k) is sampled at the same instant as r(k) (before the command of tick k)
    G = Y[HARMONICS] / R[HARMONICS]
    fit = fit_eq17(omega, G, x0=EQ17[jt])
    target = eq17_response(omega, *EQ17[jt])
    err_db = 20 * np.log10(np.abs(G) / np.abs(target))
    err_deg = np.angle(G / target, deg=True)
    return {"joint": JOINT_NAMES[j], "joint_type": jt, "omega": omega, "G": G, "fit": fit,
            "target": dict(zip(PARAMS, EQ17[jt])),
            "max_err_db": float(np.max(np.abs(err_db))), "max_err_deg": float(np.max(np.abs(err_deg)))}


#: the files of an identification, in the order they are put in place (fit.json, the outcome, last)
OUTPUT_FILES = ("frf.csv", "bode.png", "report.html", "fit.json")


def bode_figure(result: dict):
    """Magnitude [dB] and phase [deg] against frequency [rad/s]: the measured FRF, eq. 17 with the
    paper's parameters and eq. 17 with the fitted ones."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from comet_sim.output.htmlreport import LEGEND_OUTSIDE
    w, G = np.asarray(result["omega"]), np.asarray(result["G"])
    wd = np.logspace(np.log10(w.min() / 1.5), np.log10(w.max() * 1.5), 300)
    tg, ft = result["target"], result["fit"]
    curves = [(f"eq. 17, paper (zeta {tg['zeta']:.3g}, wn {tg['wn_rad_s']:.3g} rad/s, T {tg['T_s']:.3g} s)",
               eq17_response(wd, *(tg[k] for k in PARAMS)), dict(color="k", ls="--")),
              (f"eq. 17, fitted (zeta {ft['zeta']:.3g}, wn {ft['wn_rad_s']:.3g} rad/s, T {ft['T_s']:.3g} s)",
               eq17_response(wd, *(ft[k] for k in PARAMS)), dict(color="tab:orange"))]
    fig, (am, ap) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for label, H, kw in curves:
        am.semilogx(wd, 20 * np.log10(np.abs(H)), lw=1.3, label=label, **kw)
        ap.semilogx(wd, np.unwrap(np.angle(H)) * 180 / np.pi, lw=1.3, **kw)
    am.semilogx(w, 20 * np.log10(np.abs(G)), "o", color="tab:blue", ms=5, label="measured (multisine FRF)")
    ap.semilogx(w, np.unwrap(np.angle(G)) * 180 / np.pi, "o", color="tab:blue", ms=5)
    am.set_ylabel("magnitude [dB]")
    ap.set_ylabel("phase [deg]")
    ap.set_xlabel("frequency [rad/s]")
    for a in (am, ap):
        a.grid(alpha=.3, which="both")
    am.legend(**LEGEND_OUTSIDE)
    am.set_title(f"Frequency response of {result['joint']} against eq. 17 (Barai & Nonami 2007)")
    fig.tight_layout()
    return fig


def write_report(result: dict, out: Path, wall_time_s: float | None = None) -> None:
    """``out/bode.png`` and ``out/report.html`` of one identification."""
    import matplotlib.pyplot as plt

    from comet_sim.output.htmlreport import fig_to_img_tag, grid_table, targets_table, write_page
    from comet_sim.output.outdir import atomic_target
    fig = bode_figure(result)
    with atomic_target(Path(out) / "bode.png") as tmp, open(tmp, "wb") as fh:
        fig.savefig(fh, format="png", dpi=100, bbox_inches="tight", metadata={"Software": None})
    img = fig_to_img_tag(fig, alt="Bode plot")
    plt.close(fig)
    tg, ft = result["target"], result["fit"]
    names = {"damping ratio zeta": "zeta", "natural frequency wn [rad/s]": "wn_rad_s", "delay T (Pade) [s]": "T_s"}
    tab = grid_table(list(names), ["paper (eq. 17)", "fitted"],
                     lambda r, c: (tg if c.startswith("paper") else ft)[names[r]], digits=4, corner="parameter")
    checks = targets_table([("max magnitude error vs eq. 17 <= 2 dB", f"{result['max_err_db']:.2f} dB",
                             result["max_err_db"] <= 2.0),
                            ("max phase error vs eq. 17 <= 15 deg", f"{result['max_err_deg']:.1f} deg",
                             result["max_err_deg"] <= 15.0)])
    note = ("<p class=\"note\">The joint's sensor reading over its reference under the standing "
            "proportional hold, the foot lifted, from one period of a 12-harmonic multisine (0.1-3 rad/s). "
            "Eq. 17: G(s) = wn^2 / (s^2 + 2 zeta wn s + wn^2) (1 - sT/2) / (1 + sT/2).</p>")
    header = {"joint": result["joint"], "experiment": "multisine FRF, 12 harmonics, one 126 s period"}
    if wall_time_s is not None:
        header["wall time"] = f"{wall_time_s:.1f} s"
    write_page(Path(out) / "report.html", f"COMET-III joint identification: {result['joint']}",
               [("Bode plot", note + img), ("Fit of eq. 17", tab), ("Against the paper", checks)],
               header=header)


def fit_record(result: dict) -> dict:
    """What fit.json holds: the fitted zeta, wn_rad_s, T_s, the joint, the target and the errors
    against it (each key names its unit; :data:`UNITS`)."""
    fit = dict(result["fit"])
    fit.update({"joint": result["joint"], "target": result["target"],
                "max_error_vs_eq17_db": result["max_err_db"], "max_error_vs_eq17_deg": result["max_err_deg"],
                "units": dict(UNITS)})
    return fit


def write_outputs(result: dict, out: Path, wall_time_s: float | None = None) -> None:
    """Write ``frf.csv``, ``fit.json``, ``bode.png`` and ``report.html`` into ``out``."""
    G, w = result["G"], result["omega"]
    rows = np.column_stack([w, 20 * np.log10(np.abs(G)), np.unwrap(np.angle(G)) * 180 / np.pi])
    np.savetxt(out / "frf.csv", rows, delimiter=",", header="omega_rad_s,magnitude_db,phase_deg",
               comments="", fmt="%.8g")
    write_json(out / "fit.json", fit_record(result))
    write_report(result, out, wall_time_s)
