"""Check that short default runs give the numbers recorded in tests/fixtures/unchanged.json.

    python scripts/check_unchanged.py            # run the cases, compare, exit 1 on a difference
    python scripts/check_unchanged.py --only gyro,stand
    python scripts/check_unchanged.py --write    # record the current numbers as the fixture

A restructuring of the code must change no result: this runs the CLI's ``walk``, ``compare``,
``stand``, ``identify``, ``gyro`` and ``gyro-compare`` on short scenarios (a few seconds each) and
compares what they write against the fixture, exactly. Values are compared after a JSON
round trip (floats as written, ``null`` for a non-finite value); text outputs (CSV) by their
SHA-256. Wall-clock fields (``wall``, ``wall_time_s``) are not results and are dropped; so is
the walk's ``scenario`` echo of the configuration, whose layout is not a result (its values are
the inputs). A key the fixture does not have is reported but is not a difference; a missing key
or a different value is.

The comparison is exact: the same configuration and seed give identical numbers on one machine
(MuJoCo and NumPy are deterministic for a fixed build); a fixture recorded on another machine or
with another MuJoCo/NumPy build may differ in the last digits and is then re-recorded with
``--write`` from a revision known to be right.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FIXTURE = ROOT / "tests" / "fixtures" / "unchanged.json"

#: name -> (CLI arguments after ``comet-sim``, JSON files compared, text files hashed)
CASES: dict[str, tuple[list[str], list[str], list[str]]] = {
    "walk": (["walk", "--duration", "2", "--no-rrd", "--quiet"], ["metrics.json"], ["timeseries.csv"]),
    "compare": (["compare", "--duration", "1", "--controllers", "pid@0,rafc@1", "--no-rrd", "--quiet"],
                ["comparison.json"], []),
    "stand": (["stand", "--duration", "1"], ["metrics.json"], []),
    "identify": (["identify", "--joint", "thigh"], ["fit.json"], ["frf.csv"]),
    "gyro": (["gyro", "--duration", "2", "--t0", "1", "--no-rrd", "--quiet"], ["metrics.json"],
             ["timeseries.csv"]),
    "gyro-compare": (["gyro-compare", "--duration", "0.5", "--t0", "0.25", "--quiet"], ["comparison.json"], []),
}

#: keys dropped wherever they appear (wall-clock time is not a result)
WALL_KEYS = {"wall", "wall_time_s", "wall_s", "total_s", "simulate_s", "started_unix", "elapsed_s"}
#: top-level keys dropped per case (see the module docstring)
DROP = {"walk": {"scenario"}, "compare": {"scenario", "base_config"}}


def _strip(v, drop: set[str] = frozenset()):
    if isinstance(v, dict):
        return {k: _strip(x) for k, x in v.items() if k not in WALL_KEYS and k not in drop}
    if isinstance(v, list):
        return [_strip(x) for x in v]
    return v


def _runs_of_compare(doc: dict) -> dict:
    """comparison.json of ``compare``: per-run paths are temporary, so drop every string that
    names a file of the run (links and directories)."""
    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items() if not (isinstance(x, str) and ("/" in x or x.endswith(
                (".rrd", ".html", ".json", ".csv"))))}
        if isinstance(v, list):
            return [clean(x) for x in v]
        return v
    return clean(doc)


def run_case(name: str, workdir: Path) -> dict:
    args, jsons, texts = CASES[name]
    out = workdir / name
    cmd = [sys.executable, "-m", "comet_sim", *args, "--out", str(out)]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=workdir)
    res: dict = {"exit": p.returncode}
    if p.returncode != 0:
        res["stderr"] = p.stderr[-2000:]
    for f in jsons:
        if not (out / f).exists():
            res[f] = "not written"
            continue
        doc = json.loads((out / f).read_text())
        doc = _strip(doc, DROP.get(name, set()))
        if name == "compare":
            doc = _runs_of_compare(doc)
        res[f] = doc
    for f in texts:
        res[f + ".sha256"] = "not written" if not (out / f).exists() else hashlib.sha256((out / f).read_bytes()).hexdigest()
    return res


def diff(expected, got, path: str = "") -> tuple[list[str], list[str]]:
    """(differences, notes): values that differ or are missing, and keys only in ``got``."""
    errs: list[str] = []
    notes: list[str] = []
    if isinstance(expected, dict) and isinstance(got, dict):
        for k, v in expected.items():
            if k not in got:
                errs.append(f"{path}/{k}: missing")
            else:
                e, n = diff(v, got[k], f"{path}/{k}")
                errs += e
                notes += n
        notes += [f"{path}/{k}: new key" for k in got if k not in expected and k != "stderr"]
    elif isinstance(expected, list) and isinstance(got, list) and len(expected) == len(got):
        for i, (a, b) in enumerate(zip(expected, got)):
            e, n = diff(a, b, f"{path}[{i}]")
            errs += e
            notes += n
    elif not (expected == got or (isinstance(expected, float) and isinstance(got, float)
                                  and math.isnan(expected) and math.isnan(got))):
        errs.append(f"{path}: expected {expected!r}, got {got!r}")
    return errs, notes


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=None, help="comma-separated cases (default all: " + ", ".join(CASES) + ")")
    ap.add_argument("--write", action="store_true", help="record the current numbers as the fixture")
    ap.add_argument("--fixture", type=Path, default=FIXTURE, help="fixture file (default tests/fixtures/unchanged.json)")
    a = ap.parse_args(argv)
    names = a.only.split(",") if a.only else list(CASES)
    unknown = [n for n in names if n not in CASES]
    if unknown:
        ap.error(f"unknown case(s) {', '.join(unknown)}; known: {', '.join(CASES)}")
    with tempfile.TemporaryDirectory(prefix="check_unchanged_") as tmp:
        got = {n: run_case(n, Path(tmp)) for n in names}
    if a.write:
        old = json.loads(a.fixture.read_text()) if a.fixture.exists() else {}
        old.update(got)
        a.fixture.parent.mkdir(parents=True, exist_ok=True)
        a.fixture.write_text(json.dumps(old, indent=1, sort_keys=True) + "\n")
        print(f"wrote {', '.join(names)} into {a.fixture}")
        return 0
    expected = json.loads(a.fixture.read_text())
    bad = 0
    for n in names:
        if n not in expected:
            print(f"{n}: not in the fixture")
            bad += 1
            continue
        errs, notes = diff(expected[n], got[n], n)
        for x in notes:
            print(f"note {x}")
        for x in errs[:20]:
            print(f"DIFF {x}")
        if errs and "stderr" in got[n]:
            print(f"{n} stderr: {got[n]['stderr'].strip().splitlines()[-1:]}")
        print(f"{n}: {'unchanged' if not errs else f'{len(errs)} difference(s)'}")
        bad += bool(errs)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
