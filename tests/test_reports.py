"""Reports and command-line polish: fuzzy views, page headers, tables, PNGs,
the identify Bode plot, the stand report, the progress bar, docs/config.md."""
from __future__ import annotations

import base64
import io
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from comet_sim.cli import main

ROOT = Path(__file__).resolve().parents[1]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
HEADER_FIELDS = ("comet-sim", "git commit", "date", "scenario", "wall time")


def _imgs(page: str) -> list[bytes]:
    return [base64.b64decode(b) for b in re.findall(r'<img [^>]*src="data:image/png;base64,([^"]+)"', page)]


def _check_page(page: str, header=HEADER_FIELDS) -> None:
    """Header fields present, no Python None printed, every <img> a decodable PNG."""
    text = re.sub(r'src="data:[^"]+"', "", page)
    assert "None" not in text
    hdr = text[text.index('<div class="header">'):text.index("</div>", text.index('<div class="header">'))]
    for f in header:
        assert f"<th>{f}</th>" in hdr, f
    n_img = page.count("<img ")
    imgs = _imgs(page)
    assert len(imgs) == n_img and n_img > 0
    import matplotlib.image as mpimg
    for b in imgs:
        assert b.startswith(PNG_MAGIC)
        a = mpimg.imread(io.BytesIO(b), format="png")
        assert a.ndim == 3 and a.shape[0] > 50 and a.shape[1] > 50


@pytest.fixture(scope="module")
def walks(tmp_path_factory):
    base = tmp_path_factory.mktemp("walks")
    out = {}
    for c in ("rafc", "pid"):
        d = base / c
        assert main(["walk", "--controller", c, "--duration", "8", "--no-rrd", "--quiet", "--out", str(d)]) in (0, 1)
        out[c] = d
    return out


def test_rafc_report_has_the_fuzzy_views_from_the_run(walks):
    d = walks["rafc"]
    z = np.load(d / "fuzzy.npz")
    assert z["theta_start"].shape == (18, 49) and z["theta_end"].shape == (18, 49)
    assert z["xi"].ndim == 3 and z["xi"].shape[1:] == (3, 49) and len(z["xi_t"]) == len(z["xi"])
    assert np.allclose(z["xi"].sum(axis=-1), 1.0)               # firing of the 49 rules sums to 1
    assert not np.allclose(z["theta_start"], z["theta_end"])     # rafc adapts
    page = (d / "report.html").read_text()
    for title in ("control surface at the start and the end", "rule firing over time",
                  "change of the theta table"):
        assert f"Fuzzy controller: {title}" in page
    _check_page(page)
    assert "met</span>" in page or "MISSED</span>" in page


def test_pid_report_has_no_fuzzy_section(walks):
    d = walks["pid"]
    assert not (d / "fuzzy.npz").exists()
    page = (d / "report.html").read_text()
    assert "Fuzzy controller" not in page
    _check_page(page)


def test_report_rerenders_fuzzy_views_and_per_joint_grid(walks, tmp_path):
    import shutil
    d = tmp_path / "copy"
    shutil.copytree(walks["rafc"], d)
    (d / "report.html").unlink()
    assert main(["report", str(d)]) == 0
    page = (d / "report.html").read_text()
    assert page.count("<h2>Fuzzy controller:") == 4
    grid = page[page.index("<th>leg</th>"):]
    grid = grid[:grid.index("</table>")]
    assert grid.count("<tr>") == 6 and all(f"<th>{leg}</th>" in grid for leg in ("L1", "L2", "L3", "R1", "R2", "R3"))
    assert all(f"<th>{t}</th>" in page for t in ("shoulder", "thigh", "shank"))


def test_fuzzy_arrays_absent_for_controllers_without_theta():
    from comet_sim.sim.scenario import walk_config
    from comet_sim.sim.walk import run_walk
    res = run_walk(walk_config(controller="mbc", duration=0.6))
    assert res.fuzzy_theta_start is None and res.fuzzy_xi is None
    res = run_walk(walk_config(controller="rafc", duration=0.6))
    assert res.fuzzy_xi.shape == (10, 3, 49) and res.fuzzy_stride == 1


def test_control_surface_of_the_fam_table_is_the_pi_plane():
    from comet_sim.controllers.rafc import fam_table_pi

    from comet_sim.output.walk_report import control_surface
    g, s = control_surface(fam_table_pi(), n=7)        # at the set centres: clip(3 (x_e + x_d), -3, 3)
    E, D = np.meshgrid(g, g)
    assert np.allclose(s, np.clip(3 * (E + D), -3, 3))


def test_identify_writes_a_bode_plot_and_a_report(tmp_path):
    out = tmp_path / "id"
    assert main(["identify", "--joint", "shank", "--out", str(out)]) == 0
    assert (out / "bode.png").read_bytes().startswith(PNG_MAGIC)
    page = (out / "report.html").read_text()
    assert "Bode plot" in page and "fitted" in page
    _check_page(page, header=("comet-sim", "git commit", "date", "wall time"))
    assert json.loads((out / "fit.json").read_text())["joint"] == "L2_shank"


def test_stand_writes_a_small_report(tmp_path):
    out = tmp_path / "st"
    assert main(["stand", "--duration", "1", "--out", str(out)]) == 0
    page = (out / "report.html").read_text()
    _check_page(page)
    assert "height_drift_m" in page and "met</span>" in page


def test_progress_bar_shows_eta_reaches_100_and_clears():
    from comet_sim.base.progress import Progress
    buf = io.StringIO()
    bar = Progress(10, "job", stream=buf, force=True)
    bar.update(5)
    assert "ETA" in buf.getvalue() and " 50%" in buf.getvalue()
    bar.update(10)
    bar.close()
    s = buf.getvalue()
    assert "100%" in s and s.endswith("\r")
    last = s.rstrip("\r").split("\r")[-1]
    assert last.strip() == ""                      # the line is erased
    quiet = io.StringIO()
    Progress(10, "job", stream=quiet).update(3)    # not a terminal: silent
    assert quiet.getvalue() == ""


def test_walk_progress_bar_ends_at_100_percent():
    import comet_sim.sim.batch as loop
    import comet_sim.sim.walk as walk
    from comet_sim.sim.scenario import walk_config
    seen = []

    class Spy(loop.Progress):
        def __init__(self, total, label, enabled=True):
            super().__init__(total, label, enabled=True, stream=io.StringIO(), force=True)
            seen.append(self)
    orig = loop.Progress
    loop.Progress = Spy
    try:
        walk.run_walk(walk_config(duration=0.6), quiet=False)
    finally:
        loop.Progress = orig
    assert "100%" in seen[0].stream.getvalue()


def test_help_is_plain_text_with_choices_in_usage():
    from comet_sim.cli import build_parser
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        text = p.format_help()
        assert "``" not in text and ":class:" not in text and ":func:" not in text, name
    assert "{fuzzy,fuzzy-sc,fuzzy-sc-tanh,open-loop}" in sub.choices["gyro"].format_usage()


def test_gyro_compare_defaults_its_output_directory(tmp_path):
    r = subprocess.run([sys.executable, "-m", "comet_sim", "gyro-compare", "--duration", "1.2", "--t0", "1",
                        "--quiet"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    (d,) = (tmp_path / "runs").iterdir()
    assert (d / "comparison.json").is_file() and (d / "comparison.html").is_file()
    _check_page((d / "comparison.html").read_text(), header=("comet-sim", "git commit", "date"))


def test_walk_comparison_and_sweep_pages_render_their_figures(tmp_path):
    """Every HTML page the walking commands write: header, no None, each <img> a decodable PNG."""
    comp = tmp_path / "cmp"
    assert main(["compare", "--controllers", "pid@0,mbc@1", "--duration", "2", "--quiet", "--no-rrd",
                 "--out", str(comp)]) in (0, 1)
    page = (comp / "comparison.html").read_text()
    _check_page(page, header=("comet-sim", "git commit", "date"))
    assert re.search(r"href=['\"][^'\"]*report.html", page)                  # the runs' reports are linked
    spec = tmp_path / "sweep.toml"
    spec.write_text('kind = "walk"\ncontrollers = ["pid"]\n[base]\nduration = 1.0\n'
                    '[grid]\nsupply_pressure = [12.0, 14.0]\n')
    sw = tmp_path / "sw"
    assert main(["sweep", str(spec), "--workers", "1", "--quiet", "--out", str(sw)]) in (0, 1)
    _check_page((sw / "summary.html").read_text(), header=("comet-sim", "git commit", "date"))


def test_config_docs_are_current():
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "gen_config_docs.py"), "--check"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    text = (ROOT / "docs" / "config.md").read_text()
    for key in ("supply_pressure", "fall_drop_m", "terrain_amplitude", "gamma", "csv_stride", "loop_gain"):
        assert f"`{key}`" in text
