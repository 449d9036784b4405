"""Output paths the file system cannot hold, a directory reused by another command, and
``report`` against a directory a run holds: exit 2 with nothing written, or the old files gone."""
from __future__ import annotations

import fcntl
import os
import subprocess
import sys
from pathlib import Path

import pytest

from comet_sim.base.config import ConfigError
from comet_sim.output.outdir import KNOWN_FILES, LOCK, claim_out_dir, locked

CLI = [sys.executable, "-m", "comet_sim"]


def run(args, cwd):
    return subprocess.run(CLI + args, cwd=cwd, capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("tail", ["a" * 300, "a/" * 2100])
def test_unholdable_out_path_is_bad_input_and_writes_nothing(tmp_path, tail):
    """A name over NAME_MAX, or a path over PATH_MAX: ConfigError naming ``out``, and not even
    the parents that did not exist are left behind."""
    out = tmp_path / "sub" / "deeper" / tail
    with pytest.raises(ConfigError) as e:
        claim_out_dir(out)
    assert e.value.field == "out" and "allowed at most" in str(e.value)
    assert not (tmp_path / "sub").exists()


def test_cli_long_name_exit_2_one_line(tmp_path):
    r = run(["walk", "--duration", "0.3", "--out", f"sub/{'b' * 300}"], tmp_path)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "out" in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_parents_made_for_a_refused_claim_are_removed(tmp_path, monkeypatch):
    """A claim refused after its directory was made (its lock cannot be taken) leaves nothing."""
    import comet_sim.output.outdir as od

    def refuse(p, field):
        raise ConfigError(field, f"{p}: refused")
    monkeypatch.setattr(od, "_lock", refuse)
    with pytest.raises(ConfigError):
        claim_out_dir(tmp_path / "x" / "y" / "run")
    assert list(tmp_path.iterdir()) == []


def test_known_files_cover_every_run_file():
    """--overwrite by another command removes what the first one wrote: the walk's fuzzy tables
    and blueprint, identify's Bode plot."""
    for f in ("fuzzy.npz", "run.rbl", "bode.png", "metrics.json", "timeseries.csv", "run.rrd", "frf.csv"):
        assert f in KNOWN_FILES


def test_walk_dir_reused_by_stand_keeps_nothing_of_the_walk(tmp_path):
    r = run(["walk", "--duration", "0.6", "--out", "d"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert {"fuzzy.npz", "run.rbl", "run.rrd"} <= {p.name for p in (tmp_path / "d").iterdir()}
    r = run(["stand", "--duration", "0.3", "--out", "d", "--overwrite"], tmp_path)
    assert r.returncode == 0, r.stderr
    left = {p.name for p in (tmp_path / "d").iterdir()}
    assert not left & {"fuzzy.npz", "run.rbl", "run.rrd", "timeseries.csv"}, left


def test_report_refuses_a_directory_in_use(tmp_path):
    d = tmp_path / "d"
    d.mkdir()
    fd = os.open(d / LOCK, os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        os.write(fd, b"4242\n")
        r = run(["report", str(d)], tmp_path)
        assert r.returncode == 2 and "in use by another comet-sim run" in r.stderr, r.stderr
        with pytest.raises(ConfigError):
            with locked(d):
                pass
    finally:
        os.close(fd)
    assert not (d / "report.html").exists()


def test_report_lock_is_released(tmp_path):
    d = tmp_path / "d"
    d.mkdir()
    with locked(d):
        assert (d / LOCK).exists()
    assert not (d / LOCK).exists()
