#!/usr/bin/env bash
# On the device machine (see pack_wheels.sh): join the carried wheel parts, install them and the
# project into /tmp/site, then run the MuJoCo Warp correctness tests and the GPU benchmark.
# Everything goes to $OUT: device.txt, test_warp.txt, bench_gpu.txt and gpu.json.
#
#   bash scripts/gpu/device_check.sh                 # on the GPU, the issue's sizes (1024, 4096, 8192)
#   BENCH_ARGS="--device cpu --sizes 2 --walk-s 0.6 --raw-steps 30" bash scripts/gpu/device_check.sh
set -uo pipefail
cd "$(dirname "$0")/../.."
OUT="${OUT:-/tmp/gpu-out}"
SITE="${SITE:-/tmp/site}"
PY="${PYTHON:-python3}"
mkdir -p "$OUT" /tmp/gpuw-wheels
export PYTHONUNBUFFERED=1
cat .gpuw/1/part.* .gpuw/2/part.* .gpuw/3/part.* | tar -x -C /tmp/gpuw-wheels || { echo "device_check: the wheel parts are incomplete" >&2; exit 2; }
"$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target "$SITE" /tmp/gpuw-wheels/*.whl || exit 2
"$PY" -m pip install -q --no-index --no-deps --no-build-isolation --no-cache-dir --upgrade --target "$SITE" . || exit 2
export PYTHONPATH="$SITE${PYTHONPATH:+:$PYTHONPATH}"
{ nvidia-smi -L 2>/dev/null || echo "no nvidia-smi"; "$PY" -c "import mujoco, mujoco_warp, warp; print('mujoco', mujoco.__version__, 'warp', warp.__version__)"; } \
    2>&1 | tee "$OUT/device.txt"
# from another folder, so that the installed package (not the source tree) is imported; serial
# (-o addopts=: the carried wheels have no pytest-xdist)
( cd /tmp && "$PY" -m pytest -o addopts= -q -p no:cacheprovider "$OLDPWD/tests/test_warp_backend.py" ) 2>&1 | tee "$OUT/test_warp.txt"
t=${PIPESTATUS[0]}
# shellcheck disable=SC2086
"$PY" scripts/bench_gpu.py --json "$OUT/gpu.json" ${BENCH_ARGS:-} 2>&1 | tee "$OUT/bench_gpu.txt"
b=${PIPESTATUS[0]}
echo "device_check: tests exit $t, bench exit $b" | tee -a "$OUT/device.txt"
[ "$t" -eq 0 ] && [ "$b" -eq 0 ]
