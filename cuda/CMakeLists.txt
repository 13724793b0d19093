# scatterconv::cuda: the CUDA backend, header-only (.cuh). Added by the top-level CMakeLists.txt
# when a CUDA compiler is found; links cudart, cuBLAS and cuBLASLt (gather_gemm's fused
# epilogue). CMAKE_CUDA_ARCHITECTURES is the user's to set (see docs/cuda.md: 72 Xavier, 87 Orin,
# 86 RTX 30xx, 90 H100); this target sets none.
enable_language(CUDA)
find_package(CUDAToolkit REQUIRED)

add_library(scatterconv_cuda INTERFACE)
add_library(scatterconv::cuda ALIAS scatterconv_cuda)
target_include_directories(scatterconv_cuda INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(scatterconv_cuda INTERFACE scatterconv::scatterconv CUDA::cudart CUDA::cublas CUDA::cublasLt)
# C++17 in device code too (the core headers use fold expressions and if constexpr).
target_compile_features(scatterconv_cuda INTERFACE cxx_std_17 cuda_std_17)
set_target_properties(scatterconv_cuda PROPERTIES EXPORT_NAME cuda)

install(TARGETS scatterconv_cuda EXPORT scatterconvTargets)
install(DIRECTORY scatterconv/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/scatterconv
        FILES_MATCHING PATTERN "*.cuh")

# Tells the top level to add find_dependency(CUDAToolkit) to scatterconvConfig.cmake.
set(SCATTERCONV_WITH_CUDA ON PARENT_SCOPE)
