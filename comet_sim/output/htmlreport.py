"""Self-contained HTML reports: figures inlined as base64 PNG, inline CSS, no external files.

Generic helpers shared by every report of comet-sim:

* :func:`fig_to_img_tag` - a matplotlib figure as an ``<img>`` tag with a data URI,
* :func:`metrics_table` - a (nested) dict as an HTML table,
* :func:`write_page` - one HTML file from a title and ``(heading, html)`` sections, under a
  header naming the comet-sim version, the git commit, the date and any fields the caller adds,
* :func:`grid_table` - a rows x columns table of numbers (e.g. legs x joint types),
* :func:`targets_table` - (target, measured, met) rows with met / MISSED marks.

Every value is shown through :func:`format_value`: ``None`` reads "n/a".
"""
from __future__ import annotations

import base64
import datetime as _dt
import functools
import html
import io
import math
import os
import subprocess
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

__all__ = ["fig_to_img_tag", "metrics_table", "write_page", "format_value", "CSS", "git_commit",
           "header_fields", "grid_table", "targets_table", "LEGEND_OUTSIDE"]

#: matplotlib ``legend`` keywords that put a legend to the right of the axes, outside the data.
LEGEND_OUTSIDE = dict(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=9)

CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 2em auto;
       max-width: 1100px; color: #222; line-height: 1.4; padding: 0 1em; }
h1 { font-size: 1.6em; border-bottom: 2px solid #ccc; padding-bottom: .3em; }
h2 { font-size: 1.25em; margin-top: 1.6em; }
table { border-collapse: collapse; margin: .5em 0; font-size: .92em; }
th, td { border: 1px solid #ccc; padding: .25em .6em; text-align: left; vertical-align: top; }
th { background: #f2f2f2; }
td.num { text-align: right; font-family: "SFMono-Regular", Consolas, monospace; }
table table { margin: 0; }
img { max-width: 100%; height: auto; display: block; margin: .5em 0; }
.footer { margin-top: 3em; color: #888; font-size: .85em; }
.header { background: #f7f7f7; border: 1px solid #ddd; padding: .4em .8em; font-size: .9em; }
.header table { margin: 0; }
.header th, .header td { border: none; padding: .1em .8em .1em 0; background: none; }
.met { color: #176b1d; font-weight: bold; }
.missed { color: #b00020; font-weight: bold; }
.note { color: #555; font-size: .9em; }
"""


@functools.lru_cache(maxsize=1)
def git_commit() -> str | None:
    """``git rev-parse --short HEAD`` of the checkout the package's own files are tracked in, with
    ``-dirty`` where tracked files differ from it (``git status``; ``-status-unknown`` where that
    fails), or None (no git, an install that is not a checkout, even inside another repository).

    git runs with the environment's ``GIT_*`` variables removed and in its own session, so neither
    a ``GIT_DIR`` of another repository nor a Ctrl-C meant for comet-sim changes the answer."""
    here = Path(__file__).resolve().parent
    env = {k: v for k, v in os.environ.items() if not k.startswith("GIT_")}

    def git(*args):
        return subprocess.run(["git", *args], cwd=here, capture_output=True, text=True, timeout=5, env=env,
                              start_new_session=True)
    try:
        if git("ls-files", "--error-unmatch", Path(__file__).name).returncode != 0:
            return None                      # this file is not tracked: not comet-sim's own checkout
        r = git("rev-parse", "--short", "HEAD")
        out = r.stdout.strip()
        if r.returncode != 0 or not out:
            return None
        st = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return None
    if st.returncode != 0:
        return out + "-status-unknown"
    return out + ("-dirty" if st.stdout.strip() else "")


def provenance() -> dict:
    """What made a run's numbers, kept in its metrics.json (``wall.provenance``, beside the wall-clock
    time: what the configuration and seed do not determine) so that a page rendered again later
    names them, not the code that renders it: comet-sim's version, the git commit (None outside a
    checkout) and the date."""
    from comet_sim.base.version import __version__
    return {"comet_sim": __version__, "git_commit": git_commit(),
            "date": _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z").strip()}


def provenance_header(doc: Mapping[str, Any]) -> dict:
    """The header fields (version, commit, date) of the run whose file ``doc`` is; a file written
    before runs recorded them says so instead of naming the code that renders it."""
    wall = doc.get("wall")
    p = wall.get("provenance") if isinstance(wall, Mapping) else None
    p = doc.get("provenance") if p is None else p           # (at the top level in a few early files)
    if not isinstance(p, Mapping):
        return {"comet-sim": "not recorded", "git commit": "not recorded (a run of an older comet-sim)"}
    out = {"comet-sim": str(p.get("comet_sim") or "n/a"), "git commit": str(p.get("git_commit") or "n/a")}
    if p.get("date"):
        out["date"] = str(p["date"])
    return out


def header_fields(extra: Mapping[str, Any] | None = None, date: str | None = None) -> dict:
    """The page header: comet-sim version, git commit, date (now unless given), then ``extra``."""
    from comet_sim.base.version import __version__
    d = {"comet-sim": __version__, "git commit": git_commit() or "n/a",
         "date": date or _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z").strip()}
    d.update(extra or {})
    return d


def fig_to_img_tag(fig, dpi: int = 100, alt: str = "figure") -> str:
    """Render a matplotlib figure to PNG and return ``<img src="data:image/png;base64,...">``."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight", metadata={"Software": None})
    data = base64.b64encode(buf.getvalue()).decode("ascii")
    return f'<img alt="{html.escape(alt, quote=True)}" src="data:image/png;base64,{data}">'


def format_value(v: Any, digits: int = 6) -> str:
    """Human text of a scalar: floats to ``digits`` significant figures, None as "n/a", others via ``str``."""
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if math.isnan(v) or math.isinf(v):
            return str(v)
        return f"{v:.{digits}g}"
    return str(v)


def metrics_table(d: Mapping[str, Any], digits: int = 6) -> str:
    """A nested mapping as an HTML table: one row per key, nested mappings as inner tables.

    Lists of scalars are joined with commas; other lists are shown item by item.
    """
    def cell(v) -> str:
        if isinstance(v, Mapping):
            return metrics_table(v, digits)
        if isinstance(v, (list, tuple)):
            if all(not isinstance(x, (Mapping, list, tuple)) for x in v):
                return html.escape(", ".join(format_value(x, digits) for x in v))
            return "<br>".join(cell(x) for x in v)
        return html.escape(format_value(v, digits))

    rows = []
    for k, v in d.items():
        cls = ' class="num"' if isinstance(v, (int, float)) and not isinstance(v, bool) else ""
        rows.append(f"<tr><th>{html.escape(str(k))}</th><td{cls}>{cell(v)}</td></tr>")
    return "<table>\n" + "\n".join(rows) + "\n</table>"


def grid_table(rows: Sequence[str], cols: Sequence[str], value, digits: int = 3,
               corner: str = "") -> str:
    """A ``rows x cols`` HTML table; ``value(row, col)`` gives each cell (None: "n/a")."""
    e = html.escape
    head = f"<tr><th>{e(corner)}</th>" + "".join(f"<th>{e(c)}</th>" for c in cols) + "</tr>"
    body = "".join(f"<tr><th>{e(r)}</th>"
                   + "".join(f'<td class="num">{e(format_value(value(r, c), digits))}</td>' for c in cols)
                   + "</tr>" for r in rows)
    return f"<table>{head}{body}</table>"


def targets_table(rows: Iterable[tuple[str, str, bool | None]]) -> str:
    """(target, measured, met) rows as a table, each marked met, MISSED or n/a."""
    e = html.escape
    mark = {True: '<span class="met">met</span>', False: '<span class="missed">MISSED</span>',
            None: "n/a"}
    body = "".join(f"<tr><td>{e(str(a))}</td><td>{e(str(b))}</td><td>{mark.get(c, e(str(c)))}</td></tr>"
                   for a, b, c in rows)
    return f"<table><tr><th>target</th><th>measured</th><th>result</th></tr>{body}</table>"


def _header_html(fields: Mapping[str, Any]) -> str:
    rows = "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(format_value(v))}</td></tr>"
                   for k, v in fields.items())
    return f'<div class="header"><table>{rows}</table></div>'


def write_page(path: str | Path, title: str, sections: Iterable[tuple[str, str]],
               footer: str | None = None, header: Mapping[str, Any] | None = None) -> Path:
    """Write one self-contained HTML page: ``<h1>title</h1>``, the header, then each
    ``<h2>heading</h2>`` + html.

    The header is :func:`header_fields` (version, commit, date) updated with
    ``header`` (e.g. the scenario and the wall time; a ``date`` key there
    replaces the current date). Section bodies are inserted as given (they are
    HTML: their callers escape every value they put in); headings, the title
    and the header values are escaped. The file is written atomically. Returns
    the path written.
    """
    p = Path(path)
    hdr = dict(header or {})
    fields = header_fields(hdr, date=hdr.pop("date", None))
    parts = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
             f"<title>{html.escape(title)}</title>", f"<style>{CSS}</style>", "</head>", "<body>",
             f"<h1>{html.escape(title)}</h1>", _header_html(fields)]
    for heading, body in sections:
        parts.append(f"<section><h2>{html.escape(heading)}</h2>\n{body}\n</section>")
    if footer:
        parts.append(f'<div class="footer">{html.escape(footer)}</div>')
    parts += ["</body>", "</html>"]
    from comet_sim.output.outdir import write_text_atomic      # a temporary name, fsync, rename: never through a link
    write_text_atomic(p, "\n".join(parts) + "\n")
    return p
