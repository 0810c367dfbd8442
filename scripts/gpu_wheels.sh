#!/usr/bin/env bash
# Wheels of this project's dependencies that the GPU machine's python3 (3.12, CUDA torch) lacks, into .whl/ for
# scripts/gpu_check.sh (versions: this checkout's .venv).
set -euo pipefail
cd "$(dirname "$0")/.."
grep -qx "/.whl/" .git/info/exclude 2>/dev/null || { mkdir -p .git/info; echo "/.whl/" >> .git/info/exclude; }
packages=$(.venv/bin/python -m pip list --format freeze 2>/dev/null \
  | grep -i -E "^(diffusers|mcap|mcap-protobuf-support|foxglove-schemas-protobuf|protobuf|importlib.metadata|eclipse-zenoh|zstandard|lz4|simplejpeg|peft|accelerate|hypothesis)==")
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 -d .whl $packages
ls .whl
