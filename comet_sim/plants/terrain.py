"""Terrain vocabulary: slopes, stairs, fractal rough ground, obstacles and a combined course.

Pure numpy (no MuJoCo): a :class:`Terrain` is a description that
:func:`comet_sim.plants.comet3.build_model` turns into MuJoCo geoms (one
heightfield that replaces the floor plane, and/or static boxes on it), and
that the foothold planner, the metrics and the report read through one exact
height function :meth:`Terrain.height`. Everything is generated
deterministically from the scenario's seed.

World frame: x forward (the chassis' heading at the start), y left, z up; the
robot starts standing at the origin. The feature lies along the walk: it begins
``terrain_run_in`` m ahead of the chassis centre (a flat run-in) and is
``terrain_length`` m long along +x, or, for a backward walk
(``terrain_behind``), the same feature mirrored onto -x (``up`` still climbs);
the arena is the square of half-side ``terrain_half_m``.

Kinds
-----
* ``flat``: the floor plane.
* ``rough``: without ``terrain_scale``, the smooth random heightfield of the
  benchmark (Gaussian-filtered white noise on 0.15 m cells, peak
  ``terrain_amplitude``); with ``terrain_scale`` [m], a fractal (fBm, value
  noise) field: three octaves of bicubic-interpolated random lattices of
  spacing scale, scale/2, scale/4 with gains 1, 1/2, 1/4, faded in over 1 m
  from the run-in, rescaled to the peak ``terrain_amplitude``.
* ``slope``: a ramp of ``slope_deg`` going ``terrain_direction`` (up or down)
  over ``terrain_length``; its foot and top are rounded over
  ``slope_blend_m`` (the inclination changes linearly there), then a plateau.
  Going down, the robot starts on the top plateau.
* ``steps``: a flight of ``round(terrain_length / step_run)`` stairs of
  ``step_rise`` and ``step_run``, up or down (boxes: vertical risers).
* ``obstacles``: square boxes of side ``obstacle_size`` and height
  ``obstacle_height``, ``obstacle_density`` per m^2, scattered uniformly over
  the feature's length and |y| <= 2 m.
* ``course``: a ramp up at ``slope_deg`` (2 blends + 2 m), a 3 m plateau,
  stairs down to the floor (rise at most ``step_rise``, run ``step_run``), 1 m
  of floor, then 4 m of obstacles.

Limits (checked by :func:`check_terrain`, ConfigError naming the field):
the slope's rounded foot and top must keep every foot within the legs' reach,
the stance feet at their stroke's ends (:func:`max_slope_deg`: a longer stroke,
a faster walk, lowers it), a stair rise or an obstacle must not be higher than
the swing lifts the foot (``step_height``), and the terrain must fit in the
arena; the robot must start on flat floor (``terrain_run_in`` at least
:func:`min_run_in`, 1.90 m: the end feet stand 1.80 m from the chassis centre).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from comet_sim.base.config import ConfigError

__all__ = ["TERRAIN_KINDS", "ARENA_MAX_HALF_M", "Box", "Terrain", "make_terrain", "terrain_extent",
           "leg_reach", "max_slope_deg", "stroke_half", "DEFAULT_STROKE", "min_run_in", "is_shaped",
           "check_terrain", "gait_lifts", "relief_missing", "legacy_rough_heights"]

TERRAIN_KINDS = ("flat", "rough", "slope", "steps", "obstacles", "course")
ARENA_MAX_HALF_M = 200.0        # m, the largest arena (half-side)
OBSTACLE_HALF_WIDTH = 2.0       # m, obstacles are scattered over |y| <= this
PROFILE_CELL = 0.05             # m, heightfield cell of the 1-D profiles (slope, course)
COURSE_PLATEAU = 3.0            # m
COURSE_FLAT = 1.0               # m of floor between the stairs and the obstacles
COURSE_OBSTACLES = 4.0          # m of obstacles at the end of the course
_SEED_SALT = 14                 # the terrain's stream of the scenario seed


@dataclass(frozen=True)
class Box:
    """A static axis-aligned box standing on the floor: x0..x1, y0..y1, top height [m]."""
    x0: float
    x1: float
    y0: float
    y1: float
    top: float


@dataclass
class Terrain:
    """A generated terrain: an optional heightfield, boxes, and the exact height function.

    ``hfield``: None or ``(xs (ncol,), ys (nrow,), z (nrow, ncol))``: grid heights [m] on
    a regular grid over the arena (rows along y, as MuJoCo stores them); between grid
    points the surface is MuJoCo's: two triangles per cell, split along the diagonal
    from (row, col) to (row + 1, col + 1).
    ``boxes``: static boxes standing on the floor (or the field).
    """
    kind: str
    half: float
    hfield: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    boxes: tuple[Box, ...] = ()
    legacy: bool = False          # the benchmark's smooth field (kept bit-identical)
    meta: dict = field(default_factory=dict)

    def height(self, x, y) -> np.ndarray:
        """Ground height [m] at world (x, y) (arrays broadcast together)."""
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        h = np.zeros(x.shape)
        if self.hfield is not None:
            xs, ys, z = self.hfield
            fx = np.clip((x - xs[0]) / (xs[1] - xs[0]), 0, len(xs) - 1.000001)
            fy = np.clip((y - ys[0]) / (ys[1] - ys[0]), 0, len(ys) - 1.000001)
            i, j = fy.astype(int), fx.astype(int)
            a, b = fy - i, fx - j
            z00, z01, z10, z11 = z[i, j], z[i, j + 1], z[i + 1, j], z[i + 1, j + 1]
            h = np.where(b >= a, z00 + b * (z01 - z00) + a * (z11 - z01),      # MuJoCo's two triangles
                         z00 + a * (z10 - z00) + b * (z11 - z10))
        for bx in self.boxes:
            inside = (x >= bx.x0) & (x <= bx.x1) & (y >= bx.y0) & (y <= bx.y1)
            h = np.where(inside, np.maximum(h, bx.top), h)
        return h

    @property
    def start_height(self) -> float:
        """Ground height under the standing robot's centre [m] (its reset height is raised by it)."""
        return float(self.height(0.0, 0.0))

    @property
    def adaptive(self) -> bool:
        """True for the terrains the walk adapts to (everything but flat ground and the benchmark's field)."""
        return self.kind != "flat" and not self.legacy

    def ground_pose(self, x: float, y: float, yaw: float) -> tuple[float, float, float]:
        """(roll, pitch, height) [rad, rad, m] of the ground under a robot at (x, y) heading yaw:
        the least-squares plane through the heights under its six standing foot points."""
        fp = footprint()
        c, s = math.cos(yaw), math.sin(yaw)
        wx = x + c * fp[:, 0] - s * fp[:, 1]
        wy = y + s * fp[:, 0] + c * fp[:, 1]
        h = self.height(wx, wy)
        A = np.column_stack([np.ones(6), fp])
        a, b, cc = np.linalg.lstsq(A, h, rcond=None)[0]
        pitch = -math.atan(b)
        return math.atan(cc * math.cos(pitch)), pitch, float(a)

    def profile(self, x, y: float = 0.0) -> np.ndarray:
        """Heights [m] along the line y = ``y`` at the points x (the report's side view)."""
        return self.height(np.asarray(x, float), np.full(np.shape(x), float(y)))


# --------------------------------------------------------------------------- generators
def legacy_rough_heights(n: int, amplitude: float, seed: int) -> np.ndarray:
    """Smooth random heightfield in [-amplitude, amplitude], zero mean (n x n): the benchmark's field."""
    rng = np.random.default_rng(seed)
    from scipy.ndimage import gaussian_filter
    h = gaussian_filter(rng.standard_normal((n, n)), sigma=3.0, mode="wrap")
    h -= h.mean()
    return h / max(np.max(np.abs(h)), 1e-12) * amplitude


#: the window [m] (half-side, about the start) over which a fractal field's peak is set to its
#: amplitude: the default arena, whatever the walk's arena, so the field does not depend on it
FRACTAL_NORM_HALF_M = 12.0
#: the most cells per side of a fractal heightfield; an arena wider than 1200 x scale / 8 samples
#: the same surface on coarser cells
FRACTAL_MAX_CELLS = 1200
_M64 = np.uint64(0xFFFFFFFFFFFFFFFF)


def _splitmix64(x: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser on uint64 arrays (wrapping arithmetic): a well-mixed hash."""
    x = (x + np.uint64(0x9E3779B97F4A7C15)) & _M64
    x = ((x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)) & _M64
    x = ((x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)) & _M64
    return x ^ (x >> np.uint64(31))


def _lattice_normals(seed: int, octave: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Standard normal values of the lattice nodes (j, i) of one octave, a pure function of the
    seed, the octave and the node's integer coordinates (Box-Muller of two hashed uniforms)."""
    key = _splitmix64(np.array([seed & 0xFFFFFFFFFFFFFFFF], np.uint64) ^ np.uint64(_SEED_SALT * 1000003 + octave))
    I, J = np.meshgrid(i.astype(np.int64).view(np.uint64), j.astype(np.int64).view(np.uint64))
    with np.errstate(over="ignore"):
        h1 = _splitmix64(_splitmix64(I ^ key) ^ J)
        h2 = _splitmix64(h1 ^ np.uint64(0xD1B54A32D192ED03))
    u1 = ((h1 >> np.uint64(11)).astype(np.float64) + 0.5) / 2.0 ** 53     # (0, 1)
    u2 = (h2 >> np.uint64(11)).astype(np.float64) / 2.0 ** 53
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


def _fractal_raw(xs, ys, scale: float, seed: int) -> np.ndarray:
    """fBm value noise at the world points (ys x xs): 3 octaves of lattices of spacing scale / 2^o
    anchored at the world origin, each smoothed by the cubic B-spline of its 4 x 4 nearest
    nodes (local: a point's height depends on nothing but its place, the seed and the scale)."""
    from scipy.ndimage import map_coordinates
    X, Y = np.meshgrid(xs, ys)
    out = np.zeros(X.shape)
    for o in range(3):
        s = scale / 2 ** o
        i0, i1 = int(math.floor(xs[0] / s)) - 2, int(math.floor(xs[-1] / s)) + 3
        j0, j1 = int(math.floor(ys[0] / s)) - 2, int(math.floor(ys[-1] / s)) + 3
        lattice = _lattice_normals(seed, o, np.arange(i0, i1 + 1), np.arange(j0, j1 + 1))
        out += 0.5 ** o * map_coordinates(lattice, [Y / s - j0, X / s - i0], order=3, mode="nearest",
                                          prefilter=False)
    return out


def _fade(xs, run_in: float) -> np.ndarray:
    """0 before the run-in, rising smoothly to 1 over the next metre (smoothstep along x)."""
    f = np.clip((np.asarray(xs) - run_in) / 1.0, 0.0, 1.0)
    return f * f * (3 - 2 * f)


@functools.lru_cache(maxsize=16)
def _fractal_peak(scale: float, seed: int, run_in: float) -> float:
    """The faded field's largest |height| over the normalisation window (FRACTAL_NORM_HALF_M)."""
    h = FRACTAL_NORM_HALF_M
    n = int(round(2 * h / max(scale / 8.0, 2 * h / FRACTAL_MAX_CELLS))) + 1
    xs = np.linspace(-h, h, n)
    z = _fractal_raw(xs, xs, scale, seed) * _fade(xs, run_in)[None, :]
    return max(float(np.abs(z).max()), 1e-12)


def _fractal(xs, ys, scale: float, amplitude: float, seed: int, run_in: float) -> np.ndarray:
    """The fractal field on the grid (len(ys), len(xs)): flat up to the run-in, faded in over a
    metre, with peak ``amplitude`` over the normalisation window about the start and clipped
    to +-``amplitude`` beyond it (where its rare higher crests would be)."""
    z = _fractal_raw(xs, ys, scale, seed) * _fade(xs, run_in)[None, :]
    return np.clip(z / _fractal_peak(scale, seed, run_in) * amplitude, -amplitude, amplitude)


def _slope_profile(u, t: float, L: float, Lb: float) -> np.ndarray:
    """Height of a rounded ramp at distance u from its foot: inclination tan = t over [Lb, L - Lb],
    changing linearly to 0 over the blends [0, Lb] and [L - Lb, L]; flat outside [0, L]."""
    u = np.clip(np.asarray(u, float), 0.0, L)
    if Lb <= 0:
        return t * u
    a = np.minimum(u, Lb)
    h = t * a * a / (2 * Lb)                                    # concave foot
    h = h + t * np.clip(u - Lb, 0.0, L - 2 * Lb)                # straight part
    c = np.clip(u - (L - Lb), 0.0, Lb)
    return h + t * (c - c * c / (2 * Lb))                       # convex top


def _profile_field(half: float, f) -> tuple:
    """A y-constant heightfield on PROFILE_CELL cells over [-half, half] (2 rows)."""
    n = int(round(2 * half / PROFILE_CELL)) + 1
    xs = np.linspace(-half, half, n)
    ys = np.array([-half, half])
    z = np.tile(f(xs), (2, 1))
    return xs, ys, z


def _stairs(x0: float, n: int, rise: float, run: float, direction: str, half: float) -> list[Box]:
    """Boxes of a flight of n stairs starting at x0 (up: first riser at x0; down: first drop at x0)."""
    out = []
    for j in range(1, n + 1):
        if direction == "up":
            out.append(Box(x0 + (j - 1) * run, half, -half, half, j * rise))
        else:
            out.append(Box(-half, x0 + (n - j) * run, -half, half, j * rise))
    return out


def _n_steps(cfg) -> int:
    return max(1, int(round(cfg.terrain_length / cfg.step_run)))


def _course_layout(cfg) -> dict:
    t = math.tan(math.radians(cfg.slope_deg))
    Lb = cfg.slope_blend_m
    L1 = 2 * Lb + 2.0
    H = t * (L1 - Lb)
    n = max(1, int(math.ceil(H / cfg.step_rise - 1e-9)))
    x0 = cfg.terrain_run_in
    xs = x0 + L1 + COURSE_PLATEAU                  # the first drop
    xo = xs + n * cfg.step_run + COURSE_FLAT       # the obstacles
    return dict(t=t, Lb=Lb, L1=L1, H=H, n=n, rise=H / n, x0=x0, xs=xs, xo=xo, end=xo + COURSE_OBSTACLES)


def terrain_extent(cfg) -> float:
    """Where the terrain's feature ends along x [m] (run-in + its length)."""
    if cfg.terrain == "course":
        return _course_layout(cfg)["end"]
    if cfg.terrain in ("slope", "steps", "obstacles"):
        return cfg.terrain_run_in + cfg.terrain_length
    return 0.0


def n_obstacles(density: float, length: float) -> int:
    """How many boxes an obstacle field of ``density`` [1/m^2] and ``length`` [m] holds (it is
    2 x OBSTACLE_HALF_WIDTH wide)."""
    return int(round(density * length * 2 * OBSTACLE_HALF_WIDTH))


def _obstacles(rng, x0: float, length: float, cfg) -> list[Box]:
    n = n_obstacles(cfg.obstacle_density, length)
    cx = rng.uniform(x0 + cfg.obstacle_size / 2, x0 + length - cfg.obstacle_size / 2, n)
    cy = rng.uniform(-OBSTACLE_HALF_WIDTH, OBSTACLE_HALF_WIDTH, n)
    s = cfg.obstacle_size / 2
    return [Box(float(a - s), float(a + s), float(b - s), float(b + s), float(cfg.obstacle_height))
            for a, b in zip(cx, cy)]


def is_shaped(kind: str, terrain_scale: float | None) -> bool:
    """True for the terrains the walk adapts to: everything but flat ground and the benchmark's
    smooth ``rough`` field (no ``terrain_scale``), which are also the ones symmetric about
    x = 0 (never mirrored); :attr:`Terrain.adaptive` of the generated terrain, from the keys."""
    return kind != "flat" and not (kind == "rough" and terrain_scale is None)


def make_terrain(cfg) -> Terrain:
    """The terrain of a plant configuration (:class:`comet_sim.plants.config.PlantConfig`)."""
    t = _make_ahead(cfg)
    return _behind(t) if cfg.terrain_behind and t.adaptive else t


def _behind(t: Terrain) -> Terrain:
    """The terrain mirrored x -> -x (the grid is symmetric about x = 0, so its columns reverse)."""
    hf = t.hfield
    if hf is not None:
        xs, ys, z = hf
        assert np.allclose(xs, -xs[::-1]), "heightfield grid not symmetric about x = 0"
        hf = (xs, ys, z[:, ::-1].copy())
    boxes = tuple(Box(-b.x1, -b.x0, b.y0, b.y1, b.top) for b in t.boxes)
    return Terrain(t.kind, t.half, hfield=hf, boxes=boxes, legacy=t.legacy, meta=dict(t.meta, behind=True))


def _make_ahead(cfg) -> Terrain:
    """The terrain with its feature ahead of the robot (+x)."""
    half = float(cfg.terrain_half_m)
    kind = cfg.terrain
    rng = np.random.default_rng([int(cfg.seed), _SEED_SALT])
    if kind == "flat":
        return Terrain(kind, half)
    if kind == "rough":
        if cfg.terrain_scale is None:
            if cfg.terrain_amplitude <= 0:
                return Terrain(kind, half, legacy=True)
            n = 161 if half == 12.0 else int(round(2 * half / 0.15)) + 1     # the same 0.15 m cells
            a = cfg.terrain_amplitude
            u = (legacy_rough_heights(n, a, cfg.seed) + a) / (2 * a)
            z = (u - u.min()) / (u.max() - u.min()) * 2 * a - a     # MuJoCo rescales the data to [0, 1]
            xs = np.linspace(-half, half, n)
            return Terrain(kind, half, hfield=(xs, xs.copy(), z), legacy=True)
        cell = max(cfg.terrain_scale / 8.0, 2 * half / FRACTAL_MAX_CELLS)
        n = int(round(2 * half / cell)) + 1
        xs = np.linspace(-half, half, n)
        z = _fractal(xs, xs, cfg.terrain_scale, cfg.terrain_amplitude, int(cfg.seed), cfg.terrain_run_in)
        return Terrain(kind, half, hfield=(xs, xs.copy(), z),
                       meta={"scale_m": cfg.terrain_scale})
    if kind == "slope":
        t = math.tan(math.radians(cfg.slope_deg))
        L, Lb, x0 = cfg.terrain_length, cfg.slope_blend_m, cfg.terrain_run_in
        H = float(_slope_profile(L, t, L, Lb))
        f = (lambda x: _slope_profile(x - x0, t, L, Lb)) if cfg.terrain_direction == "up" else \
            (lambda x: H - _slope_profile(x - x0, t, L, Lb))
        return Terrain(kind, half, hfield=_profile_field(half, f), meta={"height_m": H})
    if kind == "steps":
        n = _n_steps(cfg)
        return Terrain(kind, half, boxes=tuple(_stairs(cfg.terrain_run_in, n, cfg.step_rise, cfg.step_run,
                                                       cfg.terrain_direction, half)),
                       meta={"height_m": n * cfg.step_rise, "steps": n})
    if kind == "obstacles":
        return Terrain(kind, half, boxes=tuple(_obstacles(rng, cfg.terrain_run_in, cfg.terrain_length, cfg)))
    if kind == "course":
        c = _course_layout(cfg)
        f = lambda x: np.where(x <= c["xs"], _slope_profile(x - c["x0"], c["t"], c["L1"], c["Lb"]), 0.0)
        boxes = [Box(c["xs"], c["xs"] + (c["n"] - j) * cfg.step_run, -half, half, j * c["rise"])
                 for j in range(1, c["n"])]
        boxes += _obstacles(rng, c["xo"], COURSE_OBSTACLES, cfg)
        return Terrain(kind, half, hfield=_profile_field(half, f), boxes=tuple(boxes),
                       meta={"height_m": c["H"], "steps": c["n"], "end_m": c["end"]})
    raise ConfigError("terrain", f"unknown value {kind!r}; allowed: {', '.join(TERRAIN_KINDS)}")


# --------------------------------------------------------------------------- limits
@functools.lru_cache(maxsize=1)
def footprint() -> np.ndarray:
    """Standing foot points (6, 2) in the chassis frame [m] (x, y)."""
    from comet_sim.gaits.geometry import leg_geometry
    from comet_sim.gaits.ik import legs_fk
    g = leg_geometry()
    return legs_fk(g.stand_q, g)[:, :2].copy()


@functools.lru_cache(maxsize=1)
def leg_reach() -> tuple[float, float]:
    """(down, up) [m]: how far every foot can move below and above its standing point (IK, 1 mm)."""
    from comet_sim.gaits.geometry import leg_geometry
    from comet_sim.gaits.ik import IKError, legs_fk, legs_ik
    g = leg_geometry()
    n = legs_fk(g.stand_q, g)

    def ok(dz):
        p = n.copy()
        p[:, 2] += dz
        try:
            legs_ik(p, g)
            return True
        except IKError:
            return False

    def edge(sign):
        lo, hi = 0.0, 1.0
        while hi - lo > 1e-3:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if ok(sign * mid) else (lo, mid)
        return lo

    return edge(-1.0), edge(1.0)


#: the default walk's stance stroke [m]: the tetrapod's duty factor 2/3 x 0.0833 m/s x the 6 s cycle
DEFAULT_STROKE = 2.0 / 3.0 * 0.0833 * 6.0
#: body-centre spacing [m] over which the feet's spread is sampled across a ramp's foot and top
_SPAN_STEP = 0.02


def stroke_half(stroke: float) -> float:
    """How far [m] a stance foot moves on each side of its neutral point: half the gait's stance
    ``stroke``, rounded up to the centimetre (a margin on the safe side; the default stroke,
    0.333 m, gives 0.17 m)."""
    return math.ceil(max(float(stroke), 0.0) * 50.0 - 1e-9) / 100.0


def _slope_span(t: float, Lb: float, L: float, half: float) -> float:
    """Largest spread [m] of the feet's heights about the best-fit line of the six feet (each at
    its stroke's ends, ``half`` m ahead of and behind its neutral point) while the robot crosses
    the rounded foot and top of a ramp of inclination t (the body centre every _SPAN_STEP m over
    every place where a foot is on a blend, and wherever a foot is on a blend's end)."""
    from comet_sim.gaits.geometry import leg_geometry
    from comet_sim.gaits.ik import legs_fk
    g = leg_geometry()
    fx = np.unique(np.round(legs_fk(g.stand_q, g)[:, 0], 6))
    fx = np.unique(np.concatenate([fx - half, fx + half]))     # the stroke ends
    X = np.vstack([np.ones_like(fx), fx]).T
    P = X @ np.linalg.pinv(X)                                    # projection on lines a + b x
    foot = np.arange(-fx.max(), Lb - fx.min() + _SPAN_STEP, _SPAN_STEP)    # a foot on the foot's blend
    ends = np.array([0.0, Lb, L - Lb, L])[:, None] - fx[None, :]          # a foot on a blend's end
    c = np.concatenate([foot, foot + (L - Lb), ends.ravel()])[:, None]     # body centre along the ramp
    h = _slope_profile(c + fx, t, L, Lb)
    r = h - h @ P.T
    return float((r.max(axis=1) - r.min(axis=1)).max())


@functools.lru_cache(maxsize=1024)
def max_slope_deg(slope_blend_m: float, step_height: float, terrain_length: float = 50.0,
                  stroke: float = DEFAULT_STROKE) -> float:
    """Steepest ramp [deg] whose rounded foot and top (blend ``slope_blend_m``) keep every foot in
    reach, with the swing's ``step_height`` on top and the stance feet at their stroke's ends
    (:func:`stroke_half` of the gait's ``stroke`` [m] about their neutral points: a longer stroke
    lowers the limit), the body following the feet's best-fit plane."""
    down, up = leg_reach()
    room = down + up - step_height
    if room <= 0:
        return 0.0
    half = stroke_half(stroke)
    Lb = min(slope_blend_m, terrain_length / 2)
    lo, hi = 0.0, 60.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if _slope_span(math.tan(math.radians(mid)), Lb, terrain_length, half) <= room:
            lo = mid
        else:
            hi = mid
    return lo


#: clearance between the standing end feet's centres and the feature [m] (foot radius 0.04 m + 0.06 m)
START_CLEAR_M = 0.10


def min_run_in() -> float:
    """The shortest flat run-in [m]: the robot must start standing on flat floor, its front (or,
    walking backward, rear) feet START_CLEAR_M short of the feature."""
    return float(np.max(np.abs(footprint()[:, 0]))) + START_CLEAR_M


def _field_range(name: str) -> tuple[float, float]:
    """The static [lo, hi] of a PlantConfig terrain field (its ``field_range`` metadata)."""
    from comet_sim.plants.config import PlantConfig
    lo, hi = PlantConfig.__dataclass_fields__[name].metadata["range"][:2]
    return float(lo), float(hi)


def _down(x: float, nd: int = 2) -> float:
    """x rounded down to nd decimals: a printed upper end that is itself accepted."""
    return math.floor(x * 10 ** nd + 1e-9) / 10 ** nd


def _up(x: float, nd: int = 2) -> float:
    """x rounded up to nd decimals: a printed lower end that is itself accepted."""
    return math.ceil(x * 10 ** nd - 1e-9) / 10 ** nd


#: the keys that set how far the terrain's feature reaches, each with the direction that shortens it
_LENGTH_KEYS = {"slope": ("terrain_length", "terrain_run_in"),
                "steps": ("terrain_length", "terrain_run_in"),
                "obstacles": ("terrain_length", "terrain_run_in"),
                "course": ("step_run", "step_rise", "slope_blend_m", "slope_deg", "terrain_run_in")}
_SHORTER_WHEN_LARGER = ("step_rise",)      # more rise per step: fewer steps
#: the checks of :func:`_check` that each key takes part in: a value of the key is accepted, the
#: other keys as given, where these pass (the other checks do not depend on it)
_INVOLVES = {"terrain_length": ("blend", "slope", "obstacle_size", "arena"),
             "slope_blend_m": ("blend", "slope", "arena"),
             "slope_deg": ("slope", "arena"),
             "step_rise": ("clearance", "arena"),
             "step_run": ("arena",),
             "obstacle_height": ("clearance",),
             "obstacle_size": ("obstacle_size",),
             "terrain_run_in": ("run_in", "arena"),
             "step_height": ("slope", "clearance")}
#: why a value is refused, by the check that refuses it
_WHY = {"blend": "the two blends do not fit in the ramp", "slope": "the ramp is beyond the legs' reach",
        "clearance": "a stair or an obstacle is higher than the swing clears",
        "obstacle_size": "an obstacle is longer than its field", "run_in": "the feature begins under the "
        "standing feet", "arena": "the terrain ends beyond the arena", "gait": "the gait cannot lift the feet "
        "that high"}
_ARENA_ROOM = ARENA_MAX_HALF_M - 5.0       # m: the feature must end this far ahead at most
_ARENA_TEXT = f"beyond the arena ({ARENA_MAX_HALF_M:g} m half-side, 5 m kept at its edge)"


def _with(cfg, **change):
    """A copy of the terrain keys of ``cfg`` with ``change`` applied (what the checks read)."""
    from types import SimpleNamespace
    return SimpleNamespace(**{**vars(cfg), **change})


def gait_lifts(gait, plain_fallback: bool = False):
    """``lifts(h)``: whether ``gait`` (a GaitConfig) takes the swing height h [m], or, with
    ``plain_fallback``, the same gait without its mirrored blocks (what a walk whose
    ``mirror_every`` was left to its default falls back to): the swing height's range and the
    gait's own check (:func:`comet_sim.gaits.gait._check_plan`: every foot in reach over the
    plan, the joint-rate bound)."""
    from comet_sim.gaits.gait import GaitConfig, _check_plan, _params
    lo, hi = GaitConfig.__dataclass_fields__["step_height"].metadata["range"][:2]
    variants = [gait.mirror_every] + ([0] if plain_fallback and gait.mirror_every else [])
    stance = {gait.mirror_every: True}             # the gait's own stance strokes are in reach

    def takes(m, h):
        if m not in stance:                        # the fallback's, checked once
            stance[m] = _check_plan(_params(gait, mirror_every=m, step_height=0.0)) is None
        return stance[m] and _check_plan(_params(gait, mirror_every=m, step_height=h),
                                         gait.max_joint_rate) is None

    return lambda h: lo < h <= hi and any(takes(m, h) for m in variants)


def _refusal(cfg, step_height: float, stroke: float, key: str, value: float, lifts=None) -> str | None:
    """The check (a :data:`_WHY` key) that refuses ``key`` = ``value`` among those it takes part in
    (the other keys as given; for step_height, also the gait: ``lifts``), or None where it is
    accepted."""
    if key == "step_height":
        if lifts is None:                          # the default gait
            from comet_sim.gaits.gait import GaitConfig
            lifts = gait_lifts(GaitConfig())
        if not lifts(value):
            return "gait"
        c, h = cfg, value
    else:
        c, h = _with(cfg, **{key: value}), step_height
    try:
        _check(c, h, stroke, None, explain=False, only=_INVOLVES[key])
    except ConfigError as e:
        return e.reason
    return None


def _accepted_range(cfg, step_height: float, stroke: float, key: str, lo: float, hi: float,
                    lifts=None) -> tuple[float, float] | None:
    """Printed ends [a, b] of the values of ``key`` in [lo, hi] that are accepted, the other keys
    as given, assuming those form one interval that holds lo or hi: lo (hi) as given where it is
    accepted, else the boundary (bisected) rounded to 3 decimals, or rounded up (down) where that
    is refused, so that both ends are accepted; None where no end is found."""
    from comet_sim.gaits.gait import _bisect
    ok = lambda v: _refusal(cfg, step_height, stroke, key, v, lifts) is None
    ok_lo, ok_hi = ok(lo), ok(hi)
    if not (ok_lo or ok_hi):
        return None
    iters = max(1, math.ceil(math.log2(max(hi - lo, 1e-5) / 1e-5)))       # to 1e-5

    def edge(good, bad, outward):
        x = _bisect(ok, good, bad, iters=iters)       # the accepted side of the boundary
        return round(x, 3) if ok(round(x, 3)) else outward(x, 3)

    a = lo if ok_lo else edge(hi, lo, _up)
    b = hi if ok_hi else edge(lo, hi, _down)
    if a > b or not (ok(a) and ok(b)):
        return None
    return a, b


def _unit(key: str) -> str:
    return "deg" if key == "slope_deg" else "m"


def _join(keys, last: str = "or") -> str:
    keys = list(keys)
    return keys[0] if len(keys) == 1 else f"{', '.join(keys[:-1])} {last} {keys[-1]}"


def _shorten(cfg, step_height: float, but: str = "") -> str:
    """How the keys bring the terrain's end in: 'make ... smaller, or step_rise larger (...)'."""
    keys = [k for k in _LENGTH_KEYS.get(cfg.terrain, ()) if k != but]
    smaller = [k for k in keys if k not in _SHORTER_WHEN_LARGER]
    larger = [k for k in keys if k in _SHORTER_WHEN_LARGER]
    out = f"make {_join(smaller)} smaller" if smaller else ""
    if larger:
        top = min(step_height, _field_range("step_rise")[1])
        out += f"{', or ' if out else 'make '}{_join(larger)} larger (at most {top:g} m)"
    return out


def _none_accepted(cfg, step_height: float, stroke: float, key: str, value: float) -> str:
    """Why no value of ``key`` is accepted, the other keys as given, seen at ``value`` (the end of
    its own range that the other keys refuse)."""
    why = _refusal(cfg, step_height, stroke, key, value)
    text = f"no {key} is accepted with the other terrain keys as given: at {value:g} {_unit(key)} " \
           f"{_WHY.get(why, 'it is refused')}"
    return text + (f"; {_shorten(cfg, step_height, but=key)}" if why == "arena" else "")


def _blend_error(cfg, step_height: float, stroke: float) -> ConfigError:
    b, half = cfg.slope_blend_m, cfg.terrain_length / 2
    head = f"{b:g} m: the two blends must fit in the ramp"
    r = _accepted_range(cfg, step_height, stroke, "slope_blend_m", 0.0, half)
    if r is None:
        return ConfigError("slope_blend_m", f"{head} (at most half of terrain_length, {half:g} m); "
                                            + _none_accepted(cfg, step_height, stroke, "slope_blend_m", half))
    note = "half of terrain_length" if r[1] == half else "the blends fit in the ramp up to half of terrain_length"
    if r[0] > 0:
        note += f"; a shorter blend leaves the {cfg.slope_deg:g} deg ramp beyond reach"
    return ConfigError("slope_blend_m", f"{head}: allowed range [{r[0]:g}, {r[1]:g}] m ({note})")


def _slope_error(cfg, step_height: float, stroke: float, smax: float) -> ConfigError:
    head = (f"{cfg.slope_deg:g} deg is beyond what the joint ranges reach over the slope's rounded foot "
            f"(blend {cfg.slope_blend_m:g} m, step height {step_height:g} m, stroke {stroke:.3g} m)")
    r = _accepted_range(cfg, step_height, stroke, "slope_deg", 0.0, _down(smax))
    if r is None:
        return ConfigError("slope_deg", f"{head}: the legs reach {_down(smax):g} deg, but "
                                        + _none_accepted(cfg, step_height, stroke, "slope_deg", _down(smax)))
    return ConfigError("slope_deg", f"{head}: allowed range [{r[0]:g}, {r[1]:g}] deg")


def _clearance_error(cfg, step_height: float, stroke: float, lifts, over: list) -> ConfigError:
    """A stair rise or obstacle above the swing: its own range where one key is too high; where
    both are, step_height's, from the higher of them to the highest swing the gait lifts
    (``lifts``) and the slope leaves in reach."""
    h = step_height
    if len(over) == 1:
        key = over[0]
        head = f"{getattr(cfg, key):g} m is higher than the swing clears (step_height {h:g} m)"
        r = _accepted_range(cfg, h, stroke, key, _field_range(key)[0], h)
        if r is None:
            return ConfigError(key, f"{head}; " + _none_accepted(cfg, h, stroke, key, h))
        return ConfigError(key, f"{head}: allowed range [{r[0]:g}, {r[1]:g}] m")
    top = max(getattr(cfg, k) for k in over)
    head = (f"{h:g} m is lower than {_join((f'{k} ({getattr(cfg, k):g} m)' for k in over), 'and')}, "
            f"which the swing must clear")
    from comet_sim.gaits.gait import GaitConfig
    h_top = GaitConfig.__dataclass_fields__["step_height"].metadata["range"][1]      # the search's top
    r = _accepted_range(cfg, h, stroke, "step_height", top, h_top, lifts)
    if r is None:
        why = _refusal(cfg, h, stroke, "step_height", top, lifts)
        return ConfigError("step_height", f"{head}, and at {top:g} m {_WHY.get(why, 'it is refused')}: make "
                                          f"{_join(over, 'and')} at most {h:g} m")
    return ConfigError("step_height", f"{head}: allowed range [{r[0]:g}, {r[1]:g}] m with the other keys "
                                      f"as given")


def _run_in_error(cfg, step_height: float, stroke: float) -> ConfigError:
    kind, lo = cfg.terrain, min_run_in()
    hi = cfg.terrain_run_in + _ARENA_ROOM - terrain_extent(cfg) if kind in _LENGTH_KEYS else \
        _field_range("terrain_run_in")[1]
    head = (f"{cfg.terrain_run_in:g} m puts the {kind} under the standing feet (the end feet stand "
            f"{lo - START_CLEAR_M:.2f} m from the chassis centre)")
    r = _accepted_range(cfg, step_height, stroke, "terrain_run_in", _up(lo), _down(max(hi, lo)))
    if r is None:
        return ConfigError("terrain_run_in", f"{head}; "
                                             + _none_accepted(cfg, step_height, stroke, "terrain_run_in", _up(lo)))
    return ConfigError("terrain_run_in", f"{head}: allowed range [{r[0]:g}, {r[1]:g}] m")


def _arena_error(cfg, step_height: float, stroke: float, room: float) -> ConfigError:
    """The error for a terrain that ends beyond ``room``: it names the first key, in the order of
    ``_LENGTH_KEYS`` (the stairs' run and rise before the ramp, the longer of the feature and its
    run-in first), that can bring the terrain within the arena, and that key's range (the other
    keys as given, both ends accepted); where no one key can, the way each key goes."""
    end = terrain_extent(cfg)
    keys = _LENGTH_KEYS[cfg.terrain]
    if cfg.terrain != "course" and cfg.terrain_run_in > cfg.terrain_length:
        keys = keys[::-1]                          # the longer of the two first
    bounds = {k: _field_range(k) for k in keys}
    if "terrain_run_in" in bounds:
        bounds["terrain_run_in"] = (_up(min_run_in()), bounds["terrain_run_in"][1])
    if "step_rise" in bounds:
        bounds["step_rise"] = (bounds["step_rise"][0], min(step_height, bounds["step_rise"][1]))
    if "slope_deg" in bounds:
        bounds["slope_deg"] = (0.0, float(cfg.slope_deg))

    def reach(key, value):
        return terrain_extent(_with(cfg, **{key: value}))

    for key in keys:
        lo, hi = bounds[key]
        larger = key in _SHORTER_WHEN_LARGER
        best = hi if larger else lo
        if lo > hi or reach(key, best) > room:
            continue
        a, b = best, getattr(cfg, key)               # a fits, b does not: bisect the boundary
        for _ in range(60):
            mid = 0.5 * (a + b)
            a, b = (mid, b) if reach(key, mid) <= room else (a, mid)
        r = _accepted_range(cfg, step_height, stroke, key, *((_up(a, 3), hi) if larger else (lo, _down(a, 3))))
        if r is None:
            continue
        unit = _unit(key)
        return ConfigError(key, f"{getattr(cfg, key):g} {unit}: the terrain ends {end:.4g} m ahead, {_ARENA_TEXT}: "
                                f"allowed range [{r[0]:g}, {r[1]:g}] {unit} with the other terrain keys as given")
    k0 = _LENGTH_KEYS[cfg.terrain][0]
    return ConfigError(k0, f"{getattr(cfg, k0):g} {_unit(k0)}: the terrain ends {end:.4g} m ahead, {_ARENA_TEXT}, "
                           f"and no one key brings it within {room:g} m with the others as given: "
                           f"{_shorten(cfg, step_height)}")


def check_terrain(cfg, step_height: float, stroke: float = DEFAULT_STROKE, lifts=None) -> None:
    """ConfigError (naming the field and its allowed range) for a terrain the robot cannot take
    (``cfg``: a PlantConfig; ``step_height``: the gait's swing height [m]; ``stroke``: its stance
    stroke [m], which bounds the slope (:func:`max_slope_deg`); ``lifts(h)``: whether the walk's
    gait takes the swing height h, which bounds a step_height range (:func:`gait_lifts`; default:
    the default gait's)). Every printed range is one whose ends are accepted, the other keys
    as given."""
    _check(cfg, float(step_height), float(stroke), lifts, explain=True)


def _check(cfg, step_height: float, stroke: float, lifts, explain: bool, only=None) -> None:
    """The checks of :func:`check_terrain`, in order. ``explain`` False: a bare ConfigError (the
    field, and the check's name as its reason) and no range is worked out; ``only``: the names
    of the checks to run (:data:`_INVOLVES`), all by default."""
    run = (lambda name: True) if only is None else (lambda name: name in only)

    def refuse(key, check, error):
        raise error() if explain else ConfigError(key, check)

    kind = cfg.terrain
    if kind not in TERRAIN_KINDS:
        raise ConfigError("terrain", f"unknown value {kind!r}; allowed: {', '.join(TERRAIN_KINDS)}")
    if kind in ("slope", "course"):
        if run("blend") and kind == "slope" and 2 * cfg.slope_blend_m > cfg.terrain_length:
            refuse("slope_blend_m", "blend", lambda: _blend_error(cfg, step_height, stroke))
        if run("slope"):
            length = cfg.terrain_length if kind == "slope" else 2 * cfg.slope_blend_m + 2.0
            smax = max_slope_deg(cfg.slope_blend_m, step_height, length, stroke)
            if cfg.slope_deg > smax + 1e-9:
                refuse("slope_deg", "slope", lambda: _slope_error(cfg, step_height, stroke, smax))
    if run("clearance"):
        over = [key for key, kinds in (("step_rise", ("steps", "course")), ("obstacle_height", ("obstacles", "course")))
                if kind in kinds and getattr(cfg, key) > step_height]
        if over:
            refuse(over[0], "clearance", lambda: _clearance_error(cfg, step_height, stroke, lifts, over))
    if run("obstacle_size") and kind in ("obstacles", "course"):
        room = cfg.terrain_length if kind == "obstacles" else COURSE_OBSTACLES
        if cfg.obstacle_size > room:
            what = "terrain_length" if kind == "obstacles" else "the course's obstacle field"
            refuse("obstacle_size", "obstacle_size", lambda: ConfigError(
                "obstacle_size", f"{cfg.obstacle_size:g} m is longer than the field it is scattered over "
                                 f"({what}, {room:g} m): allowed range [{_field_range('obstacle_size')[0]:g}, "
                                 f"{room:g}] m"))
    if run("run_in") and is_shaped(kind, cfg.terrain_scale) and cfg.terrain_run_in < min_run_in() - 1e-9:
        refuse("terrain_run_in", "run_in", lambda: _run_in_error(cfg, step_height, stroke))
    if run("arena") and terrain_extent(cfg) > _ARENA_ROOM:
        refuse(_LENGTH_KEYS[kind][0], "arena", lambda: _arena_error(cfg, step_height, stroke, _ARENA_ROOM))


def relief_missing(cfg) -> str:
    """Why the terrain of ``cfg`` (a PlantConfig) has no relief for a height map to show, or ''
    where it has some: decided from the terrain that is built (a box standing above the floor, or
    a heightfield that is not level), except for the rough fields, which are rescaled to a peak of
    ``terrain_amplitude`` (so level exactly where it is 0) and would take up to a second to build."""
    kind = cfg.terrain
    if kind == "rough":
        return "" if cfg.terrain_amplitude > 0 else "terrain_amplitude is 0"
    if kind in TERRAIN_KINDS:
        t = _make_ahead(cfg)
        if any(b.top > 0 for b in t.boxes) or (t.hfield is not None and float(np.ptp(t.hfield[2])) > 0):
            return ""
    return {"flat": "terrain is flat", "slope": "slope_deg is 0",
            "obstacles": "obstacle_density gives no obstacle",
            "course": "slope_deg is 0 and obstacle_density gives no obstacle"}.get(kind, f"the {kind} has no relief")
