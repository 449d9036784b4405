"""Robustness sweeps over walking or gyroscope scenarios, run on Dask distributed.

Sweep definition (TOML)
-----------------------
::

    kind = "walk"                      # or "gyro" (default walk)
    controllers = ["rafc", "pid"]      # optional: the controller key, swept
    seeds = [0, 1, 2]                  # optional: the seed key, swept

    [base]                             # fixed scenario keys of every run
    duration = 20.0

    [grid]                             # full factorial: every combination
    payload = [0.0, 200.0]
    supply_pressure = [10.0, 14.0]

    [random]                           # n joint draws from numpy default_rng(seed)
    n = 8
    seed = 0
    friction = [0.4, 1.2]              # uniform on [lo, hi] (integers for int keys)
    delay_scale = [0.5, 2.0]

The runs are the product controllers x seeds x grid x random draws, each a
*scenario dict* (base keys overlaid by the swept values). Every key is checked
against :class:`comet_sim.sim.scenario.WalkConfig` (``kind = "walk"``) or
:class:`comet_sim.sim.gyro.GyroConfig` (``kind = "gyro"``) and every scenario is
built and validated before anything runs; ``--param key=v1,v2`` on the command
line adds or replaces a grid key (``controller=`` / ``seed=`` replace the lists).
Problems raise :class:`~comet_sim.base.config.ConfigError` (exit 2, nothing written),
a sweep of more than :data:`MAX_RUNS` (10 000) runs included, at once and with its size.

Execution
---------
:func:`run_scenario` is a pure function of ``(kind, scenario)``: it builds the
config, runs it, computes the metrics and returns one flat row (nested metrics
dotted, ``wall.*`` columns for the wall-clock values, ``status`` = ok / fell /
diverged / error, ``error`` = the exception text). Runs are submitted to a Dask
client (an embedded ``LocalCluster`` with one single-threaded worker process
per core by default, or ``--scheduler tcp://HOST:PORT``), and each row is
appended to ``DIR/results.csv`` and flushed as its future completes. The run id
is a hash of the normalised scenario dict, so ``--resume`` skips the ids already
in the file (error rows included: a run is never run twice) and an interrupted
sweep loses at most the runs in flight. ``DIR/summary.html`` plots the metrics
against each swept key, one line per controller.
"""
from __future__ import annotations

import csv
import dataclasses
import errno
import hashlib
import io
import itertools
import json
import math
import os
import stat
import sys
import time
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

from comet_sim.base.config import ConfigError, load_toml, loads_toml
from comet_sim.output.outdir import OutputError, check_links, claim_out_dir, io_error, write_text_atomic
from comet_sim.base.progress import Progress

KINDS = ("walk", "gyro")
RESULTS = "results.csv"
SUMMARY = "summary.html"
SPEC_JSON = "sweep.json"
TOP_KEYS = ("kind", "controllers", "seeds", "base", "grid", "random")
#: Columns every row has, first.
HEAD_COLUMNS = ("run_id", "status", "error", "kind")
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
    values = [parse_value(v) for v in vals.split(",") if v.strip()]
    if not values:
        raise ConfigError(f"param {key}", "empty sweep: no values given")
    return key, values


def _check_key(kind: str, key: str, where: str, allowed: Sequence[str]) -> None:
    if key not in allowed:
        raise ConfigError(f"{where}.{key}" if where else key,
                          f"unknown parameter for kind {kind!r}; allowed keys: {', '.join(sorted(allowed))}")


def _as_list(name: str, v) -> list:
    if not isinstance(v, list):
        raise ConfigError(name, f"expected a list of values, got {v!r}")
    if not v:
        raise ConfigError(name, "empty sweep: the list of values is empty")
    return v


def parse_spec(doc: Mapping[str, Any] | None, params: Iterable[str] = (), kind: str | None = None) -> SweepSpec:
    """A :class:`SweepSpec` from a TOML document plus ``--param`` overrides (validated keys)."""
    doc = dict(doc or {})
    for k in doc:
        if k not in TOP_KEYS:
            raise ConfigError(k, f"unknown sweep key; allowed: {', '.join(TOP_KEYS)}")
    kind = kind or doc.get("kind", "walk")
    if kind not in KINDS:
        raise ConfigError("kind", f"unknown value {kind!r}; allowed: {', '.join(KINDS)}")
    allowed = scenario_keys(kind)
    spec = SweepSpec(kind=kind)
    base = doc.get("base", {})
    if not isinstance(base, Mapping):
        raise ConfigError("base", f"expected a table, got {base!r}")
    for k in base:
        _check_key(kind, k, "base", allowed)
    spec.base = dict(base)
    grid = doc.get("grid", {})
    if not isinstance(grid, Mapping):
        raise ConfigError("grid", f"expected a table, got {grid!r}")
    for k, v in grid.items():
        _check_key(kind, k, "grid", allowed)
        spec.grid[k] = _as_list(f"grid.{k}", v)
    for top, key in (("controllers", "controller"), ("seeds", "seed")):
        if top in doc:
            if key in spec.grid:
                raise ConfigError(top, f"given both as {top!r} and as grid.{key}")
            spec.grid = {key: _as_list(top, doc[top]), **spec.grid}
    rnd = doc.get("random", {})
    if not isinstance(rnd, Mapping):
        raise ConfigError("random", f"expected a table, got {rnd!r}")
    if rnd:
        n = rnd.get("n")
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ConfigError("random.n", f"expected the number of draws (an integer >= 0), got {n!r}")
        if n == 0:
            raise ConfigError("random.n", "empty sweep: 0 random draws")
        seed = rnd.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ConfigError("random.seed", f"expected an integer >= 0, got {seed!r}")
        spec.n_random, spec.random_seed = n, seed
        hints = typing.get_type_hints(config_class(kind))
        for k, v in rnd.items():
            if k in ("n", "seed"):
                continue
            _check_key(kind, k, "random", allowed)
            if k in spec.grid:
                raise ConfigError(f"random.{k}", "also swept in [grid]")
            ok = (isinstance(v, list) and len(v) == 2 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
                and v[0] <= v[1])
            if not ok:
                raise ConfigError(f"random.{k}", f"expected a range [lo, hi] with lo <= hi, got {v!r}")
            if hints.get(k) not in (float, int):
                raise ConfigError(f"random.{k}", "random draws need a numeric key")
            spec.random[k] = (v[0], v[1], hints[k] is int)
        if not spec.random:
            raise ConfigError("random", "no key to draw: give key = [lo, hi]")
    for p in params:
        k, vals = parse_param(p)
        _check_key(kind, k, "param", allowed)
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
    doc = load_toml(path) if path else {}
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
            d[k] = int(rng.integers(int(lo), int(hi) + 1)) if is_int else float(rng.uniform(lo, hi))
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


# ----------------------------------------------------------------------------- one run

def _cell(v):
    """A metric value as stored: scalars as they are, lists (and odd objects) as JSON text."""
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    if hasattr(v, "item") and getattr(v, "ndim", 1) == 0:     # numpy scalar
        return v.item()
    return json.dumps(v, sort_keys=True, default=str)


def flatten(d: Mapping[str, Any], prefix: str = "") -> dict:
    """Nested dict -> one level with dotted keys; lists become JSON text."""
    out = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, name + "."))
        else:
            out[name] = _cell(v)
    return out


def metrics_row(kind: str, metrics: Mapping[str, Any]) -> dict:
    """Flat metric columns of a run: the scenario echo dropped, ``wall`` under ``wall.*``."""
    m = {k: v for k, v in metrics.items() if k not in ("scenario", "wall")}
    row = flatten(m)
    row.update(flatten(metrics.get("wall") or {}, "wall."))
    return row


def _one_line(e: BaseException) -> str:
    text = f"{type(e).__name__}: {e}"
    return " ".join(text.split())[:500]


def run_scenario(kind: str, scenario: Mapping[str, Any]) -> dict:
    """Run one scenario and return its row (never raises: a failure is a ``status=error`` row).

    A pure function of its arguments (apart from the ``wall.*`` columns); this
    is the task each Dask worker runs.
    """
    scenario = dict(scenario)
    row: dict = {"run_id": run_id(kind, scenario), "status": "error", "error": None, "kind": kind,
                 **{k: _cell(v) for k, v in scenario.items()}}
    try:
        exp = _experiment(kind)
        cfg = exp.config(scenario)
        t0 = time.perf_counter()
        metrics = exp.metrics(exp.simulate(cfg))
        metrics.setdefault("wall", {"simulate_s": time.perf_counter() - t0})   # walks time themselves
        row.update(metrics_row(kind, metrics))
        row["status"] = exp.status(metrics).value
        row["error"] = None
    except Exception as e:  # noqa: BLE001 - recorded in the row
        row["status"], row["error"] = "error", _one_line(e)
    return row


def run_scenarios_batched(kind: str, scenarios: Sequence[Mapping[str, Any]], threads: int = 1) -> list[dict]:
    """Rows of ``scenarios`` (walk) run in lock step as one batch
    (:func:`comet_sim.sim.batch.run_walk_batch`, ``threads`` native threads); the same rows as
    :func:`run_scenario` gives each (apart from the ``wall.*`` columns). A scenario whose config
    is refused gets its error row; if the batch itself raises, each scenario runs alone."""
    if kind != "walk" or len(scenarios) == 1:
        return [run_scenario(kind, sc) for sc in scenarios]
    rows: list = [None] * len(scenarios)
    cfgs, where = [], []
    for i, sc in enumerate(scenarios):
        try:
            cfgs.append(build_config(kind, dict(sc)))
            where.append(i)
        except Exception:  # noqa: BLE001 - run_scenario writes its error row
            rows[i] = run_scenario(kind, sc)
    if cfgs:
        try:
            from comet_sim.sim.batch import run_walk_batch
            from comet_sim.sim.metrics import compute_metrics
            results = run_walk_batch(cfgs, threads=max(1, min(threads, len(cfgs))))
            for i, res in zip(where, results):
                sc = dict(scenarios[i])
                row: dict = {"run_id": run_id(kind, sc), "status": "error", "error": None, "kind": kind,
                             **{k: _cell(v) for k, v in sc.items()}}
                metrics = compute_metrics(res)
                row.update(metrics_row(kind, metrics))
                row["status"], row["error"] = metrics["status"], None
                rows[i] = row
        except Exception:  # noqa: BLE001 - fall back to one at a time, each with its own error row
            for i in where:
                rows[i] = run_scenario(kind, scenarios[i])
    return rows


# ----------------------------------------------------------------------------- results file

def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def parse_cell(s: str):
    """Inverse of the CSV formatting: '' -> None, True/False, ints, floats, else the text."""
    if s == "":
        return None
    if s == "True":
        return True
    if s == "False":
        return False
    try:
        return int(s)
    except ValueError:
        pass
    try:
        return float(s)
    except ValueError:
        return s


def _repair_tail(path: Path) -> None:
    """Drop a partial last line (a run killed mid-write)."""
    with open(path, "rb+") as fh:
        data = fh.read()
        if data and not data.endswith(b"\n"):
            cut = data.rfind(b"\n") + 1
            fh.truncate(cut)


def read_results(path: str | Path, parse: bool = True) -> list[dict]:
    """Rows of a results.csv (values parsed with :func:`parse_cell` unless ``parse`` is false)."""
    p = Path(path)
    if not p.is_file():
        return []
    with open(p, newline="", encoding="utf-8") as fh:
        text = fh.read()
    if text and not text.endswith("\n"):
        text = text[:text.rfind("\n") + 1]
    rows = list(csv.DictReader(io.StringIO(text)))
    if parse:
        rows = [{k: parse_cell(v or "") for k, v in r.items()} for r in rows]
    return rows


def _open_nofollow(path: Path, append: bool):
    """Open results.csv for writing without following a symbolic link (ELOOP -> ConfigError)."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC | (os.O_APPEND if append else os.O_TRUNC)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        st = None
    except OSError as e:
        raise io_error(e, path) from None
    if st is not None and not (stat.S_ISREG(st.st_mode) or stat.S_ISLNK(st.st_mode) or stat.S_ISDIR(st.st_mode)):
        # a FIFO would block the open forever, a device would take the rows
        raise ConfigError("out", f"{path} is not a regular file; the sweep writes a file of that name")
    try:
        fd = os.open(path, flags, 0o666)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise ConfigError("out", f"{path} is a symbolic link; refusing to write through it") from None
        if e.errno == errno.EISDIR:
            raise ConfigError("out", f"{path} is a directory; the sweep writes a file of that name") from None
        raise io_error(e, path) from None
    return open(fd, "a" if append else "w", newline="", encoding="utf-8")


def check_results(path: str | Path) -> tuple[list[str], int, set[str]]:
    """Header, row count and run ids of an existing results.csv, validated for ``--resume``.

    A file that was not written by ``comet-sim sweep`` (not a regular file, not
    UTF-8, a header without the head columns, a row with too many or too few
    cells, an empty run id) is a ConfigError (exit 2), found before anything runs.
    A partial last line (a killed sweep) is allowed: it is dropped on resume.
    """
    p = Path(path)
    bad = lambda why: ConfigError("resume", f"{p} is not a results.csv written by comet-sim sweep ({why})")
    if p.is_symlink():
        raise ConfigError("resume", f"{p} is a symbolic link; refusing to write through it")
    if not p.is_file():
        raise bad("not a regular file")
    try:
        with open(p, "rb") as fh:
            data = fh.read()
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise bad(f"not UTF-8 text at byte {e.start}") from None
    except OSError as e:
        raise ConfigError("resume", f"cannot read {p}: {e.strerror}") from None
    if text and not text.endswith("\n"):
        text = text[:text.rfind("\n") + 1]
    if not text:
        return [], 0, set()
    try:
        rd = csv.reader(io.StringIO(text))
        header = next(rd)
        rows = list(rd)
    except csv.Error as e:
        raise bad(" ".join(str(e).split())) from None
    if tuple(header[:len(HEAD_COLUMNS)]) != HEAD_COLUMNS or len(set(header)) != len(header):
        raise bad(f"header must start with {','.join(HEAD_COLUMNS)} and name each column once")
    ids = set()
    for i, r in enumerate(rows, start=2):
        if len(r) != len(header):
            raise bad(f"line {i} has {len(r)} cells, the header {len(header)}")
        if len(r[0]) != 16 or any(c not in "0123456789abcdef" for c in r[0]):
            raise bad(f"line {i}: run_id {r[0][:40]!r} is not 16 hex digits")
        ids.add(r[0])
    return header, len(rows), ids


class ResultsCSV:
    """results.csv, appended one row at a time (flushed), header once.

    A row bringing new columns (e.g. the first metric row after some error
    rows) rewrites the file once with the widened header (atomically). The
    file is never written through a symbolic link.
    """

    def __init__(self, path: Path, fields: Sequence[str], resume: bool = False):
        self.path = Path(path)
        self.fields = list(fields)
        self.n_rows = 0
        self.done: set[str] = set()
        if resume and (self.path.is_file() or self.path.is_symlink()):
            header, self.n_rows, self.done = check_results(self.path)
            _repair_tail(self.path)
            self.fields = header + [f for f in self.fields if f not in header]
            if header and self.fields != header:
                self._rewrite()
            self._fh = _open_nofollow(self.path, append=True)
            self._header_written = bool(header)
        else:
            if self.path.is_symlink():
                self.path.unlink()                 # replace a link, never write through it
            self._fh = _open_nofollow(self.path, append=False)
            self._header_written = False
        self._writer = csv.DictWriter(self._fh, fieldnames=self.fields, restval="")

    def _rewrite(self) -> None:
        rows = read_results(self.path, parse=False)
        text = io.StringIO(newline="")
        w = csv.DictWriter(text, fieldnames=self.fields, restval="")
        w.writeheader()
        w.writerows(rows)
        write_text_atomic(self.path, text.getvalue())

    def append(self, row: Mapping[str, Any]) -> None:
        new = [k for k in row if k not in self.fields]
        try:
            if new:
                self.fields.extend(new)
                if self.n_rows:
                    self._fh.close()
                    self._rewrite()
                    self._fh = _open_nofollow(self.path, append=True)
                    self._header_written = True
                self._writer = csv.DictWriter(self._fh, fieldnames=self.fields, restval="")
            if not self._header_written:
                self._fh.seek(0)
                self._fh.truncate()
                self._writer.writeheader()
                self._header_written = True
            self._writer.writerow({k: _fmt(v) for k, v in row.items()})
            self._fh.flush()
        except OutputError:
            raise
        except OSError as e:
            raise io_error(e, self.path) from None
        self.n_rows += 1
        self.done.add(str(row["run_id"]))

    def close(self) -> None:
        try:
            self._fh.close()
        except OSError as e:
            raise io_error(e, self.path) from None


# ----------------------------------------------------------------------------- Dask

class SweepProgress(Progress):
    """``sweep [#####     ] 12/40 (1 error)`` on stderr, only when it is a terminal."""

    def __init__(self, total: int, done: int = 0, enabled: bool = True):
        super().__init__(total, "sweep", enabled)
        self.done, self.errors = done, 0
        self._draw()

    def _draw(self) -> None:
        err = f" ({self.errors} error{'s' if self.errors != 1 else ''})" if self.errors else ""
        super().update(self.done, f"{self.done}/{self.total}{err} {self.elapsed:6.1f} s")

    def update(self, error: bool = False) -> None:  # noqa: D102 - one finished run
        self.done += 1
        self.errors += bool(error)
        self._draw()


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


#: Address schemes accepted for ``--scheduler``.
SCHEDULER_SCHEMES = ("tcp", "tls")


def check_scheduler(scheduler: str) -> None:
    """Refuse (ConfigError) a ``--scheduler`` that is not ``tcp://HOST:PORT`` or ``tls://HOST:PORT``."""
    if "://" not in scheduler:
        raise ConfigError("scheduler", f"{scheduler!r}: expected an address like tcp://HOST:PORT")
    scheme, _, rest = scheduler.partition("://")
    if scheme.lower() not in SCHEDULER_SCHEMES:
        raise ConfigError("scheduler", f"{scheduler!r}: unsupported scheme {scheme!r}; allowed: "
                                       f"{', '.join(s + '://' for s in SCHEDULER_SCHEMES)}")
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536 or "/" in rest:
        raise ConfigError("scheduler", f"{scheduler!r}: expected {scheme}://HOST:PORT with a port in 1-65535")


def _bounded_client(client_cls):
    """``client_cls`` (Dask's Client) whose start, handshake included, gives up after its ``timeout``.

    Dask bounds the TCP connect by ``timeout`` but then waits for the scheduler's
    handshake without a limit, so a listener that accepts and never answers would
    block forever; here the whole start runs under the timeout (TimeoutError) and a
    client that did not start is closed.
    """
    class BoundedClient(client_cls):
        def start(self, **kwargs):
            if kwargs.get("timeout") is not None:
                kwargs.setdefault("callback_timeout", kwargs["timeout"])
            try:
                super().start(**kwargs)
            except BaseException:
                try:
                    self.close()
                except Exception:  # noqa: BLE001 - the start's own error is the one to report
                    pass
                raise
    return BoundedClient


def connect(workers: int | None = None, scheduler: str | None = None, timeout: float = 10.0):
    """A Dask client: to ``scheduler`` (ConfigError if unreachable within ``timeout`` s) or an
    embedded LocalCluster of ``workers`` single-threaded processes. Returns (client, cluster|None)."""
    import logging

    from distributed import Client, LocalCluster
    if scheduler:
        check_scheduler(scheduler)
        try:
            client = _bounded_client(Client)(scheduler, timeout=f"{timeout}s")
        except (OSError, TimeoutError, ValueError) as e:
            msg = " ".join(str(e).split()) or type(e).__name__
            raise ConfigError("scheduler", f"cannot reach {scheduler} within {timeout:g} s ({msg})") from None
        return client, None
    n = workers or default_workers()
    if n < 1:
        raise ConfigError("workers", f"{n}: allowed >= 1")
    import warnings
    with warnings.catch_warnings():
        # the scheduler's HTTP server (no dashboard here) moves to a free port when 8787 is busy; Dask
        # says so in a four-line UserWarning that means nothing for a sweep: silenced
        warnings.filterwarnings("ignore", message=r"(?s).*Port \d+ is already in use", category=UserWarning)
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR)
    return Client(cluster), cluster


def execute(client, kind: str, scenarios: Sequence[Mapping], sink: ResultsCSV | None = None, *,
            runner: Callable = run_scenario, progress: SweepProgress | None = None,
            retries: int = 2, workers: Sequence[str] | None = None, batch: int | None = None,
            threads: int = 1) -> list[dict]:
    """Submit every scenario, append each row to ``sink`` as it completes; returns the rows.

    ``batch`` > 1 (walk sweeps): each task runs ``batch`` scenarios in lock step on ``threads``
    native threads (:func:`run_scenarios_batched`); the rows are the same."""
    from distributed import as_completed
    futs = {}
    if batch and batch > 1:         # chunks of `batch` scenarios, each one task of lock-step runs
        for j in range(0, len(scenarios), batch):
            chunk = [dict(sc) for sc in scenarios[j:j + batch]]
            rid = run_id(kind, chunk[0])
            f = client.submit(run_scenarios_batched, kind, chunk, threads, key=f"comet-sim-batch-{rid}",
                              pure=False, retries=retries, workers=workers)
            futs[f] = chunk
    else:
        for sc in scenarios:
            rid = run_id(kind, sc)
            f = client.submit(runner, kind, dict(sc), key=f"comet-sim-run-{rid}", pure=False,
                              retries=retries, workers=workers)
            futs[f] = sc
    rows = []
    try:
        for f in as_completed(futs):
            sc = futs.pop(f)
            chunk = sc if isinstance(sc, list) else [sc]
            try:
                got = f.result()
                got = got if isinstance(got, list) else [got]
            except Exception as e:  # noqa: BLE001 - e.g. KilledWorker after the retries
                got = [{"run_id": run_id(kind, c), "status": "error", "error": _one_line(e),
                        "kind": kind, **{k: _cell(v) for k, v in c.items()}} for c in chunk]
            f.release()
            for row in got:
                rows.append(row)
                if sink is not None:
                    sink.append(row)
                if progress is not None:
                    progress.update(row.get("status") == "error")
    finally:
        for f in list(futs):
            f.cancel()
    return rows


@dataclass
class SweepOutcome:
    out: Path
    total: int
    skipped: int
    ran: int
    errors: int
    statuses: dict


def run_sweep(spec: SweepSpec, out: str | Path | None, *, workers: int | None = None, scheduler: str | None = None,
              resume: bool = False, overwrite: bool = False, quiet: bool = True, client=None,
              runner: Callable = run_scenario, timeout: float = 10.0, summary: bool = True,
              batch: int | None = None, threads: int = 1) -> SweepOutcome:
    """Expand, validate, connect, run and write DIR/results.csv (+ sweep.json, summary.html).

    Everything is checked (the spec, each scenario, the scheduler address, a
    resumed results.csv) and the output directory claimed
    (:func:`comet_sim.output.outdir.claim_out_dir`; ``out`` None: a new
    ``runs/<timestamp>``) before anything runs. ``client``: an existing Dask
    client to use (not closed here). ``batch``: scenarios per task run in lock step
    (1 <= batch <= :data:`comet_sim.sim.batch.MAX_BATCH`; walk sweeps), ``threads`` native
    threads per task (1 <= threads <= batch).
    """
    if batch is not None:
        from comet_sim.sim.batch import check_batch
        check_batch(batch, threads)
        if spec.kind != "walk" and batch > 1:
            raise ConfigError("batch", f"{batch}: batching runs walk sweeps only; allowed 1 for {spec.kind}")
    scenarios = expand(spec)
    if scheduler and client is None:
        check_scheduler(scheduler)
    markers = () if resume else (RESULTS, SUMMARY, SPEC_JSON, "metrics.json")
    with claim_out_dir(out, overwrite or resume, markers=markers) as od:     # claimed before anything runs
        out = od.path
        results = out / RESULTS
        if resume and (results.is_file() or results.is_symlink()):
            check_results(results)                                # a tampered file: exit 2, before running
        elif results.is_dir() and not results.is_symlink():
            raise ConfigError("out", f"{results} is a directory; the sweep writes a file of that name")
        elif results.exists() and not results.is_file() and not results.is_symlink():     # a FIFO, a device
            raise ConfigError("out", f"{results} is not a regular file; the sweep writes a file of that name")
        own = None
        if client is None:
            client, own = connect(workers, scheduler, timeout)
            own = (client, own)
        try:
            write_text_atomic(out / SPEC_JSON, json.dumps(
                {"kind": spec.kind, "base": spec.base, "grid": spec.grid,
                 "random": {k: list(v[:2]) for k, v in spec.random.items()},
                 "n_random": spec.n_random, "random_seed": spec.random_seed, "runs": len(scenarios)},
                indent=2, sort_keys=True, default=str) + "\n")
            cols = list(HEAD_COLUMNS) + list(dict.fromkeys(k for sc in scenarios for k in sc))
            sink = ResultsCSV(results, cols, resume=resume)
            todo = [sc for sc in scenarios if run_id(spec.kind, sc) not in sink.done]
            skipped = len(scenarios) - len(todo)
            bar = SweepProgress(len(scenarios), skipped, enabled=not quiet)
            try:
                rows = execute(client, spec.kind, todo, sink, runner=runner, progress=bar,
                               batch=batch, threads=threads) if todo else []
            finally:
                bar.close()
                sink.close()
                if summary:
                    try:
                        write_summary(out, spec, scenarios)
                    except Exception as e:  # noqa: BLE001 - the results are what matters
                        print(f"comet-sim: warning: summary.html not written: {_one_line(e)}", file=sys.stderr)
        finally:
            if own is not None:
                c, cl = own
                c.close()
                if cl is not None:
                    cl.close()
    statuses: dict = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    return SweepOutcome(out, len(scenarios), skipped, len(rows), statuses.get("error", 0), statuses)


# ----------------------------------------------------------------------------- summary.html

def _num(v):
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def _metric(r, column):
    """A summary column of row ``r``: a results.csv column, or a function of the row
    (:attr:`comet_sim.experiments.protocol.Experiment.summary_plots`)."""
    return column(r) if callable(column) else _num(r.get(column))


def _sortable(v):
    return (0, v, "") if isinstance(v, (int, float)) and not isinstance(v, bool) else (1, 0, str(v))


def write_summary(out: Path, spec: SweepSpec, scenarios: Sequence[Mapping] | None = None) -> Path:
    """DIR/summary.html: the metrics against each swept key, one line per controller (mean over
    the other keys), and for walks a fall-rate table."""
    import html as _html

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from comet_sim.output.htmlreport import fig_to_img_tag, write_page

    kind = spec.kind
    rows = read_results(out / RESULTS)
    if scenarios is not None:
        ids = {run_id(kind, sc) for sc in scenarios}
        rows = [r for r in rows if r.get("run_id") in ids]
    good = [r for r in rows if r.get("status") != "error"]
    default_ctrl = getattr(config_class(kind)(), "controller", "")
    ctrl_of = lambda r: str(r.get("controller") if r.get("controller") is not None else default_ctrl)
    controllers = sorted({ctrl_of(r) for r in rows})
    xkeys = [k for k in spec.swept_keys() if k not in ("controller", "seed")]
    exp = _experiment(kind)
    plots = exp.summary_plots
    counts: dict = {}
    for r in rows:
        counts[r.get("status")] = counts.get(r.get("status"), 0) + 1
    intro = (f"<p>{len(rows)} runs of {len(scenarios) if scenarios is not None else len(rows)} "
             f"({', '.join(f'{k}: {v}' for k, v in sorted(counts.items(), key=str))}). Swept: "
             f"{_html.escape(', '.join(spec.swept_keys()))}. Each point is the mean over the runs sharing "
             f"that value (the other swept keys and seeds vary); error rows are left out.</p>")
    sections = [("Sweep", intro)]
    for key in xkeys:
        fig, axes = plt.subplots(1, len(plots), figsize=(4.2 * len(plots), 3.4), squeeze=False)
        for ax, (label, mkey) in zip(axes[0], plots):
            for c in controllers:
                groups: dict = {}
                for r in good:
                    if ctrl_of(r) != c or r.get(key) is None:
                        continue
                    v = _metric(r, mkey)
                    if v is not None:
                        groups.setdefault(r[key], []).append(v)
                if not groups:
                    continue
                xs = sorted(groups, key=_sortable)
                ys = [sum(groups[x]) / len(groups[x]) for x in xs]
                xplot = xs if all(isinstance(x, (int, float)) for x in xs) else [str(x) for x in xs]
                ax.plot(xplot, ys, "o-", ms=4, lw=1.2, label=c)
            ax.set_xlabel(key)
            ax.set_title(label, fontsize=10)
            ax.grid(alpha=0.3)
        axes[0][0].legend(fontsize=8)
        fig.tight_layout()
        sections.append((f"Against {key}", fig_to_img_tag(fig, alt=f"metrics against {key}")))
        plt.close(fig)
    flag = exp.summary_flag
    sections.append(({"fell": "Fall rate", "diverged": "Divergence"}.get(flag, flag.capitalize()),
                     _fall_tables(rows, controllers, ctrl_of, spec, flag=flag)))
    return write_page(out / SUMMARY, f"comet-sim sweep ({kind}): {len(rows)} runs", sections,
                      footer=f"results: {RESULTS}")


def _fall_tables(rows, controllers, ctrl_of, spec: SweepSpec, flag: str = "fell") -> str:
    import html as _html
    esc = _html.escape

    def cell(rs):
        done = [r for r in rs if r.get("status") != "error"]
        if not done:
            return "-"
        n = sum(1 for r in done if r.get(flag) is True)
        return f"{n}/{len(done)} ({100.0 * n / len(done):.0f} %)"

    head = "<tr><th>controller</th><th>runs</th><th>errors</th><th>" + esc(flag) + " rate</th></tr>"
    body = []
    for c in controllers:
        rs = [r for r in rows if ctrl_of(r) == c]
        body.append(f"<tr><td>{esc(c)}</td><td class='num'>{len(rs)}</td>"
                    f"<td class='num'>{sum(1 for r in rs if r.get('status') == 'error')}</td>"
                    f"<td class='num'>{cell(rs)}</td></tr>")
    parts = ["<table>\n" + head + "\n" + "\n".join(body) + "\n</table>"]
    for key in spec.grid:
        if key == "controller":
            continue
        vals = sorted({r.get(key) for r in rows if r.get(key) is not None}, key=_sortable)
        h = f"<tr><th>{esc(key)}</th>" + "".join(f"<th>{esc(c)}</th>" for c in controllers) + "</tr>"
        b = [f"<tr><td class='num'>{esc(str(v))}</td>" + "".join(
            f"<td class='num'>{cell([r for r in rows if ctrl_of(r) == c and r.get(key) == v])}</td>"
            for c in controllers) + "</tr>" for v in vals]
        parts.append(f"<p>{esc(flag)} rate by {esc(key)}:</p><table>\n" + h + "\n" + "\n".join(b) + "\n</table>")
    return "\n".join(parts)
