# Catch2 tests of the CUDA backend (scatterconv::cuda) against the CPU backend. They build
# wherever nvcc is (CI has no GPU) and exit 77, reported as skipped, when no device is present.
# Added from tests/CMakeLists.txt when TARGET scatterconv::cuda exists; Catch2 2 is found there.
enable_language(CUDA)
find_package(CUDAToolkit REQUIRED)
if(NOT TARGET Catch2::Catch2)
  find_package(Catch2 2 REQUIRED)
endif()

# One Catch2 test binary per file, all built and registered alike.
function(scatterconv_cuda_test name)
  add_executable(${name} ${name}.cu)
  target_link_libraries(${name} PRIVATE scatterconv::cuda Catch2::Catch2)
  target_compile_features(${name} PRIVATE cxx_std_17 cuda_std_17)
  # Eigen (pulled in by the CPU reference) trips nvcc's constexpr / defaulted-function notes.
  target_compile_options(${name} PRIVATE
    $<$<COMPILE_LANGUAGE:CUDA>:-diag-suppress=20012,20013,20015>)
  add_test(NAME ${name} COMMAND ${name})
  # A bug in a kernel that waits on other blocks (scan.cuh's look-back) is a hang, not a
  # failure: the limit turns it into a failed test instead of a stalled ctest.
  set_tests_properties(${name} PROPERTIES SKIP_RETURN_CODE 77 LABELS cuda TIMEOUT 300)
endfunction()

# The operators against the CPU backend.
scatterconv_cuda_test(test_cuda_ops)
# scan.cuh's single-pass scan with a fused epilogue (scan_apply) against std::exclusive_scan.
scatterconv_cuda_test(test_scan)
