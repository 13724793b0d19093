# bench_conv_cuda: the GPU benchmark (Google Benchmark, CUDA-event timing, median of >= 100
# runs). Added from bench/CMakeLists.txt when TARGET scatterconv::cuda exists. cuDNN is used
# when found (CUDNN_ROOT or the CUDA toolkit's folders); without it the cuDNN rows are skipped.
enable_language(CUDA)
find_package(CUDAToolkit REQUIRED)
if(NOT TARGET benchmark::benchmark)
  find_package(benchmark REQUIRED)
endif()

add_executable(bench_conv_cuda ${CMAKE_CURRENT_SOURCE_DIR}/../bench_conv_cuda.cu)
target_link_libraries(bench_conv_cuda PRIVATE scatterconv::cuda benchmark::benchmark)
target_compile_features(bench_conv_cuda PRIVATE cxx_std_17 cuda_std_17)
target_compile_options(bench_conv_cuda PRIVATE
  $<$<COMPILE_LANGUAGE:CUDA>:-diag-suppress=20012,20013,20015>)

find_path(SCATTERCONV_CUDNN_INCLUDE cudnn.h
  HINTS ENV CUDNN_ROOT ${CUDNN_ROOT} ${CUDAToolkit_INCLUDE_DIRS}
  PATH_SUFFIXES include)
find_library(SCATTERCONV_CUDNN_LIBRARY cudnn
  HINTS ENV CUDNN_ROOT ${CUDNN_ROOT} ${CUDAToolkit_LIBRARY_DIR}
  PATH_SUFFIXES lib lib64)
if(SCATTERCONV_CUDNN_INCLUDE AND SCATTERCONV_CUDNN_LIBRARY)
  message(STATUS "bench_conv_cuda: cuDNN ${SCATTERCONV_CUDNN_LIBRARY}")
  target_include_directories(bench_conv_cuda PRIVATE ${SCATTERCONV_CUDNN_INCLUDE})
  target_link_libraries(bench_conv_cuda PRIVATE ${SCATTERCONV_CUDNN_LIBRARY})
  target_compile_definitions(bench_conv_cuda PRIVATE SCATTERCONV_BENCH_CUDNN=1)
else()
  message(STATUS "bench_conv_cuda: cuDNN not found, its rows are skipped")
endif()
