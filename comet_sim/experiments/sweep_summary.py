"""The sweep's summary page: DIR/summary.html, the metrics against each swept key.

One line per controller (the mean over the other keys), the columns each experiment names
(:attr:`comet_sim.experiments.protocol.Experiment.summary_plots`), and its failure-rate table.
"""
from __future__ import annotations

import threading
from pathlib import Path
from typing import Mapping, Sequence

from comet_sim.experiments.sweep_results import RESULTS, as_number as _num, name_before_units, read_results
from comet_sim.experiments.sweep_spec import SweepSpec, _experiment, config_class, run_id

SUMMARY = "summary.html"


# ----------------------------------------------------------------------------- summary.html



def _metric(r, column):
    """A summary column of row ``r``: a results.csv column, or a function of the row
    (:attr:`comet_sim.experiments.protocol.Experiment.summary_plots`); a gyro column of before the
    units were named (``rms_error.x`` for ``rms_error_nd.x``) in an older file."""
    if callable(column):
        return column(r)
    return _num(r.get(column if column in r else name_before_units(column)))


def _sortable(v):
    return (0, v, "") if isinstance(v, (int, float)) and not isinstance(v, bool) else (1, 0, str(v))


def preload() -> threading.Thread:
    """Import matplotlib (Agg) on a daemon thread, while a sweep's tasks run and the main thread
    only waits for them: half of :func:`write_summary`'s time is that import."""
    def imp() -> None:
        try:
            import matplotlib
            matplotlib.use("Agg")
            import matplotlib.pyplot  # noqa: F401
        except Exception:  # noqa: BLE001 - write_summary imports it again and reports
            pass
    t = threading.Thread(target=imp, name="comet-sim-import-matplotlib", daemon=True)
    t.start()
    return t


def write_summary(out: Path, spec: SweepSpec, scenarios: Sequence[Mapping] | None = None,
                  planned: int | None = None) -> Path:
    """DIR/summary.html: the metrics against each swept key, one line per controller (mean over
    the other keys), and for walks a fall-rate table. ``planned``: the sweep's number of runs where
    ``scenarios`` is not given (a re-render: sweep.json's ``runs``), so an incomplete one says so."""
    import html as _html

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from comet_sim.output.htmlreport import fig_to_img_tag, write_page

    kind = spec.kind
    rows = read_results(out / RESULTS)
    if scenarios is not None:
        ids = {run_id(kind, sc) for sc in scenarios}
        rows = [r for r in rows if r.get("run_id") in ids]
    good = [r for r in rows if r.get("status") != "error"]
    default_ctrl = getattr(config_class(kind)(), "controller", "")
    ctrl_of = lambda r: str(r.get("controller") if r.get("controller") is not None else default_ctrl)
    controllers = sorted({ctrl_of(r) for r in rows})
    xkeys = [k for k in spec.swept_keys() if k not in ("controller", "seed")]
    exp = _experiment(kind)
    plots = exp.summary_plots
    counts: dict = {}
    for r in rows:
        counts[r.get("status")] = counts.get(r.get("status"), 0) + 1
    intro = (f"<p>{len(rows)} runs of {len(scenarios) if scenarios is not None else max(planned or 0, len(rows))} "
             f"({', '.join(f'{k}: {v}' for k, v in sorted(counts.items(), key=str))}). Swept: "
             f"{_html.escape(', '.join(spec.swept_keys()))}. Each point is the mean over the runs sharing "
             f"that value (the other swept keys and seeds vary); error rows are left out.</p>")
    planned = len(scenarios) if scenarios is not None else max(planned or 0, len(rows))
    if len(rows) < planned:             # an interrupted sweep (or one still to be resumed)
        intro += (f"<p><b>Incomplete:</b> {len(rows)} of {planned} runs have a row; this is not a finished "
                  "sweep (<code>comet-sim sweep ... --resume</code> runs the rest).</p>")
    sections = [("Sweep", intro)]
    from comet_sim.base.config import field_units
    units = field_units(config_class(kind))
    for key in xkeys:
        fig, axes = plt.subplots(1, len(plots), figsize=(4.2 * len(plots), 3.4), squeeze=False)
        for ax, (label, mkey) in zip(axes[0], plots):
            for c in controllers:
                groups: dict = {}
                for r in good:
                    if ctrl_of(r) != c or r.get(key) is None:
                        continue
                    v = _metric(r, mkey)
                    if v is not None:
                        groups.setdefault(r[key], []).append(v)
                if not groups:
                    continue
                xs = sorted(groups, key=_sortable)
                ys = [sum(groups[x]) / len(groups[x]) for x in xs]
                xplot = xs if all(isinstance(x, (int, float)) for x in xs) else [str(x) for x in xs]
                ax.plot(xplot, ys, "o-", ms=4, lw=1.2, label=c)
            ax.set_xlabel(f"{key} [{units[key]}]" if units.get(key) else key)
            ax.set_ylabel(label, fontsize=9)
            ax.set_title(label, fontsize=10)
            ax.grid(alpha=0.3)
        if axes[0][0].get_legend_handles_labels()[0]:      # nothing plotted yet (no finished rows): no legend
            axes[0][0].legend(fontsize=8)
        fig.tight_layout()
        sections.append((f"Against {key}", fig_to_img_tag(fig, alt=f"metrics against {key}")))
        plt.close(fig)
    if len(controllers) > 1:            # the controllers side by side: each metric's mean over every run
        fig, axes = plt.subplots(1, len(plots), figsize=(4.2 * len(plots), 3.4), squeeze=False)
        for ax, (label, mkey) in zip(axes[0], plots):
            means = []
            for c in controllers:
                vals = [v for r in good if ctrl_of(r) == c and (v := _metric(r, mkey)) is not None]
                means.append(sum(vals) / len(vals) if vals else float("nan"))
            ax.bar(range(len(controllers)), means, color="#4c72b0")
            ax.set_xticks(range(len(controllers)))
            ax.set_xticklabels(controllers, rotation=20, fontsize=8)
            ax.set_ylabel(label, fontsize=9)
            ax.set_title(label, fontsize=10)
            ax.grid(axis="y", alpha=0.3)
        fig.tight_layout()
        sections.append(("By controller", fig_to_img_tag(fig, alt="metrics by controller")))
        plt.close(fig)
    flag = exp.summary_flag
    sections.append(({"fell": "Fall rate", "diverged": "Divergence"}.get(flag, flag.capitalize()),
                     _fall_tables(rows, controllers, ctrl_of, spec, flag=flag)))
    title = f"{len(rows)} runs" if len(rows) >= planned else f"{len(rows)} of {planned} runs (incomplete)"
    return write_page(out / SUMMARY, f"comet-sim sweep ({kind}): {title}", sections,
                      footer=f"results: {RESULTS}")


def _fall_tables(rows, controllers, ctrl_of, spec: SweepSpec, flag: str = "fell") -> str:
    import html as _html
    esc = _html.escape

    def cell(rs):
        done = [r for r in rs if r.get("status") != "error"]
        if not done:
            return "-"
        n = sum(1 for r in done if r.get(flag) is True)
        return f"{n}/{len(done)} ({100.0 * n / len(done):.0f} %)"

    head = "<tr><th>controller</th><th>runs</th><th>errors</th><th>" + esc(flag) + " rate</th></tr>"
    body = []
    for c in controllers:
        rs = [r for r in rows if ctrl_of(r) == c]
        body.append(f"<tr><td>{esc(c)}</td><td class='num'>{len(rs)}</td>"
                    f"<td class='num'>{sum(1 for r in rs if r.get('status') == 'error')}</td>"
                    f"<td class='num'>{cell(rs)}</td></tr>")
    parts = ["<table>\n" + head + "\n" + "\n".join(body) + "\n</table>"]
    from comet_sim.base.config import field_units
    units = field_units(config_class(spec.kind))
    for key in spec.grid:
        if key == "controller":
            continue
        label = f"{key} [{units[key]}]" if units.get(key) else key
        vals = sorted({r.get(key) for r in rows if r.get(key) is not None}, key=_sortable)
        h = f"<tr><th>{esc(label)}</th>" + "".join(f"<th>{esc(c)}</th>" for c in controllers) + "</tr>"
        b = [f"<tr><td class='num'>{esc(str(v))}</td>" + "".join(
            f"<td class='num'>{cell([r for r in rows if ctrl_of(r) == c and r.get(key) == v])}</td>"
            for c in controllers) + "</tr>" for v in vals]
        parts.append(f"<p>{esc(flag)} rate by {esc(label)}:</p><table>\n" + h + "\n" + "\n".join(b) + "\n</table>")
    return "\n".join(parts)
