#!/usr/bin/env bash
# The architecture checks that .ci/run runs: the import-linter layer contracts and the type
# check of the public API. Both run on a normal (non-editable) install of the package into a
# temporary directory, because that is where controllers/, gaits/ and models/ appear as
# comet_sim.controllers, comet_sim.gaits and comet_sim.models on disk.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
pip install -q --no-deps --target "$tmp/site" "$root" 2>&1 | grep -v '^WARNING' || true
test -f "$tmp/site/comet_sim/controllers/registry.py"
cd "$tmp"
PYTHONPATH="$tmp/site" lint-imports "$root/pyproject.toml"
mkdir -p "$tmp/examples" && cp "$root"/examples/*.py "$tmp/examples/"
PYTHONPATH="$tmp/site" mypy --config-file "$root/pyproject.toml" \
    "$tmp/site/comet_sim/__init__.py" "$tmp/site/comet_sim/base" "$tmp"/examples/*.py
