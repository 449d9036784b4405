"""What every walking controller's tick returns, and how many controllers run as one.

:class:`StepResult` is the value of ``Controller.step(y, r)``: the valve
command ``u`` (18,) in [-1, 1] and its two parts as the controller defines
them, ``u_fb`` (feedback) and ``u_hyd`` (delay compensation or
feed-forward), all in valve units.

:func:`stack_controllers` turns N controllers of one family (same class,
same look-ahead horizon, same switches) into one controller over N x 18
joints: every per-joint array is concatenated along its joint axis, so one
``step`` call computes the N scenarios' commands at once. The controllers
compute each joint independently (element-wise operations, and reductions
only over a joint's own rules or reference rows), so every joint's numbers
are the same as when its controller runs alone. :func:`unstack_controllers`
writes the stacked state back into the N controllers (e.g. the adapted theta
after a batched run). :class:`StackedView` shows one scenario's slice of a
stacked controller (``view.theta`` is that scenario's (18, 49) table).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["StepResult", "stack_key", "stack_controllers", "unstack_controllers", "StackedView"]


class StepResult(NamedTuple):
    """One control tick's output: ``u`` the valve command, ``u_fb`` its feedback part,
    ``u_hyd`` its delay-compensation (or feed-forward) part; arrays (n,) in valve units."""
    u: np.ndarray
    u_fb: np.ndarray
    u_hyd: np.ndarray


#: attributes never stacked or compared (identity of the first controller is kept)
_KEEP_FIRST = ("name", "params")
#: attributes rebuilt for the stacked size instead of concatenated
_REBUILT = ("n", "_cols")


def _joint_axes(ctrl) -> dict[str, int]:
    """Per-joint array attributes of ``ctrl`` and their joint axis: the class's
    ``JOINT_AXIS_1`` names (arrays of shape (rows, n)), else axis 0 for arrays of leading size n."""
    n = ctrl.n
    ax1 = getattr(type(ctrl), "JOINT_AXIS_1", ())
    skip = _KEEP_FIRST + _REBUILT + tuple(getattr(type(ctrl), "STACK_IGNORE", ()))
    out = {}
    for name, v in vars(ctrl).items():
        if name in skip or not isinstance(v, np.ndarray):
            continue
        if name in ax1:
            out[name] = 1
        elif v.ndim >= 1 and v.shape[0] == n:
            out[name] = 0
    return out


def _freeze(v):
    if isinstance(v, np.ndarray):
        return ("array", v.shape, v.dtype.str, v.tobytes())
    if isinstance(v, (list, tuple)):
        return tuple(_freeze(x) for x in v)
    return v


def stack_key(ctrl) -> tuple:
    """Controllers with equal keys can be stacked: same class, same non-joint attributes
    (switches, horizon, scalar settings) and the same row counts of their (rows, n) arrays."""
    axes = _joint_axes(ctrl)
    skip = _KEEP_FIRST + _REBUILT + tuple(getattr(type(ctrl), "STACK_IGNORE", ()))
    rest = []
    for name, v in sorted(vars(ctrl).items()):
        if name in skip:
            continue
        if name in axes:
            rest.append((name, axes[name], v.shape[:axes[name]] + v.shape[axes[name] + 1:], v.dtype.str))
        else:
            rest.append((name, _freeze(v)))
    return (type(ctrl).__module__, type(ctrl).__qualname__, tuple(rest))


def stack_controllers(ctrls: list):
    """One controller over the joints of all ``ctrls`` (same :func:`stack_key`); a list of one
    returns that controller itself. Scenario i's joints are ``[i * n, (i + 1) * n)``."""
    if len(ctrls) == 1:
        return ctrls[0]
    first = ctrls[0]
    key = stack_key(first)
    for c in ctrls[1:]:
        if stack_key(c) != key:
            raise ValueError(f"cannot stack {type(c).__name__} {c.name!r} with {first.name!r}: "
                             "different class, switches, horizon or table sizes")
    out = object.__new__(type(first))
    axes = _joint_axes(first)
    for name, v in vars(first).items():
        if name in axes:
            setattr(out, name, np.concatenate([getattr(c, name) for c in ctrls], axis=axes[name]))
        else:
            setattr(out, name, v)
    out.n = first.n * len(ctrls)
    if hasattr(first, "_cols"):
        out._cols = np.arange(out.n)
    return out


def unstack_controllers(stacked, ctrls: list) -> None:
    """Write the state of ``stacked`` (from :func:`stack_controllers`) back into ``ctrls``."""
    if len(ctrls) == 1 and stacked is ctrls[0]:
        return
    n = ctrls[0].n
    axes = _joint_axes(stacked)
    skip = _KEEP_FIRST + _REBUILT + tuple(getattr(type(stacked), "STACK_IGNORE", ()))
    for i, c in enumerate(ctrls):
        sl = slice(i * n, (i + 1) * n)
        for name, v in vars(stacked).items():
            if name in skip:
                continue
            if name in axes:
                setattr(c, name, (v[sl] if axes[name] == 0 else v[:, sl]).copy())
            else:
                setattr(c, name, v)


class StackedView:
    """Scenario ``i``'s view of a stacked controller: array attributes of joint size are
    sliced to that scenario's joints (copies are not made; do not write through them),
    other attributes are the stacked controller's (``name``, ``horizon``...)."""

    def __init__(self, stacked, i: int, n: int, own=None):
        object.__setattr__(self, "_stacked", stacked)
        object.__setattr__(self, "_sl", slice(i * n, (i + 1) * n))
        object.__setattr__(self, "_own", own)

    def __getattr__(self, name):
        st = self._stacked
        if name in ("name", "params") and self._own is not None:
            return getattr(self._own, name)
        if name == "n":
            return self._sl.stop - self._sl.start
        v = getattr(st, name)
        if isinstance(v, np.ndarray) and v.ndim:
            if name in getattr(type(st), "JOINT_AXIS_1", ()) and v.ndim >= 2 and v.shape[1] == st.n:
                return v[:, self._sl]
            if v.shape[0] == st.n:
                return v[self._sl]
        return v

    def __setattr__(self, name, value):
        raise AttributeError("a stacked controller's view is read-only")
