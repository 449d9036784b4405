r"""Fuzzy basis functions (singleton fuzzifier, product inference, centre average).

A fuzzy system with M rules, singleton fuzzifier, product inference engine and
centre-average defuzzifier is linear in its output centres theta:

.. math::  y(x) = \theta^T \xi(x), \qquad
           \xi_l(x) = \frac{\prod_i \mu_{F_i^l}(x_i)}{\sum_{l} \prod_i \mu_{F_i^l}(x_i)}

(Barai & Nonami 2007, eqs. 5-7; Fei et al. 2011, eq. 6; see
``docs/papers.md#fuzzy-system``).
The rules are the full grid of the per-input sets, numbered in C order with
the first input the slowest: with two inputs and ``n`` sets each, the rule for
set i of input 0 and set j of input 1 is ``i * n + j``.

Everything here is pure numpy, vectorised over leading axes: one call
evaluates all 18 joints (x of shape (18, 2)) at once.
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "triangular_memberships", "triangular_basis", "gaussian", "sigmoid",
    "product_basis", "MembershipSet", "mems_fig3_set", "mems_fig3_memberships",
]


_ARANGE: dict[int, np.ndarray] = {}


def _arange(n: int) -> np.ndarray:
    a = _ARANGE.get(n)
    if a is None:
        a = _ARANGE[n] = np.arange(n, dtype=float)
    return a


def triangular_memberships(x, n_sets: int = 7, lo: float = -1.0, hi: float = 1.0) -> np.ndarray:
    """Memberships of x in ``n_sets`` symmetric triangles with 50 % overlap on [lo, hi].

    The centres are ``linspace(lo, hi, n_sets)``; each triangle reaches zero at
    its neighbours' centres, so at any x at most two sets are active and the
    memberships sum to 1. Inputs outside [lo, hi] saturate in the edge set
    (membership 1 in the first or last set).

    Returns an array of shape ``x.shape + (n_sets,)``.
    """
    if n_sets < 2:
        raise ValueError(f"n_sets must be >= 2, got {n_sets}")
    if not hi > lo:
        raise ValueError(f"hi must exceed lo, got lo={lo}, hi={hi}")
    x = np.asarray(x, dtype=float)
    # position in units of the set spacing, clipped so edge sets saturate; at an
    # integer position the memberships are exactly 0/1 (no rounding of centres)
    s = np.minimum(np.maximum((x - lo) * ((n_sets - 1) / (hi - lo)), 0.0), n_sets - 1.0)
    return np.maximum(0.0, 1.0 - np.abs(s[..., None] - _arange(n_sets)))


def product_basis(mu: np.ndarray) -> np.ndarray:
    """Normalised product-inference basis from per-input memberships.

    ``mu`` has shape (..., n_inputs, n_sets). Returns xi of shape
    (..., n_sets**n_inputs) with the rules in C order (first input slowest),
    each row normalised to sum 1 (centre-average defuzzification).
    """
    mu = np.asarray(mu, dtype=float)
    n_inputs = mu.shape[-2]
    w = mu[..., 0, :]
    for i in range(1, n_inputs):
        w = (w[..., :, None] * mu[..., i, None, :]).reshape(*w.shape[:-1], -1)
    s = w.sum(axis=-1, keepdims=True)
    return w / np.where(s > 0.0, s, 1.0)


def triangular_basis(x, n_sets: int = 7, lo: float = -1.0, hi: float = 1.0) -> np.ndarray:
    """Fuzzy basis xi(x) with ``n_sets`` triangular sets per input.

    ``x`` has shape (..., n_inputs) in normalised units. Returns xi of shape
    (..., n_sets**n_inputs) whose rows sum to 1; rule ``i*n_sets + j`` pairs
    set i of input 0 with set j of input 1.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim == 0:
        x = x[None]
    mu = triangular_memberships(x, n_sets, lo, hi)
    if x.shape[-1] == 2:    # the controllers' case, without the generic loop
        w = (mu[..., 0, :, None] * mu[..., 1, None, :]).reshape(*x.shape[:-1], n_sets * n_sets)
        return w / w.sum(axis=-1, keepdims=True)   # triangular rows never sum to 0
    return product_basis(mu)


def gaussian(x, centre: float, width: float = 1.0) -> np.ndarray:
    """Gaussian membership ``exp(-((x - centre)/width)**2)``."""
    x = np.asarray(x, dtype=float)
    return np.exp(-((x - centre) / width) ** 2)


def sigmoid(x, centre: float, slope: float) -> np.ndarray:
    """Sigmoid membership ``1 / (1 + exp(-slope (x - centre)))``.

    A positive slope opens to the right (P3 of Fei et al. Fig. 3), a negative
    slope to the left (N3).
    """
    x = np.asarray(x, dtype=float)
    z = np.clip(-slope * (x - centre), -700.0, 700.0)
    return 1.0 / (1.0 + np.exp(z))


class MembershipSet:
    """An ordered list of membership functions of one input, evaluated together.

    ``funcs`` are callables ``f(x) -> array like x``. ``__call__(x)`` returns
    shape ``x.shape + (len(funcs),)``. Use :meth:`basis` for the product basis
    over several inputs of x shape (..., n_inputs).
    """

    def __init__(self, funcs, names=None):
        self.funcs = tuple(funcs)
        self.names = tuple(names) if names is not None else tuple(f"F{i}" for i in range(len(self.funcs)))

    def __len__(self) -> int:
        return len(self.funcs)

    def __call__(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return np.stack([f(x) for f in self.funcs], axis=-1)

    def basis(self, x) -> np.ndarray:
        """xi of shape (..., n_sets**n_inputs) for x of shape (..., n_inputs)."""
        return product_basis(self(x))


def mems_fig3_set() -> MembershipSet:
    """The six membership functions of Fei et al. (2011) Fig. 3 on [-3, 3].

    N3 = 1/(1+exp(5(x+2))), N2 = exp(-(x+1.5)^2), N1 = exp(-(x+0.5)^2),
    P1 = exp(-(x-0.5)^2), P2 = exp(-(x-1.5)^2), P3 = 1/(1+exp(-5(x-2))),
    in that order (signs restored from the figure's shape, see
    ``docs/papers.md#gyroscope-readings``).
    """
    return MembershipSet(
        [lambda x: sigmoid(x, -2.0, -5.0),
         lambda x: gaussian(x, -1.5),
         lambda x: gaussian(x, -0.5),
         lambda x: gaussian(x, 0.5),
         lambda x: gaussian(x, 1.5),
         lambda x: sigmoid(x, 2.0, 5.0)],
        names=("N3", "N2", "N1", "P1", "P2", "P3"),
    )


_FIG3_CENTRES = np.array([-2.0, -1.5, -0.5, 0.5, 1.5, 2.0])
_FIG3_SLOPES = np.array([5.0, -5.0])  # exponent factors of N3 and P3


def mems_fig3_memberships(x) -> np.ndarray:
    """The six Fig. 3 memberships of :func:`mems_fig3_set` in one vectorised pass.

    Same values as ``mems_fig3_set()(x)`` (shape ``x.shape + (6,)``, order
    N3, N2, N1, P1, P2, P3) at a fraction of the cost for small arrays; the
    MEMS controller evaluates it at every physics step.
    """
    x = np.asarray(x, dtype=float)
    d = x[..., None] - _FIG3_CENTRES
    out = np.exp(-(d * d))
    z = d[..., 0::5] * _FIG3_SLOPES
    np.minimum(z, 700.0, out=z)  # exp(-700..700) cannot overflow
    np.maximum(z, -700.0, out=z)
    out[..., 0::5] = 1.0 / (1.0 + np.exp(z))
    return out
