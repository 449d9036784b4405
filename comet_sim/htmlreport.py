"""Self-contained HTML reports: figures inlined as base64 PNG, inline CSS, no external files.

Generic helpers shared by every report of comet-sim:

* :func:`fig_to_img_tag` - a matplotlib figure as an ``<img>`` tag with a data URI,
* :func:`metrics_table` - a (nested) dict as an HTML table,
* :func:`write_page` - one HTML file from a title and ``(heading, html)`` sections.
"""
from __future__ import annotations

import base64
import html
import io
import math
from pathlib import Path
from typing import Any, Iterable, Mapping

__all__ = ["fig_to_img_tag", "metrics_table", "write_page", "format_value", "CSS"]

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
"""


def fig_to_img_tag(fig, dpi: int = 100, alt: str = "figure") -> str:
    """Render a matplotlib figure to PNG and return ``<img src="data:image/png;base64,...">``."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight", metadata={"Software": None})
    data = base64.b64encode(buf.getvalue()).decode("ascii")
    return f'<img alt="{html.escape(alt, quote=True)}" src="data:image/png;base64,{data}">'


def format_value(v: Any, digits: int = 6) -> str:
    """Human text of a scalar: floats to ``digits`` significant figures, others via ``str``."""
    if isinstance(v, bool) or v is None:
        return str(v)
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


def write_page(path: str | Path, title: str, sections: Iterable[tuple[str, str]],
               footer: str | None = None) -> Path:
    """Write one self-contained HTML page: ``<h1>title</h1>`` then each ``<h2>heading</h2>`` + html.

    Section bodies are inserted as given (they are HTML: their callers escape
    every value they put in); headings and the title are escaped. The file is
    written atomically. Returns the path written.
    """
    p = Path(path)
    parts = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
             f"<title>{html.escape(title)}</title>", f"<style>{CSS}</style>", "</head>", "<body>",
             f"<h1>{html.escape(title)}</h1>"]
    for heading, body in sections:
        parts.append(f"<section><h2>{html.escape(heading)}</h2>\n{body}\n</section>")
    if footer:
        parts.append(f'<div class="footer">{html.escape(footer)}</div>')
    parts += ["</body>", "</html>"]
    from .outdir import write_text_atomic      # a temporary name, fsync, rename: never through a link
    write_text_atomic(p, "\n".join(parts) + "\n")
    return p
