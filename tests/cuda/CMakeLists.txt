# Catch2 tests of the CUDA backend (scatterconv::cuda) against the CPU backend. They build
# wherever nvcc is (CI has no GPU) and exit 77, reported as skipped, when no device is present.
# Added from tests/CMakeLists.txt when TARGET scatterconv::cuda exists; Catch2 2 is found there.
enable_language(CUDA)
find_package(CUDAToolkit REQUIRED)
if(NOT TARGET Catch2::Catch2)
  find_package(Catch2 2 REQUIRED)
endif()

add_executable(test_cuda_ops test_cuda_ops.cu)
target_link_libraries(test_cuda_ops PRIVATE scatterconv::cuda Catch2::Catch2)
target_compile_features(test_cuda_ops PRIVATE cxx_std_17 cuda_std_17)
# Eigen (pulled in by the CPU reference) trips nvcc's constexpr / defaulted-function notes.
target_compile_options(test_cuda_ops PRIVATE
  $<$<COMPILE_LANGUAGE:CUDA>:-diag-suppress=20012,20013,20015>)
add_test(NAME test_cuda_ops COMMAND test_cuda_ops)
set_tests_properties(test_cuda_ops PROPERTIES SKIP_RETURN_CODE 77 LABELS cuda)
