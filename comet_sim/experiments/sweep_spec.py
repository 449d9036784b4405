"""The sweep definition: kinds, the TOML spec and its parser, the scenarios it expands to.

:func:`parse_spec` / :func:`load_spec` check a sweep definition (the format is in
:mod:`comet_sim.experiments.sweep`) and :func:`expand` turns it into scenario dicts; each
kind's config is built and validated by its experiment
(:data:`comet_sim.experiments.protocol.EXPERIMENTS`), and :func:`run_id` names a scenario.
"""
from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from comet_sim.base.config import ConfigError, load_toml, loads_toml, tree_to_flat

KINDS = ("walk", "gyro")
TOP_KEYS = ("kind", "controllers", "seeds", "base", "grid", "random")
#: Most runs in one sweep (the product of the grid's list lengths times the random draws);
#: a larger sweep is refused before any scenario is built.
MAX_RUNS = 10_000


# ----------------------------------------------------------------------------- configs

def _experiment(kind: str):
    """The :class:`comet_sim.experiments.protocol.Experiment` of a sweep kind (ConfigError if not one)."""
    from comet_sim.experiments.protocol import experiment
    return experiment(kind, KINDS)


def config_class(kind: str):
    """The scenario dataclass of a sweep kind."""
    return _experiment(kind).config_type


def result_columns(kind: str) -> dict[str, str]:
    """Each scenario key of a sweep kind that has a unit, mapped to its results.csv column, which
    names the unit (``payload`` -> ``payload_kg``; the unit from the field's help text,
    :func:`comet_sim.base.config.field_units`). Keys without a unit keep their name."""
    from comet_sim.base.config import field_units
    from comet_sim.experiments.sweep_results import unit_column
    cols = {k: unit_column(k, u) for k, u in field_units(config_class(kind)).items()}
    return {k: c for k, c in cols.items() if c is not None}


def scenario_keys(kind: str) -> list[str]:
    return [f.name for f in dataclasses.fields(config_class(kind)) if f.init]


def build_config(kind: str, scenario: Mapping[str, Any]):
    """Validated config (WalkConfig, GyroConfig) of one scenario dict (ConfigError if invalid).

    Also refused: a duration shorter than one control period (walk) or step
    (gyro), a negative seed - as ``comet-sim walk`` and ``gyro`` refuse them
    (:meth:`comet_sim.experiments.protocol.Experiment.config`).
    """
    return _experiment(kind).config(scenario)


def _normalise(kind: str, scenario: Mapping[str, Any]) -> dict:
    """The scenario's keys with the config's coerced values (100 -> 100.0 for a float key)."""
    from comet_sim.base.config import to_dict
    cfg = build_config(kind, scenario)
    full = to_dict(cfg)
    return {k: full[k] for k in scenario}


def run_id(kind: str, scenario: Mapping[str, Any]) -> str:
    """Stable id of a (normalised) scenario: sha1 of its canonical JSON, 16 hex digits."""
    text = json.dumps({"kind": kind, "scenario": scenario}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha1(text.encode()).hexdigest()[:16]


# ----------------------------------------------------------------------------- the spec

@dataclass
class SweepSpec:
    """A parsed sweep: fixed keys, grid lists, random ranges, controllers and seeds."""
    kind: str = "walk"
    base: dict = field(default_factory=dict)
    grid: dict = field(default_factory=dict)          # key -> list of values
    random: dict = field(default_factory=dict)        # key -> (lo, hi)
    n_random: int = 0
    random_seed: int = 0

    def swept_keys(self) -> list[str]:
        return list(self.grid) + [k for k in self.random if k not in self.grid]


def parse_value(text: str):
    """One ``--param`` value: a TOML scalar (1, 2.5, true, "x") or else the bare string."""
    text = text.strip()
    try:
        return loads_toml(f"v = {text}")["v"]
    except ConfigError:
        return text


def parse_param(text: str) -> tuple[str, list]:
    """``key=v1,v2,...`` -> (key, [v1, v2, ...])."""
    if "=" not in text:
        raise ConfigError("param", f"{text!r}: expected key=v1,v2,...")
    key, _, vals = text.partition("=")
    key = key.strip().replace("-", "_")
    if not key:
        raise ConfigError("param", f"{text!r}: missing key before '='")
    if not vals.strip():
        raise ConfigError(f"param {key}", "empty sweep: no values given")
    parts = vals.split(",")
    if any(not v.strip() for v in parts):
        raise ConfigError(f"param {key}", f"{vals!r}: an empty value between commas; give key=v1,v2,...")
    return key, [parse_value(v) for v in parts]


def _check_key(kind: str, key: str, where: str, allowed: Sequence[str]) -> None:
    if key not in allowed:
        raise ConfigError(f"{where}.{key}" if where else key,
                          f"unknown parameter for kind {kind!r}; allowed keys: {', '.join(sorted(allowed))}")


def _check_scalar(kind: str, key: str, value, where: str) -> None:
    """A swept or fixed scalar checked against its own field's type, choices and range
    (:func:`~comet_sim.base.config.check_value`), so a value no run could take is refused with
    the spec; the combinations (a speed a cycle time cannot reach, say) are checked by
    :func:`expand` when the sweep runs."""
    from comet_sim.base.config import check_value
    if isinstance(value, (bool, int, float, str)):
        check_value(config_class(kind), key, value, where)
        if key in ("controller", "lookahead") and kind == "walk":   # names and levels: the registry's checks
            from comet_sim.controllers.registry import resolve_controller
            try:
                resolve_controller(value) if key == "controller" else resolve_controller("rafc", value)
            except ConfigError as e:
                raise ConfigError(where, e.reason) from None


def _as_list(name: str, v) -> list:
    if not isinstance(v, list):
        raise ConfigError(name, f"expected a list of values, got {v!r}")
    if not v:
        raise ConfigError(name, "empty sweep: the list of values is empty")
    return v


#: The range of numpy's int64 draws (``Generator.integers``).
_INT64 = (-(2 ** 63), 2 ** 63 - 1)


def _random_bounds(kind: str, key: str, lo, hi, is_int: bool) -> tuple:
    """A ``[random]`` range checked against the key's own allowed range (its ``range`` / ``choices``
    metadata in the config dataclass of ``kind``); returns (lo, hi) as drawn (ints for an int key).

    Each bound must lie in the key's range (so every draw does), an int key's bounds must be
    integers within int64, and a float range's width must be finite (numpy's uniform)."""
    from comet_sim.base.config import check_range, describe_range
    name = f"random.{key}"
    meta = {f.name: f for f in dataclasses.fields(config_class(kind))}[key].metadata
    if meta.get("choices"):
        raise ConfigError(name, f"takes one of {', '.join(map(str, meta['choices']))}; draw none at random: "
                                f"list the values in [grid]")
    rlo, rhi, lo_open, hi_open = meta.get("range") or (None, None, False, False)
    if not is_int:
        for x in (lo, hi):
            check_range(name, x, rlo, rhi, lo_open=lo_open, hi_open=hi_open)
        if not math.isfinite(float(hi) - float(lo)):
            raise ConfigError(name, f"[{lo!r}, {hi!r}] is too wide to draw from (hi - lo overflows)")
        return lo, hi
    # an int key: integer bounds, compared exactly (floats lose digits near 2**63)
    ilo = _INT64[0] if rlo is None else max(_INT64[0], math.floor(rlo) + 1 if lo_open and rlo == math.floor(rlo)
                                            else math.ceil(rlo))
    ihi = _INT64[1] if rhi is None else min(_INT64[1], math.ceil(rhi) - 1 if hi_open and rhi == math.ceil(rhi)
                                            else math.floor(rhi))
    allowed = describe_range(rlo, rhi, lo_open, hi_open) if (rlo, rhi) != (None, None) else "any integer"
    if rlo is None or rhi is None:
        allowed += f" and within int64 [{_INT64[0]}, {_INT64[1]}]"
    out = []
    for x in (lo, hi):
        if isinstance(x, float) and not x.is_integer():
            raise ConfigError(name, f"{x!r}: an integer key is drawn between integer bounds; allowed range {allowed}")
        xi = int(x)
        if not ilo <= xi <= ihi:
            raise ConfigError(name, f"{x!r} is outside the allowed range {allowed}")
        out.append(xi)
    return out[0], out[1]


def _flat_table(kind: str, where: str, table, origin: dict | None = None) -> dict:
    """A spec table (``[base]``, ``[grid]``, ``[random]``) with the scenario's own tables
    (``[base.gait] speed = 0.05``, as in a walk's TOML) read as their flat keys (``speed``),
    :func:`~comet_sim.base.config.tree_to_flat`; a key unknown in its table, or given twice,
    names its place (``base.gait.sped``); ``origin``, if given, maps each flat key to its place
    (``grid.gait.speed``)."""
    if not isinstance(table, Mapping):
        raise ConfigError(where, f"expected a table, got {table!r}")
    places: dict = {}
    try:
        flat = tree_to_flat(config_class(kind), table, places)
        if origin is not None:
            origin.update({k: f"{where}.{v}" for k, v in places.items()})
        return flat
    except ConfigError as e:
        raise ConfigError(f"{where}.{e.field}", e.reason) from None


def parse_spec(doc: Mapping[str, Any] | None, params: Iterable[str] = (), kind: str | None = None) -> SweepSpec:
    """A :class:`SweepSpec` from a TOML document plus ``--param`` overrides: its keys, and each
    value against its own field's type and range (ConfigError naming its place, e.g.
    ``grid.payload``); whether the values go together is checked scenario by scenario when the
    sweep runs (:func:`expand`)."""
    doc = dict(doc or {})
    for k in doc:
        if k not in TOP_KEYS:
            raise ConfigError(k, f"unknown sweep key; allowed: {', '.join(TOP_KEYS)}")
    kind = kind or doc.get("kind", "walk")
    if kind not in KINDS:
        raise ConfigError("kind", f"unknown value {kind!r}; allowed: {', '.join(KINDS)}")
    allowed = scenario_keys(kind)
    spec = SweepSpec(kind=kind)
    bwhere: dict = {}
    base = _flat_table(kind, "base", doc.get("base", {}), bwhere)
    for k, v in base.items():
        _check_key(kind, k, "base", allowed)
        _check_scalar(kind, k, v, bwhere.get(k, f"base.{k}"))
    spec.base = dict(base)
    where: dict = {}
    grid = _flat_table(kind, "grid", doc.get("grid", {}), where)
    for k, v in grid.items():
        _check_key(kind, k, "grid", allowed)
        spec.grid[k] = _as_list(where.get(k, f"grid.{k}"), v)
        for x in spec.grid[k]:
            _check_scalar(kind, k, x, where.get(k, f"grid.{k}"))
    for top, key in (("controllers", "controller"), ("seeds", "seed")):
        if top in doc:
            if key in spec.grid:
                raise ConfigError(top, f"given both as {top!r} and as grid.{key}")
            spec.grid = {key: _as_list(top, doc[top]), **spec.grid}
            for x in spec.grid[key]:
                _check_scalar(kind, key, x, top)
    rnd = _flat_table(kind, "random", doc.get("random", {}), where)
    if rnd:
        n = rnd.get("n")
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ConfigError("random.n", f"expected the number of draws (an integer >= 0), got {n!r}")
        if n == 0:
            raise ConfigError("random.n", "empty sweep: 0 random draws")
        seed = rnd.get("seed", 0)
        if isinstance(seed, list):
            raise ConfigError("random.seed", f"is the seed of the draws (an integer >= 0), got {seed!r}; sweep "
                                             "the scenarios' seed with seeds = [...] or [grid] seed = [...]")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ConfigError("random.seed", f"expected an integer >= 0, got {seed!r}")
        spec.n_random, spec.random_seed = n, seed
        hints = typing.get_type_hints(config_class(kind))
        for k, v in rnd.items():
            if k in ("n", "seed"):
                continue
            _check_key(kind, k, "random", allowed)
            if k in spec.grid:
                raise ConfigError(where.get(k, f"random.{k}"), "also swept in [grid]")
            ok = (isinstance(v, list) and len(v) == 2 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
                and v[0] <= v[1])
            if not ok:
                raise ConfigError(where.get(k, f"random.{k}"), f"expected a range [lo, hi] with lo <= hi, got {v!r}")
            tp = hints.get(k)
            inner = [a for a in typing.get_args(tp) if a is not type(None)]
            tp = inner[0] if len(inner) == 1 else tp          # float | None (a derived default): a float
            if tp not in (float, int):
                raise ConfigError(where.get(k, f"random.{k}"), "random draws need a numeric key")
            lo, hi = _random_bounds(kind, k, v[0], v[1], tp is int)
            spec.random[k] = (lo, hi, tp is int)
        if not spec.random:
            raise ConfigError("random", "no key to draw: give key = [lo, hi]")
    for p in params:
        k, vals = parse_param(p)
        _check_key(kind, k, "param", allowed)
        for x in vals:
            _check_scalar(kind, k, x, f"param.{k}")
        spec.random.pop(k, None)
        spec.base.pop(k, None)
        spec.grid[k] = vals
    if not spec.grid and not spec.random:
        raise ConfigError("sweep", "empty sweep: no [grid], [random], controllers, seeds or --param given")
    if spec.n_random and not spec.random:
        spec.n_random = 0
    if spec.n_random > MAX_RUNS:
        raise ConfigError("random.n", f"{spec.n_random} random draws; allowed at most {MAX_RUNS}")
    size = math.prod(len(v) for v in spec.grid.values()) * max(spec.n_random, 1)
    if size > MAX_RUNS:
        sizes = " x ".join(f"{len(v)} {k}" for k, v in spec.grid.items())
        raise ConfigError("sweep", f"{size} runs ({sizes}{f' x {spec.n_random} draws' if spec.n_random else ''}); "
                                   f"allowed at most {MAX_RUNS} per sweep")
    return spec


def load_spec(path: str | Path | None, params: Iterable[str] = (), kind: str | None = None) -> SweepSpec:
    """Parse a sweep TOML file (or none: ``--param`` only) into a :class:`SweepSpec`."""
    doc = load_toml(path, field="spec") if path is not None else {}
    return parse_spec(doc, params, kind)


def random_draws(spec: SweepSpec) -> list[dict]:
    """The spec's random draws: n dicts, keys in spec order, from ``default_rng(random_seed)``."""
    import numpy as np
    if not spec.random:
        return [{}]
    rng = np.random.default_rng(spec.random_seed)
    out = []
    for _ in range(spec.n_random):
        d = {}
        for k, (lo, hi, is_int) in spec.random.items():
            # endpoint=True: the same draws as integers(lo, hi + 1), also for hi = 2**63 - 1
            d[k] = int(rng.integers(int(lo), int(hi), endpoint=True)) if is_int else float(rng.uniform(lo, hi))
        out.append(d)
    return out


def expand(spec: SweepSpec) -> list[dict]:
    """Every scenario dict of the sweep, normalised and validated (duplicates dropped)."""
    keys = list(spec.grid)
    draws = random_draws(spec)
    seen, out = set(), []
    for combo in itertools.product(*(spec.grid[k] for k in keys)):
        for draw in draws:
            sc = {**spec.base, **dict(zip(keys, combo)), **draw}
            try:
                sc = _normalise(spec.kind, sc)
            except ConfigError as e:
                swept = ", ".join(f"{k}={v!r}" for k, v in list(zip(keys, combo)) + list(draw.items()))
                raise ConfigError(e.field, f"{str(e).split(': ', 1)[-1]} (in the run {swept})") from None
            rid = run_id(spec.kind, sc)
            if rid not in seen:
                seen.add(rid)
                out.append(sc)
    if not out:
        raise ConfigError("sweep", "empty sweep: no runs")
    return out
