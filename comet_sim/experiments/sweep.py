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
sweep loses at most the runs in flight; ``--resume`` refuses (exit 2) a DIR whose
``sweep.json`` is another spec, or whose results.csv has runs the spec does not have.
``--workers`` is at most 4 x ``os.cpu_count()`` (at least 4) and ``--timeout`` in
(0, 3600] s (:func:`check_workers`, :func:`check_timeout`). A signal stops a sweep quietly:
Dask's shutdown messages and the worker processes' stderr are dropped from then on
(:mod:`~comet_sim.experiments.sweep_cluster`). ``DIR/summary.html`` plots the metrics
against each swept key, one line per controller.

Modules
-------
This module runs a sweep (:func:`run_scenario`, the Dask execution, :func:`run_sweep`) and
exports the names of the four beside it: :mod:`~comet_sim.experiments.sweep_spec` (the
definition, its parser, the scenarios), :mod:`~comet_sim.experiments.sweep_results`
(results.csv), :mod:`~comet_sim.experiments.sweep_summary` (summary.html) and
:mod:`~comet_sim.experiments.sweep_cluster` (the Dask cluster: connecting, its checks, a quiet
shutdown).
"""
from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from comet_sim.base.config import ConfigError, load_toml, loads_toml  # noqa: F401 - load_toml, loads_toml re-exported
from comet_sim.output.outdir import KNOWN_FILES, MARKERS, claim_out_dir, remove_stale, remove_stale_runs, write_text_atomic
from comet_sim.base.progress import Progress

from comet_sim.experiments.sweep_spec import (KINDS, MAX_RUNS, TOP_KEYS, SweepSpec, _experiment,  # noqa: E402, F401
                                              _normalise, build_config, config_class, expand, load_spec,
                                              parse_param, parse_spec, parse_value, random_draws, result_columns, run_id,
                                              scenario_keys)
from comet_sim.experiments.sweep_results import (HEAD_COLUMNS, RESULTS, ResultsCSV, check_results,  # noqa: E402, F401
                                                 parse_cell, read_results)
from comet_sim.experiments.sweep_summary import SUMMARY, write_summary  # noqa: E402, F401
from comet_sim.experiments.sweep_summary import preload as preload_summary  # noqa: E402

from comet_sim.experiments.sweep_cluster import (MAX_TIMEOUT_S, SCHEDULER_SCHEMES, _Closer,  # noqa: E402, F401
                                                 _close_client, _quiet_signals, check_scheduler,
                                                 check_timeout, check_workers, connect, default_workers,
                                                 max_workers, _signals_held)

SPEC_JSON = "sweep.json"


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
    """Flat metric columns of a run, each named by its metric's own key, which names its unit
    (``distance_m``; the gyro's ``rms_error_nd`` -> ``rms_error_nd.x``): the scenario echo, its units
    (``scenario_units``: the scenario columns name theirs) and the gyro's ``units_by_key`` dropped,
    ``wall`` under ``wall.*``."""
    m = {k: v for k, v in metrics.items() if k not in ("scenario", "scenario_units", "wall", "units_by_key")}
    row = flatten(m)
    row.update(flatten(metrics.get("wall") or {}, "wall."))
    return row


def add_metrics(row: dict, scenario: Mapping[str, Any], cols: Mapping[str, Any]) -> None:
    """Put a run's metric columns (:func:`metrics_row`) into its row. A metric named like one of the
    scenario's keys (the walk's ``heading_hold`` and ``speed_hold``, booleans of what ran, beside
    the asked ``"on"``/``"auto"``; its ``faults``, the events that fired) never overwrites that
    key's column: where its value differs it goes under ``metric.<name>``."""
    for k, v in cols.items():
        if k in scenario:
            if _cell(v) != row.get(k):
                row[f"metric.{k}"] = v
        else:
            row[k] = v


def _one_line(e: BaseException) -> str:
    text = f"{type(e).__name__}: {e}"
    return " ".join(text.split())[:500]


def _row(kind: str, scenario: Mapping[str, Any], error: BaseException | None = None) -> dict:
    """A scenario's row before its metrics: its id, kind and keys, status ``error`` (with
    ``error``'s one-line message, or None until the run sets the status)."""
    return {"run_id": run_id(kind, scenario), "status": "error",
            "error": None if error is None else _one_line(error), "kind": kind,
            **{k: _cell(v) for k, v in scenario.items()}}


def run_scenario(kind: str, scenario: Mapping[str, Any]) -> dict:
    """Run one scenario and return its row (never raises: a failure is a ``status=error`` row).

    A pure function of its arguments (apart from the ``wall.*`` columns); this
    is the task each Dask worker runs.
    """
    scenario = dict(scenario)
    row = _row(kind, scenario)
    try:
        exp = _experiment(kind)
        cfg = exp.config(scenario)
        t0 = time.perf_counter()
        metrics = exp.metrics(exp.simulate(cfg))
        metrics.setdefault("wall", {"simulate_s": time.perf_counter() - t0})   # walks time themselves
        add_metrics(row, scenario, metrics_row(kind, metrics))
        row["status"] = exp.status(metrics).value
        row["error"] = None
    except Exception as e:  # noqa: BLE001 - recorded in the row
        row["status"], row["error"] = "error", _one_line(e)
    return row


def run_scenarios_batched(kind: str, scenarios: Sequence[Mapping[str, Any]], threads: int = 1,
                          backend: str = "cpu") -> list[dict]:
    """Rows of ``scenarios`` (walk) run in lock step as one batch
    (:func:`comet_sim.sim.batch.run_walk_batch`, ``threads`` native threads); the same rows as
    :func:`run_scenario` gives each (apart from the ``wall.*`` columns). A scenario whose config
    is refused gets its error row; if the batch itself raises, each scenario runs alone."""
    from comet_sim.experiments.protocol import experiment
    exp = experiment(kind)
    if not hasattr(exp, "simulate_batch") or (len(scenarios) == 1 and backend == "cpu"):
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
            results = exp.simulate_batch(cfgs, threads=threads, backend=backend)
            for i, res in zip(where, results):
                sc = dict(scenarios[i])
                row = _row(kind, sc)
                metrics = exp.metrics(res)
                add_metrics(row, sc, metrics_row(kind, metrics))
                row["status"], row["error"] = str(exp.status(metrics)), None
                rows[i] = row
        except Exception as e:  # noqa: BLE001 - fall back to one at a time, each with its own error row
            if backend != "cpu":           # never silently on another engine: each row says why
                for i in where:
                    rows[i] = _row(kind, scenarios[i], e)
                return rows
            print(f"comet-sim: a batch of {len(cfgs)} scenarios failed ({type(e).__name__}: {e}); "
                  f"running them one at a time", file=sys.stderr, flush=True)
            for i in where:
                rows[i] = run_scenario(kind, scenarios[i])
    return rows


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


def _plant_key(kind: str, sc: Mapping) -> str:
    """The scenario's plant as text: scenarios with the same key run on one model
    (:func:`comet_sim.plants.comet3.model_key`)."""
    from comet_sim.plants.comet3 import model_key
    return model_key(build_config(kind, dict(sc)).plant_config())


def batch_chunks(kind: str, scenarios: Sequence[Mapping], batch: int, backend: str = "cpu") -> list[list[dict]]:
    """The scenarios in chunks of at most ``batch``, in their order; on a device backend (which
    runs the worlds of one plant) grouped by plant first, each group in its order."""
    groups: dict[str, list[dict]] = {}
    for sc in scenarios:
        key = "" if backend == "cpu" else _plant_key(kind, sc)
        groups.setdefault(key, []).append(dict(sc))
    return [g[j:j + batch] for g in groups.values() for j in range(0, len(g), batch)]


def execute(client, kind: str, scenarios: Sequence[Mapping], sink: ResultsCSV | None = None, *,
            runner: Callable = run_scenario, progress: SweepProgress | None = None,
            retries: int = 2, workers: Sequence[str] | None = None, batch: int | None = None,
            threads: int = 1, backend: str = "cpu") -> list[dict]:
    """Submit every scenario, append each row to ``sink`` as it completes; returns the rows.

    ``batch`` > 1 (walk sweeps): each task runs ``batch`` scenarios in lock step on ``threads``
    native threads (:func:`run_scenarios_batched`); the rows are the same. A signal stops it
    quietly (:func:`_quiet_signals`): the rows done are kept, Dask's shutdown noise is dropped."""
    with _quiet_signals():
        return _execute(client, kind, scenarios, sink, runner=runner, progress=progress, retries=retries,
                        workers=workers, batch=batch, threads=threads, backend=backend)


def _execute(client, kind: str, scenarios: Sequence[Mapping], sink: ResultsCSV | None, *,
             runner: Callable, progress: SweepProgress | None, retries: int, workers: Sequence[str] | None,
             batch: int | None, threads: int, backend: str) -> list[dict]:
    from distributed import as_completed
    futs = {}
    if batch and (batch > 1 or backend != "cpu"):    # chunks of `batch` scenarios, each one task of lock-step runs
        for chunk in batch_chunks(kind, scenarios, batch, backend):
            rid = run_id(kind, chunk[0])
            f = client.submit(run_scenarios_batched, kind, chunk, threads, backend, key=f"comet-sim-batch-{rid}",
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
                got = [_row(kind, c, e) for c in chunk]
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


def sweep(spec: SweepSpec | Mapping[str, Any] | str | Path, out: str | Path | None = None, **options: Any) -> SweepOutcome:
    """Run a sweep (``comet_sim.sweep``): ``spec`` a :class:`SweepSpec`, a mapping shaped like
    the sweep TOML (``{"kind": "walk", "controllers": [...], "base": {...}, "grid": {...}}``), or
    the path of a sweep TOML.

    ``options`` are those of :func:`run_sweep` (``workers``, ``scheduler``, ``batch``,
    ``threads``, ``resume``, ``overwrite``, ``quiet``...). Returns the :class:`SweepOutcome`
    (the output directory, the rows, the counts per status).
    """
    return run_sweep(spec, out, **options)


def as_spec(spec) -> SweepSpec:
    """A checked :class:`SweepSpec` from a SweepSpec, a mapping shaped like the sweep TOML, or the
    path of a sweep TOML (ConfigError naming the key; TypeError for anything else)."""
    if isinstance(spec, SweepSpec):
        return spec
    if isinstance(spec, (str, Path)):
        return load_spec(spec)
    if isinstance(spec, Mapping):
        return parse_spec(spec)
    raise TypeError(f"a sweep is a SweepSpec, a mapping or a TOML path, got {type(spec).__name__}")


def run_sweep(spec: SweepSpec | Mapping[str, Any] | str | Path, out: str | Path | None, *, workers: int | None = None, scheduler: str | None = None,
              resume: bool = False, overwrite: bool = False, quiet: bool = True, client=None,
              runner: Callable = run_scenario, timeout: float = 10.0, summary: bool = True,
              batch: int | None = None, threads: int = 1, backend: str = "cpu") -> SweepOutcome:
    """Expand, validate, connect, run and write DIR/results.csv (+ sweep.json, summary.html).

    Everything is checked (the spec, each scenario, ``workers`` (1..:func:`max_workers`),
    ``timeout`` ((0, :data:`MAX_TIMEOUT_S`] s), the scheduler address, a resumed results.csv and
    that DIR holds this sweep and no other) and the output directory claimed
    (:func:`comet_sim.output.outdir.claim_out_dir`; ``out`` None: a new
    ``runs/<timestamp>``) before anything runs. ``client``: an existing Dask
    client to use (not closed here). ``batch``: scenarios per task run in lock step
    (1 <= batch <= :data:`comet_sim.sim.batch.MAX_BATCH`; walk sweeps), ``threads`` native
    threads per task (1 <= threads <= batch). ``spec``: a :class:`SweepSpec`, a mapping shaped
    like the sweep TOML, or the path of a sweep TOML.
    """
    spec = as_spec(spec)
    check_workers(workers)
    timeout = check_timeout(timeout)
    from comet_sim.sim.batch import check_batch
    from comet_sim.sim.warp_backend import check_backend
    check_backend(backend)
    if batch is None and backend != "cpu":
        raise ConfigError("backend", f"{backend} runs scenarios in batches: give batch (1..) as well")
    check_batch(1 if batch is None else batch, threads, backend)
    if batch is not None:
        from comet_sim.experiments.protocol import experiment
        if (batch > 1 or backend != "cpu") and not hasattr(experiment(spec.kind), "simulate_batch"):
            raise ConfigError("batch", f"{batch}: {spec.kind} scenarios run one at a time; allowed 1 for {spec.kind}")
    scenarios = expand(spec)
    if backend != "cpu":                 # what the device cannot run is refused before anything runs
        check_backend(backend, [build_config(spec.kind, dict(sc)) for sc in scenarios])
    if scheduler is not None and client is None:
        check_scheduler(scheduler)
    doc = spec_doc(spec, scenarios, backend)
    # --overwrite: every file an earlier run of any command left (a comparison's, a walk's report ...)
    # goes once the cluster answers (an unreachable --scheduler is exit 2 with the old files kept),
    # before anything runs, so none lies beside the sweep's own
    with claim_out_dir(out, overwrite or resume, markers=()) as od:     # claimed before anything runs
        out = od.path
        results = out / RESULTS
        if resume and (results.is_file() or results.is_symlink()):
            check_results(results)                                # a tampered file: exit 2, before running
        elif results.is_dir() and not results.is_symlink():
            raise ConfigError("out", f"{results} is a directory; the sweep writes a file of that name")
        elif results.exists() and not results.is_file() and not results.is_symlink():     # a FIFO, a device
            raise ConfigError("out", f"{results} is not a regular file; the sweep writes a file of that name")
        if resume:
            check_same_sweep(out, doc, {run_id(spec.kind, sc) for sc in scenarios})
        own = closer = None
        with _quiet_signals():           # a signal: Dask's shutdown is quiet and not cut short by another
            if client is None:
                client, own = connect(workers, scheduler, timeout)
                own = (client, own)
            try:
                if not resume:
                    remove_stale(out, (), names=KNOWN_FILES)
                    remove_stale_runs(out)           # an older comparison's run folders too
                write_text_atomic(out / SPEC_JSON, json.dumps(doc, indent=2, sort_keys=True, default=str) + "\n")
                cols = list(HEAD_COLUMNS) + list(dict.fromkeys(k for sc in scenarios for k in sc))
                sink = ResultsCSV(results, cols, resume=resume, columns=result_columns(spec.kind))
                todo = [sc for sc in scenarios if run_id(spec.kind, sc) not in sink.done]
                skipped = len(scenarios) - len(todo)
                bar = SweepProgress(len(scenarios), skipped, enabled=not quiet)
                if summary and todo:
                    preload_summary()
                try:
                    rows = execute(client, spec.kind, todo, sink, runner=runner, progress=bar,
                                   batch=batch, threads=threads, backend=backend) if todo else []
                finally:
                    with _signals_held():
                        bar.close()
                        sink.close()
                        if own is not None:     # summary.html needs no cluster: it shuts down meanwhile
                            closer, own = _Closer(*own), None
                            closer.start()
                        if summary:
                            try:
                                write_summary(out, spec, scenarios)
                            except Exception as e:  # noqa: BLE001 - the results are what matters
                                print(f"comet-sim: warning: summary.html not written: {_one_line(e)}",
                                      file=sys.stderr)
            finally:
                with _signals_held():
                    if own is not None:
                        _close_client(*own)
                    if closer is not None:
                        closer.join()
    statuses: dict = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    return SweepOutcome(out, len(scenarios), skipped, len(rows), statuses.get("error", 0), statuses)


def spec_doc(spec: SweepSpec, scenarios: Sequence[Mapping], backend: str = "cpu") -> dict:
    """The sweep as DIR/sweep.json holds it (JSON types: what the file reads back as); the
    physics backend where it is not MuJoCo C (``cpu``), so a resume cannot mix engines."""
    doc = {"kind": spec.kind, "base": spec.base, "grid": spec.grid,
           "random": {k: list(v[:2]) for k, v in spec.random.items()},
           "n_random": spec.n_random, "random_seed": spec.random_seed, "runs": len(scenarios)}
    if backend != "cpu":
        doc["backend"] = backend
    return json.loads(json.dumps(doc, sort_keys=True, default=str))


def check_same_sweep(out: Path, doc: Mapping[str, Any], ids: set[str]) -> None:
    """Refuse (ConfigError naming ``resume``) to resume into ``out`` when it holds another sweep:
    a sweep.json that is not ``doc`` (another spec), or a results.csv with runs this sweep does
    not have (a results.csv without sweep.json is resumed only if every row is one of its runs),
    or another command's run (its metrics.json, fit.json or comparison.json)."""
    sj = out / SPEC_JSON
    other = f"{out} holds another sweep"
    hint = "give another --out, or --overwrite to replace it"
    for marker in MARKERS:
        if os.path.lexists(out / marker):
            raise ConfigError("resume", f"{out} holds another command's run ({marker}), not a sweep; {hint}")
    if os.path.lexists(sj):
        if sj.is_symlink() or not sj.is_file():
            raise ConfigError("resume", f"{other}? its {SPEC_JSON} is not a regular file; {hint}")
        try:
            old = json.loads(sj.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError, RecursionError) as e:
            why = e.strerror if isinstance(e, OSError) else "not the JSON that comet-sim sweep writes"
            raise ConfigError("resume", f"{other}? its {SPEC_JSON} cannot be read ({why}); {hint}") from None
        if old != doc:
            where = ""
            if isinstance(old, dict):
                keys = sorted(str(k) for k in set(old) | set(doc) if old.get(k) != doc.get(k))
                where = f" (it differs in {', '.join(keys)})"
            raise ConfigError("resume", f"{other}: its {SPEC_JSON} is not this spec{where}; {hint}")
    results = out / RESULTS
    if results.is_file() and not results.is_symlink():
        _, _, done = check_results(results)
        foreign = done - ids
        if foreign:
            raise ConfigError("resume", f"{other}: {results} has {len(foreign)} run(s) that this spec does not "
                                        f"have (e.g. {sorted(foreign)[0]}); {hint}")


def rerender_summary(d: Path) -> Path:
    """summary.html of a sweep directory, from its results.csv and sweep.json (``comet-sim report DIR``)."""
    check_results(d / RESULTS)
    where = d / SPEC_JSON
    try:
        doc = json.loads(where.read_text())
        spec = SweepSpec(kind=str(doc["kind"]), base=dict(doc["base"]), grid=dict(doc["grid"]),
                         random={k: tuple(v) for k, v in doc["random"].items()},
                         n_random=int(doc["n_random"]), random_seed=int(doc["random_seed"]))
    except (OSError, ValueError, KeyError, TypeError, AttributeError, RecursionError) as e:
        raise ConfigError("dir", f"{where} is not a sweep.json as written "
                                 f"({' '.join(f'{type(e).__name__}: {e}'.split())[:200]})") from None
    if spec.kind not in KINDS:
        raise ConfigError("dir", f"{where}: kind {spec.kind!r} is not a sweep's kind ({', '.join(KINDS)})")
    allowed = set(scenario_keys(spec.kind))
    for table, keys in (("base", spec.base), ("grid", spec.grid), ("random", spec.random)):
        bad = [k for k in keys if k not in allowed]
        if bad:
            raise ConfigError("dir", f"{where}: {table}.{bad[0]} is not a {spec.kind} scenario key")
    rows = read_results(d / RESULTS, keys=False)
    kinds = {str(r.get("kind")) for r in rows if r.get("kind") not in (None, "")}
    if kinds - {spec.kind}:
        raise ConfigError("dir", f"{where} says kind {spec.kind!r}, but results.csv holds {sorted(kinds)[0]!r} rows")
    runs = doc.get("runs")
    return write_summary(d, spec, planned=runs if isinstance(runs, int) and not isinstance(runs, bool) else None)
