#!/usr/bin/env bash
# Here, before a GPU check: download the wheels that the device machine lacks (MuJoCo, MuJoCo Warp,
# Warp and their small needs; about 174 MB, for its Python 3.12) and cut them into 3 parts of at
# most 58 MiB in .gpuw/1, .gpuw/2 and .gpuw/3, since one device call carries at most 64 MiB.
#
#   bash scripts/gpu/pack_wheels.sh [PYTHON_VERSION]        # default 3.12 (the device image's)
#
# Then three device calls in a row, each within the 30 s the machine stays warm (an ignored path
# carried by one call stays there for the next):
#   1. carry [".gpuw/1"], command "ls .gpuw"
#   2. carry [".gpuw/2"], command "ls .gpuw"
#   3. carry [".gpuw/3"], command "bash scripts/gpu/device_check.sh", timeout_s 540
# device_check.sh joins the parts, installs them and the project into /tmp/site, and writes the
# MuJoCo Warp tests' log and scripts/bench_gpu.py's results under $OUT.
set -euo pipefail
cd "$(dirname "$0")/../.."
PYV="${1:-3.12}"
grep -qx '/.gpuw/' .git/info/exclude 2>/dev/null || echo '/.gpuw/' >> .git/info/exclude
rm -rf .gpuw && mkdir -p .gpuw/wheels .gpuw/1 .gpuw/2 .gpuw/3
plat=()
for p in manylinux_2_34 manylinux_2_31 manylinux_2_28 manylinux_2_27 manylinux_2_24 manylinux_2_17 manylinux2014 manylinux1; do
    plat+=(--platform "${p}_x86_64")
done
python3 -m pip download -q --no-deps --only-binary=:all: --python-version "$PYV" --implementation cp "${plat[@]}" \
    -d .gpuw/wheels mujoco==4.0.1 mujoco-core==4.0.1 mujoco-studio==4.0.1 mujoco-warp==4.0.0 warp-lang==1.20.1 \
    glfw pyopengl
# one uncompressed tar of the wheels (they are compressed already), cut into three parts
tar -C .gpuw/wheels -cf .gpuw/wheels.tar .
n=$(stat -c %s .gpuw/wheels.tar)
part=$(( (n + 2) / 3 ))
split -b "$part" -d -a 1 .gpuw/wheels.tar .gpuw/part.
for i in 0 1 2; do mv ".gpuw/part.$i" ".gpuw/$((i + 1))/"; done
rm -rf .gpuw/wheels .gpuw/wheels.tar
for i in 1 2 3; do
    s=$(du -sm ".gpuw/$i" | cut -f1)
    if [ "$s" -gt 58 ]; then echo "pack_wheels: .gpuw/$i is $s MiB, over 58" >&2; exit 1; fi
done
du -sh .gpuw/1 .gpuw/2 .gpuw/3
