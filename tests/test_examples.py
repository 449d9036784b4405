"""examples/: each script runs with the public API only; the notebook's code cells run."""
import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

import comet_sim

ROOT = Path(__file__).resolve().parents[1]
EX = ROOT / "examples"
ALLOWED = {"argparse", "csv", "pathlib", "numpy", "matplotlib", "comet_sim"}


def _imports(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, None
        elif isinstance(node, ast.ImportFrom):
            yield node.module, [a.name for a in node.names]


@pytest.mark.parametrize("script", sorted(p.name for p in EX.glob("*.py")))
def test_examples_use_only_the_public_api(script):
    for mod, names in _imports(EX / script):
        assert mod.split(".")[0] in ALLOWED, (script, mod)
        if mod.startswith("comet_sim"):
            assert mod == "comet_sim" and all(n in comet_sim.__all__ for n in (names or [])), (script, mod)
    for node in ast.walk(ast.parse((EX / script).read_text())):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "cs":
            assert node.attr in comet_sim.__all__, (script, node.attr)


@pytest.mark.parametrize("script, args, expect", [
    ("walk_and_plot.py", ["--duration", "4", "--controller", "mbc@1", "--out", "w.png"], "figure ->"),
    ("custom_controller.py", ["--duration", "4"], "mbc@1"),
    ("custom_task.py", ["--distance", "0.2"], "ok, reached 0.2 m"),
    ("small_sweep.py", ["--out", "sw", "--duration", "3"], "4 runs, 0 errors"),
    ("gyroscope.py", ["--duration", "2"], "fuzzy-sc-tanh"),
])
def test_example_runs(tmp_path, script, args, expect):
    p = subprocess.run([sys.executable, str(EX / script), *args], cwd=tmp_path, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert expect in p.stdout
    if script == "walk_and_plot.py":
        assert (tmp_path / "w.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_notebook_code_cells_run(tmp_path, monkeypatch):
    import matplotlib
    matplotlib.use("Agg")
    nb = json.loads((EX / "paper_figures.ipynb").read_text())
    cells = ["".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code"]
    assert len(cells) >= 5
    ns: dict = {}
    monkeypatch.chdir(tmp_path)
    for i, src in enumerate(cells):
        if i == 0:
            src = src.replace("DURATION = 30.0", "DURATION = 3.0")
        exec(compile(src, f"cell-{i}", "exec"), ns)
    assert set(ns["runs"]) == {"rafc@1", "pid@0", "mbc@1"}
    import matplotlib.pyplot as plt
    plt.close("all")


def test_import_sets_no_global_state():
    code = ("import sys, comet_sim; assert 'matplotlib' not in sys.modules and 'mujoco' not in sys.modules; "
            "print(sorted(comet_sim.__all__)[:3])")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr


def test_public_api_refuses_bad_input_with_config_errors(tmp_path):
    """The calls of the flat API validate what they are given as the command line does: a
    scenario as a mapping is validated by walk_config, a GyroConfig built in Python is checked
    at construction, compare needs a controller; nothing is written for a refused call."""
    import comet_sim as cs
    with pytest.raises(cs.ConfigError) as e:
        cs.save_run({"duration": -1.0}, tmp_path / "refused")
    assert e.value.field == "duration" and not (tmp_path / "refused").exists()
    with pytest.raises(cs.ConfigError) as e:
        cs.GyroConfig(duration=-1.0)
    assert e.value.field == "duration"
    with pytest.raises(cs.ConfigError) as e:
        cs.GyroConfig(t0=40.0)            # the window must start before the end (duration 30 s)
    assert e.value.field == "t0"
    with pytest.raises(cs.ConfigError) as e:
        cs.compare([])
    assert e.value.field == "controllers"
    m = cs.save_run({"duration": 0.6, "controller": "pid"}, tmp_path / "ok", rrd=False)
    assert m["status"] == "ok" and (tmp_path / "ok" / "metrics.json").exists()


def test_public_api_takes_mappings_and_paths(tmp_path):
    """Scenarios as mappings of their keys (the gyroscope, the robot's plant) and a sweep as the
    path of its TOML, each validated as its TOML would be; other types are a TypeError."""
    import comet_sim as cs
    g = cs.run_gyro({"duration": 5.5, "t0": 5.0})
    assert g.config.duration == 5.5 and not g.interrupted
    with pytest.raises(cs.ConfigError) as e:
        cs.run_gyro({"duration": -1.0})
    assert e.value.field == "duration"
    with pytest.raises(TypeError):
        cs.run_gyro(3)
    assert cs.Comet3({"friction": 0.5}).cfg.friction == 0.5
    with pytest.raises(cs.ConfigError) as e:
        cs.Comet3({"frction": 0.5})
    assert e.value.field == "frction"
    spec = tmp_path / "s.toml"
    spec.write_text('kind = "walk"\ncontrollers = ["pid"]\n[base]\nduration = 0.6\n')
    assert cs.sweep(spec, tmp_path / "out", workers=1).statuses == {"ok": 1}
    with pytest.raises(TypeError):
        cs.run_sweep(5, tmp_path / "never")
    assert not (tmp_path / "never").exists()
