"""The restructured code gives the numbers recorded before it (tests/fixtures/unchanged.json).

Each case runs one short default CLI run (scripts/check_unchanged.py, which also has the
``compare`` case) and compares its metrics exactly, wall-clock fields aside.
"""
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("case", ["gyro", "gyro-compare", "stand", "identify", "walk"])
def test_short_default_run_unchanged(case):
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "check_unchanged.py"), "--only", case],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
    assert f"{case}: unchanged" in p.stdout
