"""The physics of a batch on MuJoCo Warp: one model, N worlds, stepped on a GPU (or Warp's CPU device).

:func:`comet_sim.sim.batch.run_walk_batch` steps each scenario's ``MjData`` with MuJoCo C by
default (``backend="cpu"``). With ``backend="warp"`` the physics of each 0.06 s period runs
instead on MuJoCo Warp (the ``gpu`` extra: ``pip install -e '.[gpu]'``), all scenarios as
the worlds of one ``mujoco_warp`` model; ``backend="warp-cpu"`` runs the same on Warp's CPU
device (slow; for checking it against MuJoCo C where no GPU exists).

The valve chain stays native on the device: the actuators' transport delay (history
buffers), ``filterexact`` lag, affine gain/bias and force caps are MuJoCo actuator features
that MuJoCo Warp implements. The dead zone, the controllers, the references and the logs
stay on the host and run per period, vectorised over the batch, exactly as with MuJoCo C:
before each period the scenarios' valve commands go to the device, after it each stepping
scenario's state comes back into its ``MjData`` (``mujoco_warp.get_data_into``), so the
rest of the loop reads the same fields either way.

Limits (each a :class:`~comet_sim.base.config.ConfigError` naming ``backend``, exit 2 in
the CLI, before anything runs): the scenarios must share one plant (every model array equal:
the same structure and the same pressure, friction, dead zone, gains...; controllers, gaits,
seeds and faults other than pressure drops may differ); a pressure drop (it rewrites the
model's gains during the run) is refused; ``warp`` needs the extra and a CUDA device.
MuJoCo Warp computes in single precision, so results are close to MuJoCo C's but not
bit-identical (tests/test_warp_backend.py compares them).
"""
from __future__ import annotations

import sys

import numpy as np

from comet_sim.base.config import ConfigError
from comet_sim.base.nativeio import native_output_captured

#: The physics backends of a batch.
BACKENDS = ("cpu", "warp", "warp-cpu")

#: Model arrays that must agree across the batch (they are written after compiling, per scenario).
_RUNTIME_ARRAYS = ("actuator_gainprm", "actuator_biasprm", "actuator_forcerange", "actuator_dynprm",
                   "dof_damping", "geom_friction", "body_mass", "opt.timestep")


def check_backend(backend: str, configs=()) -> None:
    """ConfigError (field ``backend``) unless ``backend`` can run ``configs`` here."""
    if backend not in BACKENDS:
        raise ConfigError("backend", f"unknown value {backend!r}; allowed: {', '.join(BACKENDS)}")
    if backend == "cpu":
        return
    with native_output_captured() as captured:
        try:
            import warp as wp
            _quiet_warp(wp)
            import mujoco_warp  # noqa: F401
        except ImportError as e:
            missing: str | None = e.name or "mujoco_warp"
        else:
            missing = None
            has_cuda = wp.is_cuda_available()        # initialises Warp (banner and driver warning captured)
    if missing is not None:
        raise ConfigError("backend", f"{backend} needs MuJoCo Warp, which is not installed ({missing}): "
                                     f"pip install 'comet-sim[gpu]'") from None
    if backend == "warp" and not has_cuda:
        raise ConfigError("backend", "warp needs a CUDA device and none is present; use backend cpu "
                                     "(or warp-cpu, Warp's CPU device, to check the backend)")
    _replay(captured)         # it can run: pass on what Warp warned of, bar the expected missing driver
    for i, cfg in enumerate(configs):
        if cfg.noslip_iterations:
            raise ConfigError("backend", f"scenario {i}: noslip_iterations {cfg.noslip_iterations} is not "
                                         f"checked on the {backend} backend; use backend cpu")
        if cfg.solver != "default":
            raise ConfigError("backend", f"scenario {i}: solver {cfg.solver} is not checked on the {backend} "
                                         f"backend; use backend cpu")
        if any(f.kind == "pressure_drop" for f in cfg.faults):
            raise ConfigError("backend", f"scenario {i}: a pressure_drop rewrites the model during the run, "
                                         f"which the {backend} backend does not follow; use backend cpu")


#: Warp's native warning where no NVIDIA driver exists (expected on warp-cpu; warp is refused then).
_NO_DRIVER = "Could not find or load the NVIDIA CUDA driver"


def _quiet_warp(wp) -> None:
    """No "Warp ... initialized" banner on stdout when Warp initialises (warp.config.log_level in
    Warp >= 1.10, warp.config.quiet before)."""
    cfg = wp.config
    if hasattr(cfg, "log_level") and hasattr(wp, "LOG_WARNING"):
        cfg.log_level = max(int(cfg.log_level), int(wp.LOG_WARNING))
    else:
        cfg.quiet = True


def _replay(lines: list[str]) -> None:
    for line in lines:
        if line.strip() and _NO_DRIVER not in line:
            print(line, file=sys.stderr)


def _model_array(m, name: str) -> np.ndarray:
    obj = m
    for part in name.split("."):
        obj = getattr(obj, part)
    return np.asarray(obj)


class WarpPhysics:
    """N worlds of one model on MuJoCo Warp; :meth:`step` advances the given scenarios one period."""

    def __init__(self, models, datas, device: str | None = None):
        import mujoco_warp as mjw
        import warp as wp
        self.mjw, self.wp = mjw, wp
        m0 = models[0]
        for i, m in enumerate(models[1:], start=1):
            if m.nq != m0.nq or m.nu != m0.nu or m.ngeom != m0.ngeom or any(
                    not np.array_equal(_model_array(m, a), _model_array(m0, a)) for a in _RUNTIME_ARRAYS):
                raise ConfigError("backend", f"scenario {i}'s plant differs from scenario 0's; the warp "
                                             f"backend runs scenarios of one plant (group them, or use cpu)")
        self.device = wp.get_device(device) if device else wp.get_preferred_device()
        self.n = len(datas)
        with wp.ScopedDevice(self.device):
            self.m = mjw.put_model(m0)
            self.d = mjw.put_data(m0, datas[0], nworld=self.n)
        self._mjm = m0

    def step(self, lanes, nstep: int) -> None:
        """One period of ``nstep`` physics steps for every world, with the lanes' valve commands;
        the state of each of ``lanes`` (objects with ``i``, ``m`` and ``d``) is read back."""
        wp, mjw = self.wp, self.mjw
        ctrl = self.d.ctrl.numpy()
        for ln in lanes:
            ctrl[ln.i] = ln.d.ctrl
        with wp.ScopedDevice(self.device):
            wp.copy(self.d.ctrl, wp.array(ctrl, dtype=self.d.ctrl.dtype))
            for _ in range(nstep):
                mjw.step(self.m, self.d)
            wp.synchronize()
        for ln in lanes:
            mjw.get_data_into(ln.d, ln.m, self.d, world_id=ln.i)
