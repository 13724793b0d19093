# bench_detector_cuda: the whole detector on the GPU per frame, by stage (docs/network.md). Plain
# C++ (the CUDA code is compiled once in pointpillars::network_cuda); built with the CUDA backend
# only. Added by the parent once pointpillars::detector exists.
if(TARGET scatterconv::cuda)
  add_executable(bench_detector_cuda bench_detector_cuda.cpp)
  # CUDA::toolkit for NVTX 3 (header-only): the timed frames are one range, for profilers.
  find_package(CUDAToolkit REQUIRED)
  target_link_libraries(bench_detector_cuda PRIVATE pointpillars::detector CUDA::toolkit)
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(bench_detector_cuda PRIVATE -Wall -Wextra)
  endif()
endif()
