"""The device-machine scripts of the GPU check (scripts/gpu): valid shell, and the part sizes they promise."""
import re
import subprocess
from pathlib import Path

import pytest

GPU = Path(__file__).resolve().parents[1] / "scripts" / "gpu"


@pytest.mark.parametrize("name", ["pack_wheels.sh", "device_check.sh"])
def test_gpu_script_is_valid_bash(name):
    p = subprocess.run(["bash", "-n", str(GPU / name)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr


def test_pack_wheels_keeps_each_part_under_one_call():
    # one device call carries at most 64 MiB: a part (at most the script's limit) plus the tracked tree
    text = (GPU / "pack_wheels.sh").read_text()
    limit = int(re.search(r'-gt (\d+) \]', text).group(1))
    root = GPU.parents[1]
    p = subprocess.run(["git", "ls-files", "-z"], cwd=root, capture_output=True)
    if p.returncode != 0:
        pytest.skip("not a git checkout")
    tree = sum((root / f).stat().st_size for f in p.stdout.decode().split("\0") if f and (root / f).is_file())
    assert limit * 2**20 + tree < 64 * 2**20, f"a {limit} MiB part and the {tree / 2**20:.1f} MiB tree exceed one call"
