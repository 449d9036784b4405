"""The package's shape: one import namespace, layers 1-2 without MuJoCo, no clash with a user's packages."""
import importlib.metadata
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: A finder that makes these imports fail, as on a machine without them.
_BLOCK = textwrap.dedent("""
    import sys
    class _Block:
        def find_spec(self, name, path=None, target=None):
            if name.split('.')[0] in {'mujoco', 'rerun', 'matplotlib'}:
                raise ImportError(f'blocked: {name}')
    sys.meta_path.insert(0, _Block())
""")


def _run(code: str, cwd=None):
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=cwd)


def test_base_and_maths_layers_import_without_mujoco():
    code = _BLOCK + textwrap.dedent("""
        import comet_sim.gaits, comet_sim.controllers
        import comet_sim.base.config, comet_sim.base.constants, comet_sim.base.signals, comet_sim.base.progress
        import comet_sim.gaits.gait, comet_sim.gaits.ik, comet_sim.gaits.reference, comet_sim.gaits.stability
        import comet_sim.controllers.registry, comet_sim.controllers.rafc, comet_sim.controllers.mbc
        import comet_sim.hydraulics, comet_sim.plants.config, comet_sim.sim.scenario
        from comet_sim.sim.scenario import walk_config
        cfg = walk_config({"duration": 5, "controller": "rafc@d", "supply_pressure": 12})
        from comet_sim.controllers.registry import make_controller
        make_controller(cfg.controller)
        print("ok", cfg.plant_config().hydraulics.supply_pressure_mpa)
    """)
    p = _run(code)
    assert p.returncode == 0 and p.stdout.startswith("ok 12"), p.stderr


def test_blocking_finder_really_blocks():
    p = _run(_BLOCK + "import comet_sim.plants.comet3")
    assert p.returncode != 0 and "blocked: mujoco" in p.stderr


def test_only_top_level_name_is_comet_sim():
    dist = importlib.metadata.distribution("comet-sim")
    top = (dist.read_text("top_level.txt") or "").split()
    if top:                                    # a normal install records it; an editable one may not
        assert top == ["comet_sim"], top
    for name in ("controllers", "gaits", "models"):
        p = _run(f"import {name}", cwd="/")
        assert p.returncode != 0 and "No module named" in p.stderr, (name, p.stdout)


def test_a_users_models_package_does_not_break_comet_sim(tmp_path):
    pkg = tmp_path / "models"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    for name in ("controllers", "gaits"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text("")
    code = ("from comet_sim.sim.scenario import walk_config; from comet_sim.sim.walk import run_walk; "
            "r = run_walk(walk_config(duration=0.6)); print(r.status, r.n)")
    p = _run(code, cwd=tmp_path)
    assert p.returncode == 0 and p.stdout.split() == ["ok", "10"], p.stderr


def test_subpackages_are_the_repository_folders():
    import comet_sim.controllers
    import comet_sim.gaits
    import comet_sim.models
    for mod, folder in ((comet_sim.controllers, "controllers"), (comet_sim.gaits, "gaits"),
                        (comet_sim.models, "models")):
        assert Path(mod.__file__).parent.name == folder
    assert comet_sim.models.path("comet3/scene.xml").is_file()
