"""Files of a walking run: ``timeseries.csv``, ``metrics.json``, ``report.html``, comparisons.

The report is rendered from the run's files only (``comet-sim report DIR``
re-renders it without simulating). Figures follow the paper (Barai & Nonami
2007): joint tracking per joint type (Figs. 10-12), the foot path in the X-Z
plane (Fig. 13), the compensation input (Fig. 14), the total input (Fig. 15),
roll and pitch (Fig. 16), plus the stability margin and the metrics as
tables. For a fuzzy controller (one with ``theta`` and ``xi``, e.g. RAFC) the
run also keeps ``fuzzy.npz`` (:func:`write_fuzzy`), and the report shows per
joint type the control surface theta^T xi(e, edot) at the start and the end,
the rule firing over time and the change of the theta table.
"""
from __future__ import annotations

import html
import json
import math
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from comet_sim.gaits.ik import leg_fk  # noqa: E402

from comet_sim.output.htmlreport import (LEGEND_OUTSIDE, fig_to_img_tag, format_value, grid_table,  # noqa: E402
                         metrics_table, targets_table, write_page)
from comet_sim.output.jsonio import write_json  # noqa: E402
from comet_sim.output.outdir import atomic_target  # noqa: E402
from comet_sim.base.config import ConfigError  # noqa: E402
from comet_sim.base.constants import JOINT_NAMES  # noqa: E402

TYPES = ("shoulder", "thigh", "shank")


#: Joint-angle columns of timeseries.csv, per joint: ``<joint>_ref_rad``, ``<joint>_pos_rad``.
ANGLE_UNIT = "_rad"


#: Columns of timeseries.csv whose header names their unit, against their names in files written
#: before (``t``, ``x`` ...): :func:`read_timeseries` gives both names. ``_frac``: a valve command as
#: a fraction of the full opening, in [-1, 1].
RENAMED = {"t_s": "t", "x_m": "x", "y_m": "y", "z_m": "z",
           **{f"{j}_{s}{ANGLE_UNIT}": f"{j}_{s}" for j in JOINT_NAMES for s in ("ref", "pos")},
           **{f"{j}_u_frac": f"{j}_u" for j in JOINT_NAMES}, **{f"{j}_uhyd_frac": f"{j}_uhyd" for j in JOINT_NAMES}}


def timeseries_columns() -> list[str]:
    """Header of timeseries.csv, each column with its unit: time ``t_s``; per joint the angle
    reference and position (``_rad``), the valve command u and its delay-compensation part u_hyd
    (``_frac``: fraction of the full opening); roll/pitch/yaw (``_deg``), the body position
    (``x_m``, ``y_m``, ``z_m``) and the static margin (``margin_m``)."""
    cols = ["t_s"]
    for j in JOINT_NAMES:
        cols += [f"{j}_ref{ANGLE_UNIT}", f"{j}_pos{ANGLE_UNIT}", f"{j}_u_frac", f"{j}_uhyd_frac"]
    return cols + ["roll_deg", "pitch_deg", "yaw_deg", "x_m", "y_m", "z_m", "margin_m"]


def write_timeseries(res, path: Path) -> None:
    """One row per control tick; joint angles in rad (``_rad`` columns), roll/pitch/yaw in deg."""
    n = res.n
    parts = [res.t[:, None]]
    per = np.stack([res.q_ref, res.q, res.u, res.u_hyd], axis=-1).reshape(n, 4 * len(JOINT_NAMES))
    parts += [per, np.rad2deg(res.rpy), res.xyz, res.margin[:, None]]
    data = np.hstack(parts) if n else np.zeros((0, len(timeseries_columns())))
    with atomic_target(path) as tmp:          # a temporary name, fsync, rename: never a partial file
        np.savetxt(tmp, data, delimiter=",", header=",".join(timeseries_columns()), comments="", fmt="%.10g")


def read_timeseries(path: Path) -> dict[str, np.ndarray]:
    """Columns of a timeseries.csv by name. Each column is there under both names, the header's
    with its unit (``t_s``, ``<joint>_ref_rad``, ``<joint>_u_frac`` ...) and the unit-less one of
    files written before the unit suffixes (``t``, ``<joint>_ref``, ``<joint>_u`` ...), whichever
    the file has."""
    with open(path) as fh:
        cols = fh.readline().strip().split(",")
    with warnings.catch_warnings():       # a run stopped at tick 0 has a header and no rows
        warnings.simplefilter("ignore", UserWarning)
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if data.size == 0:
        data = np.zeros((0, len(cols)))
    ts = {c: data[:, i] for i, c in enumerate(cols)}
    for new, old in RENAMED.items():
        if new in ts and old not in ts:
            ts[old] = ts[new]
        elif old in ts and new not in ts:
            ts[new] = ts[old]
    return ts


def write_metrics(metrics: dict, path: Path) -> None:
    """metrics.json, strict JSON, written atomically (:func:`comet_sim.output.jsonio.write_json`)."""
    write_json(path, metrics)


def target_checks(m: dict) -> list[tuple[str, str, bool | None]]:
    """The walking targets as (target, measured, holds) rows for one run."""
    sc = m["scenario"]
    if sc.get("terrain") in ("slope", "steps", "obstacles", "course") or \
            (sc.get("terrain") == "rough" and sc.get("terrain_scale") is not None):
        return _terrain_checks(m)
    rough = sc.get("terrain") == "rough"
    stressed = rough or sc.get("payload", 0) > 0 or sc.get("supply_pressure", 14) < 14 or sc.get("friction", 0.8) < 0.8
    lim = 4.0 if stressed else 2.0
    rows = [("does not fall", m["status"], m["status"] == "ok")]
    pk = max(m["roll_deg"]["peak"] or 0, m["pitch_deg"]["peak"] or 0)
    rows.append((f"roll/pitch peak <= {lim:g} deg", f"{pk:.2f} deg", pk <= lim))
    if not stressed:
        rms = max(m["roll_deg"]["rms"] or 0, m["pitch_deg"]["rms"] or 0)
        rows.append(("roll/pitch RMS <= 1 deg", f"{rms:.2f} deg", rms <= 1.0))
        ms = m.get("mean_speed_mps")
        if ms is not None and sc.get("speed"):
            rel = ms / sc["speed"] - 1
            rows.append(("mean speed within +-15 % of command", f"{ms:.4f} m/s ({rel:+.1%})", abs(rel) <= 0.15))
        for jt in TYPES:
            v = m["tracking_rms_deg"][jt]
            rows.append((f"{jt} tracking RMS <= 1 deg", "n/a" if v is None else f"{v:.2f} deg",
                         None if v is None else v <= 1.0))
    return rows


def _terrain_checks(m: dict) -> list[tuple[str, str, bool | None]]:
    """The shaped-terrain targets: no fall, progress, attitude against the commanded attitude;
    on fractal rough ground the roll/pitch peak and the blind touch-down error too."""
    rows = [("does not fall", m["status"], m["status"] == "ok")]
    pr = m.get("progress_ratio")
    rows.append(("progress >= 80 % of the commanded travel", "n/a" if pr is None else f"{pr:.0%}",
                 None if pr is None else pr >= 0.8))
    att = (m.get("attitude_error_deg") or {}).get("rms")
    rows.append(("attitude error <= 2 deg RMS", "n/a" if att is None else f"{att:.2f} deg",
                 None if att is None else att <= 2.0))
    if m["scenario"].get("terrain") == "rough":
        pk = max(m["roll_deg"]["peak"] or 0, m["pitch_deg"]["peak"] or 0)
        rows.append(("roll/pitch peak <= 4 deg", f"{pk:.2f} deg", pk <= 4.0))
        td = (m.get("touchdown_height_error_m") or {}).get("median")
        rows.append(("touch-down height error <= 1 cm (median)", "n/a" if td is None else f"{td * 1000:.1f} mm",
                     None if td is None else td <= 0.01))
    return rows


def _targets_html(m: dict) -> str:
    return targets_table(target_checks(m))


def _fault_time(f: dict) -> float:
    """A fault's time [s] in metrics.json (``t_s``; ``t`` in files of before the units)."""
    return f["t_s"] if "t_s" in f else f["t"]


def _mark_faults(ax, m):
    for f in m.get("faults", []):
        ax.axvline(_fault_time(f), color="red", ls=":", lw=1)


def steady_cycle(ts, m) -> np.ndarray | None:
    """Mask of the last complete gait cycle of a run (phase-aligned), or None if there is none."""
    per, t0 = m.get("gait_period_s"), m.get("gait_start_s")
    t = ts["t"]
    if not per or t0 is None or not len(t):
        return None
    n = math.floor((t[-1] + 1e-9 - t0) / per)           # cycles completed by the last sample
    if n < 2:
        return None
    a = t0 + (n - 1) * per
    mask = (t >= a - 1e-9) & (t < a + per - 1e-9)
    return mask if mask.sum() > 2 else None


def _fig_tracking(ts, m, leg="L1"):
    cyc = steady_cycle(ts, m)
    ncol = 2 if cyc is not None else 1
    fig, axes = plt.subplots(3, ncol, figsize=(12 if ncol == 2 else 9, 7), squeeze=False,
                             gridspec_kw={"width_ratios": [3, 1] if ncol == 2 else [1]})
    for row, jt in enumerate(TYPES):
        j = f"{leg}_{jt}"
        for col in range(ncol):
            ax = axes[row, col]
            sel = slice(None) if col == 0 else cyc
            tt = ts["t"][sel]
            ax.plot(tt, np.rad2deg(ts[f"{j}_ref"][sel]), "k--", lw=1.2, label="reference")
            ax.plot(tt, np.rad2deg(ts[f"{j}_pos"][sel]), lw=1.2, label=f"measured ({m['controller']})")
            ax.grid(alpha=.3)
            if col == 0:
                ax.set_ylabel(f"{jt} angle [deg]")
                _mark_faults(ax, m)
        axes[row, 0].sharex(axes[0, 0])
    axes[-1, 0].set_xlabel("time [s]")
    if ncol == 2:
        axes[0, 1].set_title("one steady cycle (the last complete one)", fontsize=10)
        axes[-1, 1].set_xlabel("time [s]")
    axes[0, 0].set_title("full run", fontsize=10)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if m.get("faults"):
        handles.append(plt.Line2D([], [], color="red", ls=":", lw=1))
        labels.append("fault")
    fig.suptitle(f"Joint tracking, leg {leg} (cf. Figs. 10-12)")
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=len(labels), fontsize=9,
               frameon=False)
    fig.tight_layout(rect=(0, 0.02, 1, 0.97))
    return fig


def _fig_foot_path(ts, m=None, leg="L1"):
    q_ref = np.stack([ts[f"{leg}_{jt}_ref"] for jt in TYPES], -1)
    q = np.stack([ts[f"{leg}_{jt}_pos"] for jt in TYPES], -1)
    p_ref, p = leg_fk(leg, q_ref), leg_fk(leg, q)
    cyc = steady_cycle(ts, m) if m is not None else None
    ncol = 2 if cyc is not None else 1
    fig, axes = plt.subplots(1, ncol, figsize=(12 if ncol == 2 else 7, 4.2), squeeze=False)
    for col in range(ncol):
        ax = axes[0, col]
        sel = slice(None) if col == 0 else cyc
        ax.plot(p_ref[sel, 0], p_ref[sel, 2], "k--", lw=1.2, label="reference")
        ax.plot(p[sel, 0], p[sel, 2], lw=1.2, label="measured")
        ax.set_xlabel("X (body frame) [m]")
        ax.set_ylabel("Z (body frame) [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=.3)
        ax.set_title("full run" if col == 0 else "one steady cycle (the last complete one)", fontsize=10)
    fig.suptitle(f"Foot path of {leg} in the X-Z plane (cf. Fig. 13)")
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="upper center", bbox_to_anchor=(0.5, 0.0),
               ncol=2, fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0.02, 1, 0.97))
    return fig


def _fig_inputs(ts, m, key, title, leg="L1"):
    fig, ax = plt.subplots(figsize=(10, 3.6))
    for jt in TYPES:
        ax.plot(ts["t"], ts[f"{leg}_{jt}_{key}"], lw=1, label=jt)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"valve command {'u_hyd' if key == 'uhyd' else 'u'}\n(normalised, [-1, 1])")
    ax.grid(alpha=.3)
    _mark_faults(ax, m)
    ax.legend(title="joint", **LEGEND_OUTSIDE)
    ax.set_title(title)
    fig.tight_layout()
    return fig


def _fig_attitude(ts, m):
    fig, axes = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    axes[0].plot(ts["t"], ts["roll_deg"], label="roll")
    axes[0].plot(ts["t"], ts["pitch_deg"], label="pitch")
    end = m.get("end_state")
    if isinstance(end, dict) and all(isinstance(end.get(k), (int, float)) for k in ("t_s", "roll_deg", "pitch_deg")):
        # the state that stopped the run, after the last tick's period (the cause's time)
        axes[0].plot([end["t_s"]] * 2, [end["roll_deg"], end["pitch_deg"]], "kx", ms=7,
                     label=f"at the stop ({m.get('status')})")
    axes[0].set_ylabel("roll, pitch [deg]")
    axes[0].legend(**LEGEND_OUTSIDE)
    axes[0].set_title("Body roll and pitch (cf. Fig. 16)")
    axes[1].plot(ts["t"], ts["margin_m"], color="tab:green", label="static margin")
    axes[1].set_ylabel("static stability\nmargin [m]")
    axes[1].set_xlabel("time [s]")
    axes[1].legend(**LEGEND_OUTSIDE)
    for ax in axes:
        ax.grid(alpha=.3)
        _mark_faults(ax, m)
    fig.tight_layout()
    return fig


def scenario_terrain(sc: dict):
    """The terrain of a run's scenario echo (regenerated from its keys and seed), or None when flat."""
    if not sc or sc.get("terrain", "flat") == "flat":
        return None
    from comet_sim.plants.terrain import make_terrain
    from comet_sim.sim.scenario import walk_config
    return make_terrain(walk_config(sc).plant_config())


def world_feet(ts) -> np.ndarray:
    """World foot positions (n, 6, 3) [m] from the logged body pose and the measured joints."""
    from comet_sim.base.constants import LEGS
    from comet_sim.gaits.posture import rotation_rp
    r, p, y = (np.deg2rad(ts[k]) for k in ("roll_deg", "pitch_deg", "yaw_deg"))
    R = np.stack([rotation_rp(a, b) for a, b in zip(r, p)]) if len(r) else np.zeros((0, 3, 3))
    cz, sz, z0, o1 = np.cos(y), np.sin(y), np.zeros_like(y), np.ones_like(y)
    Rz = np.stack([np.stack([cz, -sz, z0], -1), np.stack([sz, cz, z0], -1), np.stack([z0, z0, o1], -1)], -2)
    body = np.stack([ts["x"], ts["y"], ts["z"]], -1)
    pc = np.stack([leg_fk(leg, np.stack([ts[f"{leg}_{jt}_pos"] for jt in TYPES], -1)) for leg in LEGS], 1)
    return body[:, None, :] + np.einsum("kij,kjl,knl->kni", Rz, R, pc)


def _fig_terrain_side(ts, m):
    """Side view: the terrain profile under the legs, the body path and every foot's path."""
    terrain = scenario_terrain(m.get("scenario", {}))
    if terrain is None or len(ts["t"]) == 0:
        return None
    feet = world_feet(ts)
    x0, x1 = float(min(feet[..., 0].min(), ts["x"].min())) - 0.5, float(max(feet[..., 0].max(), ts["x"].max())) + 0.5
    xs = np.linspace(x0, x1, 800)
    fig, ax = plt.subplots(figsize=(12, 4.2))
    for yy, ls, lab in ((0.9, "-", "ground at y = +0.9 m (left feet)"), (-0.9, "--", "ground at y = -0.9 m (right feet)")):
        ax.plot(xs, terrain.profile(xs, yy), color="saddlebrown", ls=ls, lw=1.2, label=lab)
    ax.fill_between(xs, terrain.profile(xs, 0.0), np.minimum(terrain.profile(xs, 0.0).min(), 0.0) - 0.1,
                    color="tan", alpha=0.35, lw=0)
    for i, leg in enumerate(("L1", "L2", "L3", "R1", "R2", "R3")):
        ax.plot(feet[:, i, 0], feet[:, i, 2] - 0.04, lw=0.8, alpha=0.8, label=f"foot {leg}" if i < 6 else None)
    ax.plot(ts["x"], ts["z"], color="k", lw=1.8, label="body (chassis origin)")
    ax.set_xlabel("x (world) [m]")
    ax.set_ylabel("z (world) [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=.3)
    ax.legend(**{**LEGEND_OUTSIDE, "fontsize": 8})
    ax.set_title(f"Side view over the {m['scenario'].get('terrain')} terrain: body and foot paths "
                 f"(foot-sole height = centre - 0.04 m)")
    fig.tight_layout()
    return fig


# --- fuzzy-controller views (RAFC and the other theta/xi controllers) -------------------------

FUZZY_FILE = "fuzzy.npz"
SET_NAMES = ("NB", "NM", "NS", "ZE", "PS", "PM", "PB")


def write_fuzzy(res, path: Path) -> bool:
    """``fuzzy.npz`` of a run (theta at the start and the end, per-type mean rule firing per window),
    written atomically; False (nothing written) when the run's controller has no fuzzy tables."""
    if getattr(res, "fuzzy_theta_start", None) is None:
        return False
    with atomic_target(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, theta_start=res.fuzzy_theta_start, theta_end=res.fuzzy_theta_end,
                            xi=res.fuzzy_xi, xi_t=res.fuzzy_xi_t, stride=np.array(res.fuzzy_stride),
                            types=np.array(TYPES))
    return True


def read_fuzzy(path: Path) -> dict | None:
    """The arrays of ``fuzzy.npz`` (see :func:`write_fuzzy`), or None when the file is missing."""
    path = Path(path)
    if not path.is_file():
        return None
    import zipfile
    try:
        with np.load(path, allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, EOFError, OSError) as e:     # a damaged file: the report says so (exit 2)
        raise ValueError(f"{path.name}: not a readable npz ({type(e).__name__})") from None
    th0, th1, xi = d["theta_start"], d["theta_end"], d["xi"]
    if th0.shape != (18, 49) or th1.shape != (18, 49) or xi.ndim != 3 or xi.shape[1:] != (3, 49):
        raise ValueError(f"{path}: unexpected array shapes")
    return d


def _type_mean(theta: np.ndarray) -> np.ndarray:
    """(18, 49) -> (3, 49): the mean over the six legs of each joint type."""
    from comet_sim.base.constants import JOINT_TYPE_INDEX
    return np.stack([theta[JOINT_TYPE_INDEX == i].mean(axis=0) for i in range(3)])


def control_surface(theta_rules: np.ndarray, n: int = 81) -> tuple[np.ndarray, np.ndarray]:
    """theta^T xi(e, edot) of one 49-rule table over the normalised inputs [-1, 1]^2.

    Returns the grid axis (n,) and the surface (n, n) indexed [edot, e]."""
    from comet_sim.controllers.fuzzy import triangular_basis
    g = np.linspace(-1.0, 1.0, n)
    E, D = np.meshgrid(g, g)                     # rows: edot, columns: e
    xi = triangular_basis(np.stack([E.ravel(), D.ravel()], -1), 7, -1.0, 1.0)
    return g, (xi @ theta_rules).reshape(n, n)


def _fig_fuzzy_surface(fz):
    th0, th1 = _type_mean(fz["theta_start"]), _type_mean(fz["theta_end"])
    surf = [[control_surface(th[i])[1] for th in (th0, th1)] for i in range(3)]
    g = np.linspace(-1.0, 1.0, surf[0][0].shape[0])
    fig, axes = plt.subplots(3, 2, figsize=(9, 11), sharex=True, sharey=True)
    for i, jt in enumerate(TYPES):
        lim = max(np.abs(surf[i][0]).max(), np.abs(surf[i][1]).max(), 1e-9)
        levels = np.linspace(-lim, lim, 25)
        for c, when in enumerate(("start of the run", "end of the run")):
            ax = axes[i, c]
            cs = ax.contourf(g, g, surf[i][c], levels=levels, cmap="RdBu_r")
            ax.contour(g, g, surf[i][c], levels=levels[::4], colors="k", linewidths=0.4)
            ax.set_title(f"{jt}, {when}", fontsize=10)
            ax.set_aspect("equal")
            if i == 2:
                ax.set_xlabel("e, normalised [-1, 1]")
            if c == 0:
                ax.set_ylabel("edot, normalised [-1, 1]")
        cb = fig.colorbar(cs, ax=axes[i, :].tolist(), shrink=0.9, pad=0.03)
        cb.set_label("theta^T xi\n[table units]")
    fig.suptitle("RAFC control surface theta^T xi(e, edot), mean over the six legs of each type")
    return fig


def _fig_fuzzy_firing(fz):
    xi, t = fz["xi"], fz["xi_t"]
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    stride = int(fz.get("stride", 1))
    dt = (t[1] - t[0]) if len(t) > 1 else 0.06 * stride
    edges = np.r_[t, t[-1] + dt] if len(t) else np.array([0.0, 1.0])
    for i, jt in enumerate(TYPES):
        ax = axes[i]
        data = xi[:, i, :].T if len(t) else np.zeros((49, 1))
        im = ax.pcolormesh(edges, np.arange(50) - 0.5, data, cmap="magma", shading="flat",
                           norm=matplotlib.colors.PowerNorm(0.5, vmin=0.0, vmax=max(float(data.max()), 1e-9)))
        ax.set_ylabel(f"{jt}: rule i*7+j\n(e set i, edot set j)")
        ax.set_yticks([3 + 7 * k for k in range(7)], [f"e {s}" for s in SET_NAMES], fontsize=7)
        for k in range(1, 7):
            ax.axhline(7 * k - 0.5, color="w", lw=0.3)
        cb = fig.colorbar(im, ax=ax, pad=0.02)
        cb.set_label("mean firing xi [0, 1]\n(square-root scale)")
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title("Rule firing over time (mean over the six legs and over windows of "
                      f"{stride} tick{'s' if stride != 1 else ''})")
    fig.tight_layout()
    return fig


def _fig_fuzzy_theta_change(fz):
    d = _type_mean(fz["theta_end"]) - _type_mean(fz["theta_start"])
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    for i, jt in enumerate(TYPES):
        ax = axes[i]
        lim = max(float(np.abs(d[i]).max()), 1e-9)        # one scale per type: their changes differ by 100x
        tab = d[i].reshape(7, 7)
        im = ax.imshow(tab, cmap="RdBu_r", vmin=-lim, vmax=lim, origin="lower")
        for a in range(7):
            for b in range(7):
                ax.text(b, a, f"{tab[a, b]:.2g}", ha="center", va="center", fontsize=6,
                        color="w" if abs(tab[a, b]) > 0.6 * lim else "k")
        ax.set_xticks(range(7), SET_NAMES, fontsize=8)
        ax.set_yticks(range(7), SET_NAMES, fontsize=8)
        ax.set_xlabel("edot set j")
        if i == 0:
            ax.set_ylabel("e set i")
        ax.set_title(jt, fontsize=10)
        cb = fig.colorbar(im, ax=ax, shrink=0.8, pad=0.03)
        cb.set_label("theta(end) - theta(start) [table units]", fontsize=8)
    fig.suptitle("Change of the theta table over the run (end minus start, mean over the six legs; "
                 "one colour scale per joint type)")
    fig.tight_layout()
    return fig


def _fuzzy_sections(fz) -> list[tuple[str, str]]:
    d = _type_mean(fz["theta_end"]) - _type_mean(fz["theta_start"])
    nrm = lambda th: np.linalg.norm(th, axis=1)
    n0, n1 = nrm(fz["theta_start"]), nrm(fz["theta_end"])
    from comet_sim.base.constants import JOINT_TYPE_INDEX
    rows = [("|theta| at the start (max over legs)", lambda i: float(n0[JOINT_TYPE_INDEX == i].max())),
            ("|theta| at the end (max over legs)", lambda i: float(n1[JOINT_TYPE_INDEX == i].max())),
            ("largest change of one rule (mean over legs)", lambda i: float(np.abs(d[i]).max())),
            ("rule that changed most", lambda i: _rule_name(int(np.argmax(np.abs(d[i])))))]
    tab = grid_table([r[0] for r in rows], TYPES, lambda r, c: dict(rows)[r](TYPES.index(c)), digits=4)
    note = ("<p class=\"note\">The fuzzy feedback of eq. 9: 7 triangular sets NB..PB per normalised input "
            "(e and edot scaled onto [-1, 1], the edge sets saturating), 49 rules i*7+j, output theta^T xi "
            "in table units (the valve increment is out_scale times it). theta starts as the PI-like "
            "table of Fig. 8 and is adapted by eqs. 13-14.</p>")
    out = [("Fuzzy controller: summary", note + tab)]
    for title, fn in (("Fuzzy controller: control surface at the start and the end", _fig_fuzzy_surface),
                      ("Fuzzy controller: rule firing over time", _fig_fuzzy_firing),
                      ("Fuzzy controller: change of the theta table", _fig_fuzzy_theta_change)):
        fig = fn(fz)
        out.append((title, fig_to_img_tag(fig, alt=title)))
        plt.close(fig)
    return out


def _rule_name(r: int) -> str:
    return f"{r} (e {SET_NAMES[r // 7]}, edot {SET_NAMES[r % 7]})"


# --- tables ---------------------------------------------------------------------------------

def _num(v, fmt="{:.3f}", unit=""):
    return "n/a" if v is None else fmt.format(v) + (f" {unit}" if unit else "")


def scenario_summary(sc: dict) -> str:
    """One line naming a walking scenario's main settings."""
    parts = [f"{sc.get('controller')}", f"{sc.get('gait')} gait {sc.get('direction')} at "
             f"{_num(sc.get('speed'), '{:.4g}', 'm/s')}", f"{sc.get('terrain')} terrain",
             f"{_num(sc.get('duration'), '{:g}', 's')}", f"supply {_num(sc.get('supply_pressure'), '{:g}', 'MPa')}",
             f"payload {_num(sc.get('payload'), '{:g}', 'kg')}", f"friction {_num(sc.get('friction'), '{:g}')}",
             f"seed {sc.get('seed')}"]
    if sc.get("yaw_rate"):
        parts.append(f"yaw rate {sc['yaw_rate']:g} rad/s")
    if sc.get("faults"):
        parts.append(f"{len(sc['faults'])} fault(s)")
    return ", ".join(parts)


def _metrics_html(m: dict) -> str:
    tr, sh = m.get("tracking_rms_deg", {}), m.get("tracking_rms_deg_second_half") or {}
    mm = m.get("tracking_rms_mm", {})
    dr = m.get("drift_ratio") or {}
    per_type = {
        "tracking RMS [deg]": tr,
        "tracking RMS, second half [deg]": sh,
        "cylinder length RMS [mm]": mm,
        "drift ratio (last minute / second)": dr,
    }
    types = grid_table(list(per_type), TYPES, lambda r, c: per_type[r].get(c), digits=3, corner="per joint type")
    speed = m.get("mean_speed_mps")
    rows = [
        ("roll RMS / peak", f"{_num(m['roll_deg']['rms'], '{:.3f}')} / {_num(m['roll_deg']['peak'], '{:.3f}')} deg",
         "body roll after the first gait cycle"),
        ("pitch RMS / peak", f"{_num(m['pitch_deg']['rms'], '{:.3f}')} / {_num(m['pitch_deg']['peak'], '{:.3f}')} deg",
         "body pitch after the first gait cycle"),
        ("distance", _num(m.get("distance_m"), "{:.3f}", "m"), "along the initial heading"),
        ("mean speed", _num(speed, "{:.4f}", "m/s"),
         f"after the start ramp; commanded {_num(m.get('commanded_speed_mps'), '{:.4f}', 'm/s')}"),
        ("lateral drift", _num(m.get("lateral_drift_m"), "{:.3f}", "m"), "sideways from the initial heading"),
        ("yaw drift", _num(m.get("yaw_drift_deg"), "{:.2f}", "deg"), "heading change over the run"),
        ("minimum static margin", _num(m.get("min_margin_m"), "{:.3f}", "m"),
         "distance of the centre of mass to the support polygon's edge"),
        ("max |theta|", _num(m.get("theta_norm_max"), "{:.3f}"), "largest norm of a joint's fuzzy table (0: none)"),
    ]
    rows += _terrain_rows(m)
    e = html.escape
    body = "".join(f"<tr><th>{e(a)}</th><td class=\"num\">{e(b)}</td><td>{e(c)}</td></tr>" for a, b, c in rows)
    scal = f"<table><tr><th>quantity</th><th>value</th><th>meaning</th></tr>{body}</table>"
    note = ("<p class=\"note\">Tracking errors are measured angle minus reference, after the first gait cycle; "
            "cylinder lengths for the thigh and shank actuators. n/a: not measured in this run.</p>")
    return note + types + scal


def _terrain_rows(m: dict) -> list[tuple[str, str, str]]:
    """The course, attitude, feet and energy metrics (rows of the metrics table), where measured."""
    def pair(d, a, b, fmt, unit, scale=1.0):
        d = d or {}
        va, vb = d.get(a), d.get(b)
        va = None if va is None else va * scale
        vb = None if vb is None else vb * scale
        return f"{_num(va, fmt)} / {_num(vb, fmt)} {unit}"
    rows = []
    if "progress_m" in m:
        rows += [("progress", f"{_num(m.get('progress_m'), '{:.3f}', 'm')} of "
                              f"{_num(m.get('commanded_progress_m'), '{:.3f}', 'm')} "
                              f"(ratio {_num(m.get('progress_ratio'), '{:.3f}')})",
                  "along the course, against the gait's planned body travel"),
                 ("height gained", _num(m.get("height_gained_m"), "{:.3f}", "m"), "end against start")]
    if "attitude_error_deg" in m:
        rows.append(("attitude error RMS / peak", pair(m["attitude_error_deg"], "rms", "peak", "{:.3f}", "deg"),
                     "roll and pitch against the commanded attitude, after the first gait cycle"))
    if "foot_slip_m" in m:
        rows.append(("foot slip, total / largest leg", pair(m["foot_slip_m"], "total", "max_leg", "{:.3f}", "m"),
                     "horizontal travel of the feet while loaded"))
    if "hydraulic_power_w" in m:
        rows += [("hydraulic power mean / peak", pair(m["hydraulic_power_w"], "mean", "peak", "{:.0f}", "W"),
                  "supply pressure x total flow"),
                 ("hydraulic energy", _num(m.get("hydraulic_energy_j"), "{:.0f}", "J"), "over the run"),
                 ("cost of transport", _num(m.get("cost_of_transport"), "{:.2f}"),
                  "energy / (mass x g x progress), dimensionless")]
    td = m.get("touchdown_height_error_m") or {}
    if td.get("n"):
        rows.append(("touch-down height error median / max", pair(td, "median", "max", "{:.1f}", "mm", 1000.0),
                     f"sensed foothold against the ground under the foot, {td['n']} landings"))
    if "gait_hold_s" in m:
        lost = m.get("legs_without_ground") or []
        rows.append(("gait held", _num(m.get("gait_hold_s"), "{:.2f}", "s"),
                     "while a leg searched for ground" + (f"; no ground found: {', '.join(lost)}" if lost else "")))
    return rows


def _joints_html(m: dict) -> str:
    joints = m.get("joints", {})
    legs = list(dict.fromkeys(j.split("_")[0] for j in JOINT_NAMES))

    def cell(leg, jt):
        d = joints.get(f"{leg}_{jt}") or {}
        return f"{_num(d.get('rms_deg'), '{:.2f}')} / {_num(d.get('peak_deg'), '{:.2f}')}"
    note = ("<p class=\"note\">Per joint: tracking error RMS / peak [deg] after the first gait cycle; "
            "rows are the legs (L: left, R: right; 1 front to 3 rear), columns the joint types.</p>")
    return note + grid_table(legs, TYPES, cell, corner="leg")


#: units of the scenario keys shown in the report's scenario table
#: units of the scenario keys whose help text names none in brackets
_UNITS_WITHOUT_BRACKETS = {"dead_zone": "fraction of the command", "delay_scale": "x nominal",
                           "lag_scale": "x nominal", "duty_factor": "fraction of the cycle",
                           "swing_ramp": "fraction of the swing", "mirror_every": "gait cycles",
                           "friction": "coefficient", "seed": "",
                           "noslip_iterations": "iterations", "faults": ""}


def _scenario_units() -> dict:
    """Each scenario key's unit: the first ``[...]`` of its field's help text (the one place a
    field's unit is written, :func:`comet_sim.base.config.field_units`), else
    :data:`_UNITS_WITHOUT_BRACKETS`."""
    from comet_sim.base.config import field_units
    from comet_sim.sim.scenario import WalkConfig
    return {**field_units(WalkConfig), **_UNITS_WITHOUT_BRACKETS}


SCENARIO_UNITS = _scenario_units()


def _scenario_html(sc: dict) -> str:
    e = html.escape
    rows = []
    for k, v in sc.items():
        if isinstance(v, (dict, list)) and not v:
            cell = "none"
        elif isinstance(v, dict):
            cell = metrics_table(v)
        elif isinstance(v, list):
            cell = "<br>".join(e(", ".join(f"{a}={format_value(b)}" for a, b in x.items())) if isinstance(x, dict)
                               else e(format_value(x)) for x in v)
        else:
            cell = e(format_value(v))
        rows.append(f"<tr><th>{e(k)}</th><td>{cell}</td><td>{e(SCENARIO_UNITS.get(k, ''))}</td></tr>")
    note = "<p class=\"note\">The scenario's keys as in a TOML config (n/a: the default derived at run time).</p>"
    return note + "<table><tr><th>key</th><th>value</th><th>unit</th></tr>" + "".join(rows) + "</table>"


def _header(m: dict, out: Path) -> dict:
    import datetime as _dt
    wall = (m.get("wall") or {})
    wt, rtf = wall.get("wall_time_s"), wall.get("realtime_factor")
    try:
        date = _dt.datetime.fromtimestamp((out / "metrics.json").stat().st_mtime).astimezone()
        date_s = date.strftime("%Y-%m-%d %H:%M %Z").strip()
    except OSError:
        date_s = None
    h = {"scenario": scenario_summary(m.get("scenario", {})),
         "wall time": f"{_num(wt, '{:.1f}', 's')} ({_num(rtf, '{:.1f}')} x real time)" if wt is not None else "n/a",
         "simulated": _num(m.get("sim_time_s"), "{:.2f}", "s")}
    if date_s:
        h["date"] = date_s
    from comet_sim.output.htmlreport import provenance_header
    return {**h, **provenance_header(m)}          # the run's own version, commit and date (wall.provenance)


def check_walk_metrics(m, where: str) -> None:
    """ConfigError (field ``dir``) unless ``m`` reads as a walk's metrics.json: a table whose
    numbers are all finite (the writer never writes NaN or infinity), a run status, the
    controller's name as text, a simulated time >= 0 [s] and the outcome flags as booleans.
    ``where`` names the file in the message."""
    from comet_sim.base.status import RunStatus

    def bad(key, why):
        return ConfigError("dir", f"{where} is not a walk's metrics.json as written: {key}: {why}")
    if not isinstance(m, dict):
        raise bad("(top)", f"expected a table, got {type(m).__name__}")
    stack = [("", m)]
    while stack:
        path, v = stack.pop()
        if isinstance(v, dict):
            stack += [(f"{path}.{k}" if path else str(k), x) for k, x in v.items()]
        elif isinstance(v, list):
            stack += [(f"{path}[{i}]", x) for i, x in enumerate(v)]
        elif isinstance(v, float) and not math.isfinite(v):
            raise bad(path, f"{v} (a number must be finite)")
    statuses = [s.value for s in RunStatus]
    if m.get("status") not in statuses:
        raise bad("status", f"{_short(m.get('status'))} is not a run status ({', '.join(statuses)})")
    for key in ("controller", "controller_name"):
        if key in m and not isinstance(m[key], str) or key == "controller" and key not in m:
            raise bad(key, f"{_short(m.get(key))}: expected the controller's name as text")
    t = m.get("sim_time_s")
    if isinstance(t, bool) or not isinstance(t, (int, float)) or t < 0:
        raise bad("sim_time_s", f"{_short(t)}: expected the simulated time, a number >= 0 [s]")
    for key in ("fell", "diverged", "interrupted"):
        if key in m and not isinstance(m[key], bool):
            raise bad(key, f"{_short(m[key])}: expected true or false")
    if m.get("cause") is not None and not isinstance(m["cause"], str):
        raise bad("cause", f"{_short(m['cause'])}: expected text or null")


def _short(v) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def render_report(out: Path) -> Path:
    """Render ``out/report.html`` from ``out/timeseries.csv``, ``out/metrics.json`` (and ``out/fuzzy.npz``);
    a metrics.json that is not one as written is refused (:func:`check_walk_metrics`)."""
    out = Path(out)
    m = json.loads((out / "metrics.json").read_text())
    check_walk_metrics(m, str(out / "metrics.json"))
    ts = read_timeseries(out / "timeseries.csv")
    fz = read_fuzzy(out / FUZZY_FILE)
    sections = []
    esc = lambda v: html.escape(str(v))
    head = (f"<p>controller <b>{esc(m['controller'])}</b>, status <b>{esc(m['status'])}</b>"
            + (f" ({esc(m['cause'])})" if m.get("cause") else "") + f", {float(m['sim_time_s']):.1f} s simulated.</p>")
    sections.append(("Outcome and targets", head + _targets_html(m)))
    if len(ts["t"]):
        figs = [("Joint tracking (Figs. 10-12)", _fig_tracking(ts, m)),
                ("Foot path, X-Z plane (Fig. 13)", _fig_foot_path(ts, m)),
                ("Compensation input u_hyd (Fig. 14)",
                 _fig_inputs(ts, m, "uhyd", "Delay compensation input u_hyd, leg L1 (cf. Fig. 14)")),
                ("Total input u (Fig. 15)", _fig_inputs(ts, m, "u", "Total valve command u, leg L1 (cf. Fig. 15)")),
                ("Roll, pitch and stability margin (Fig. 16)", _fig_attitude(ts, m))]
        side = _fig_terrain_side(ts, m)
        if side is not None:
            figs.append(("Side view over the terrain", side))
        for title, fig in figs:
            sections.append((title, fig_to_img_tag(fig, alt=title)))
            plt.close(fig)
    if fz is not None:
        sections += _fuzzy_sections(fz)
    if m.get("faults"):
        rows = [{"t [s]": _fault_time(f), "kind": f["kind"], "joint": f["joint"], "value": f.get("value"),
                 "unit": f.get("value_unit") or ""} for f in m["faults"]]
        cols = ["t [s]", "kind", "joint", "value", "unit"]
        sections.append(("Faults (red dotted lines)",
                         grid_table([str(i + 1) for i in range(len(rows))], cols,
                                    lambda r, c: rows[int(r) - 1][c], digits=4, corner="#")))
    sections.append(("Metrics", _metrics_html(m)))
    sections.append(("Per joint: tracking error RMS / peak [deg]", _joints_html(m)))
    sections.append(("Scenario", _scenario_html(m["scenario"])))
    return write_page(out / "report.html", f"COMET-III walk: {m['controller']}", sections,
                      footer="comet-sim; figures after Barai & Nonami, Robotica 25 (2007)",
                      header=_header(m, out))
