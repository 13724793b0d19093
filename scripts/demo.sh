#!/usr/bin/env bash
# The demo command: installs what is missing, builds, and runs the demo program.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_deps.sh
cmake -S . -B build/release -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build build/release -j"$(nproc)" --target sparse-image-demo
./build/release/examples/sparse-image-demo "$@"
