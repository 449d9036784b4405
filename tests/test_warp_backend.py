"""The MuJoCo Warp physics backend of batches: refused cleanly where it cannot run; close to MuJoCo C."""
import sys

import numpy as np
import pytest

from comet_sim.base.config import ConfigError
from comet_sim.cli import main as cli_main
from comet_sim.sim.batch import run_walk_batch
from comet_sim.sim.scenario import walk_config
from comet_sim.sim.warp_backend import check_backend

try:
    import mujoco_warp  # noqa: F401
    import warp
    HAVE_WARP = True
except ImportError:
    HAVE_WARP = False


def test_unknown_backend_is_refused():
    with pytest.raises(ConfigError) as e:
        check_backend("tpu")
    assert e.value.field == "backend" and "cpu, warp, warp-cpu" in str(e.value)


@pytest.mark.parametrize("backend", ["warp", "warp-cpu"])
def test_warp_without_the_extra_exits_2_and_writes_nothing(backend, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "mujoco_warp", None)        # as where the gpu extra is not installed
    spec = tmp_path / "s.toml"
    spec.write_text('kind = "walk"\ncontrollers = ["pid"]\n[base]\nduration = 0.6\n')
    rc = cli_main(["sweep", str(spec), "--batch", "2", "--backend", backend, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "comet-sim[gpu]" in err[0], err
    assert not (tmp_path / "out").exists()
    with pytest.raises(ConfigError, match="not installed"):
        run_walk_batch([walk_config(duration=0.6)], backend=backend)


@pytest.mark.skipif(not HAVE_WARP, reason="MuJoCo Warp is not installed (pip install 'comet-sim[gpu]')")
def test_warp_without_a_cuda_device_is_refused():
    if warp.is_cuda_available():
        pytest.skip("a CUDA device is present")
    with pytest.raises(ConfigError, match="CUDA"):
        check_backend("warp")


@pytest.mark.skipif(not HAVE_WARP, reason="MuJoCo Warp is not installed (pip install 'comet-sim[gpu]')")
def test_warp_refuses_a_pressure_drop_and_mixed_plants():
    with pytest.raises(ConfigError, match="pressure_drop"):
        check_backend("warp-cpu", [walk_config(duration=2, faults=[{"kind": "pressure_drop", "time": 1.0,
                                                                    "value": 10.0}])])
    with pytest.raises(ConfigError, match="solver fast"):
        check_backend("warp-cpu", [walk_config(duration=2, solver="fast")])
    with pytest.raises(ConfigError, match="plant"):
        run_walk_batch([walk_config(duration=0.6), walk_config(duration=0.6, supply_pressure=12.0)],
                       backend="warp-cpu")


@pytest.mark.skipif(not HAVE_WARP, reason="MuJoCo Warp is not installed (pip install 'comet-sim[gpu]')")
def test_warp_cpu_trajectories_match_mujoco_c():
    """Two controllers, 1.8 s of closed-loop walking: MuJoCo Warp (single precision, on Warp's CPU
    device) against MuJoCo C. Measured: joint angles within 1.3e-4 deg, body within 5e-7 m."""
    cfgs = [walk_config(duration=1.8, controller=c) for c in ("pid@0", "rafc@1")]
    ref = run_walk_batch(cfgs)
    got = run_walk_batch(cfgs, backend="warp-cpu")
    for a, b in zip(ref, got):
        assert a.status == b.status == "ok" and a.n == b.n == 30
        assert np.degrees(np.max(np.abs(a.q - b.q))) < 2e-3
        assert np.max(np.abs(a.xyz - b.xyz)) < 1e-5
        assert not np.array_equal(a.q, b.q)            # a different engine really ran
