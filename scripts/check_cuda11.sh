#!/usr/bin/env bash
# Compiles every CUDA translation unit of the repository against the CUDA 11.7 toolkit's headers
# and ptxas, for the Jetson architectures (sm_72 Xavier, sm_87 Orin), on a machine without a
# GPU (issue 3, item 6: "keeps building with the toolkits Jetson boards run"; JetPack 5 has 11.4).
#
#   bash scripts/check_cuda11.sh            # ~5 minutes on 2 cores after the first download
#   CUDA11_QUICK=1 bash scripts/check_cuda11.sh   # sm_87 only (~2.5 minutes)
#
# Why this way: PyPI's CUDA 11 wheels are the oldest toolkit reachable here, and they ship the
# headers, the runtime, cuBLAS and ptxas, but not nvcc's front end (cudafe++, cicc). So clang
# (Debian's clang-16, which knows CUDA 11.x) is the CUDA compiler: for each TU and architecture,
# `-fsyntax-only` checks the host and the device side against 11.7's declarations (an API that
# 11.7 lacks, such as cudaLaunchKernelEx, is an error unless its guard hides it), and
# `--cuda-device-only -c` runs 11.7's ptxas on the device code (inline PTX that needs a newer
# architecture, e.g. cp.async below sm_80, is an error unless `__CUDA_ARCH__` guards it);
# clang's warnings are errors (its first run found a lambda capturing a structured binding,
# which is C++20).
# What this does not check: nvcc's own front end on 11.x, and CUDA 11.4's headers (PyPI's
# cu11 wheels start at 11.7): an API added in 11.5-11.7 would pass here.
#
# Installs clang-16 with apt-get and the four wheels with pip download (no install) into
# build-cuda11/ (~340 MB, kept for the next run). Exit status: 0 when every TU compiles.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
work=$root/build-cuda11
mkdir -p "$work/whl"
if ! command -v clang++-16 > /dev/null; then
  apt-get update -q > /dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q clang-16 > /dev/null
fi
wheels=(nvidia-cuda-nvcc-cu11==11.7.99 nvidia-cuda-runtime-cu11==11.7.99
        nvidia-cublas-cu11==11.10.3.66 nvidia-cuda-cccl-cu11==11.8.89.post1)
tk=$work/toolkit
if [ ! -f "$tk/version.json" ]; then
  python3 -m pip download --no-deps -q -d "$work/whl" "${wheels[@]}"
  rm -rf "$work/x" "$tk" && mkdir -p "$work/x" "$tk/include" "$tk/lib64" "$tk/bin"
  for w in "$work"/whl/*.whl; do python3 -m zipfile -e "$w" "$work/x/"; done
  # One include folder, as a toolkit has it (cccl: Thrust and CUB 1.15 of 11.8; 11.7's
  # nvcc wheel carries no Thrust).
  for d in cuda_nvcc cuda_runtime cublas cuda_cccl; do cp -rn "$work/x/nvidia/$d/include/." "$tk/include/"; done
  cp "$work/x/nvidia/cuda_nvcc/bin/ptxas" "$tk/bin/" && chmod +x "$tk/bin/ptxas"
  cp -r "$work/x/nvidia/cuda_nvcc/nvvm" "$tk/"
  cp -rn "$work/x/nvidia/cuda_runtime/lib/." "$work/x/nvidia/cublas/lib/." "$tk/lib64/"
  echo '{"cuda": {"name": "CUDA SDK", "version": "11.7.1"}}' > "$tk/version.json"
  echo "CUDA Version 11.7.99" > "$tk/version.txt"
fi
# CUDA 11's host_defines.h makes __noinline__ a macro that breaks libstdc++ 12's
# __attribute__((__noinline__)) (fixed in CUDA 12); the library uses neither spelling.
printf '#undef __noinline__\n#define __noinline__ noinline\n' > "$work/noinline_shim.h"
# -isystem ahead of the standard folders: this machine has CUDA 13's headers in /usr/local/include.
cc=(clang++-16 -x cuda --cuda-path="$tk" -isystem "$tk/include" -std=c++17 -O2
    -Wno-unknown-cuda-version -Werror -include "$work/noinline_shim.h"
    -I cuda -I include -isystem /usr/include/eigen3)
pp=examples/pointpillars_drone
detector=(-I $pp/detector/include -I $pp/network/include -I $pp/pillars/include
          -I $pp/frames/include -I $pp/las/include -I $pp/postprocess/include)
tus=("tests/cuda/test_cuda_ops.cu" "tests/cuda/test_scan.cu" "bench/bench_conv_cuda.cu"
     "tests/pointpillars_drone/test_pillarizer_cuda.cu" "$pp/network/src/network_cuda.cu")
# The check's own check: two probes that must fail (an API 11.7 lacks; cp.async on sm_72), so
# that flags which made everything pass would be seen.
printf '#include <cuda_runtime.h>\n__global__ void k() {}\nint main() { cudaLaunchConfig_t c{}; return (int)cudaLaunchKernelEx(&c, k); }\n' > "$work/probe_api.cu"
printf '__global__ void k(unsigned s, const void* g) { asm volatile("cp.async.ca.shared.global [%%0], [%%1], 16;" :: "r"(s), "l"(g)); }\n' > "$work/probe_ptx.cu"
if "${cc[@]}" --cuda-gpu-arch=sm_87 -fsyntax-only "$work/probe_api.cu" > /dev/null 2>&1 ||
   "${cc[@]}" --cuda-gpu-arch=sm_72 --cuda-device-only -c -o /dev/null "$work/probe_ptx.cu" > /dev/null 2>&1; then
  echo "check_cuda11.sh: a probe that must fail compiled: the check would not see a missing guard" >&2; exit 1
fi
archs=(sm_72 sm_87)
[ "${CUDA11_QUICK:-0}" = 1 ] && archs=(sm_87)
fail=0
for tu in "${tus[@]}"; do
  for arch in "${archs[@]}"; do
    for step in "-fsyntax-only" "--cuda-device-only -c -o /dev/null"; do
      # shellcheck disable=SC2086  # $step is two or four words on purpose
      if "${cc[@]}" "${detector[@]}" --cuda-gpu-arch=$arch $step "$tu" > "$work/log.txt" 2>&1; then
        echo "ok    $arch ${step%% *} $tu"
      else
        echo "FAIL  $arch ${step%% *} $tu"; sed -n 1,20p "$work/log.txt"; fail=1
      fi
    done
  done
done
[ $fail = 0 ] && echo "check_cuda11.sh: every CUDA TU compiles against CUDA 11.7 for ${archs[*]}" \
  || { echo "check_cuda11.sh: failures above" >&2; exit 1; }
