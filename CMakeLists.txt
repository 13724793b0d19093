cmake_minimum_required(VERSION 3.18)
project(scatterconv VERSION 0.1.0 DESCRIPTION "Sparse convolution by scattering" LANGUAGES CXX)

# Tests, benchmarks and examples are built only when this is the top-level project, so that
# add_subdirectory(scatterconv) in another project gets the library targets alone.
if(CMAKE_SOURCE_DIR STREQUAL PROJECT_SOURCE_DIR)
  set(SCATTERCONV_TOP_LEVEL ON)
else()
  set(SCATTERCONV_TOP_LEVEL OFF)
endif()
option(SCATTERCONV_BUILD_TESTS "Build the Catch2 tests" ${SCATTERCONV_TOP_LEVEL})
option(SCATTERCONV_BUILD_BENCHMARKS "Build the Google Benchmark binaries (bench/ and the examples' bench_*)"
       ${SCATTERCONV_TOP_LEVEL})
option(SCATTERCONV_BUILD_EXAMPLES "Build the example programs" ${SCATTERCONV_TOP_LEVEL})
# OFF in the sanitizer run of scripts/test.sh: a program that no test runs gains nothing there.
option(SCATTERCONV_BUILD_UNTESTED_PROGRAMS "Build the example programs that no test runs (sparse-image-demo)" ON)
option(SCATTERCONV_USE_OPENMP "Link OpenMP into scatterconv::scatterconv when found" ON)
option(SCATTERCONV_SANITIZE "Build tests and examples with AddressSanitizer and UBSan" OFF)
option(SCATTERCONV_ENABLE_CUDA "Build the CUDA backend (scatterconv::cuda) when nvcc is found" ON)
option(SCATTERCONV_NATIVE_ARCH "Compile benchmarks and the demo for this machine's CPU (-march=native)" ON)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)

# --- the library: header-only, needs Eigen (and OpenMP when available) ---------------------
add_library(scatterconv INTERFACE)
add_library(scatterconv::scatterconv ALIAS scatterconv)
target_include_directories(scatterconv INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_compile_features(scatterconv INTERFACE cxx_std_17)
target_link_libraries(scatterconv INTERFACE Eigen3::Eigen)
set(SCATTERCONV_WITH_OPENMP OFF)
if(SCATTERCONV_USE_OPENMP)
  find_package(OpenMP COMPONENTS CXX)
  if(OpenMP_CXX_FOUND)
    target_link_libraries(scatterconv INTERFACE OpenMP::OpenMP_CXX)
    set(SCATTERCONV_WITH_OPENMP ON)
  endif()
endif()
set_target_properties(scatterconv PROPERTIES EXPORT_NAME scatterconv)

install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(TARGETS scatterconv EXPORT scatterconvTargets)

# --- the CUDA backend: scatterconv::cuda, when a CUDA compiler is found ---------------------
set(SCATTERCONV_WITH_CUDA OFF)
if(SCATTERCONV_ENABLE_CUDA)
  include(CheckLanguage)
  check_language(CUDA)
endif()
if(SCATTERCONV_ENABLE_CUDA AND CMAKE_CUDA_COMPILER AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/cuda/CMakeLists.txt)
  add_subdirectory(cuda)
endif()

install(EXPORT scatterconvTargets NAMESPACE scatterconv::
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/scatterconv)
configure_package_config_file(cmake/scatterconvConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/scatterconvConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/scatterconv)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/scatterconvConfigVersion.cmake
  COMPATIBILITY SameMinorVersion ARCH_INDEPENDENT)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/scatterconvConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/scatterconvConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/scatterconv)

# --- project-only parts ---------------------------------------------------------------------
# The shared real data (LAS files, meshes, scan patterns) lives beside the checkout.
if(NOT DEFINED SCATTERCONV_SHARED_DATA_DIR)
  set(SCATTERCONV_SHARED_DATA_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../shared/data CACHE PATH
      "Folder holding the shared test data (las/, mesh/, scan_pattern/)")
endif()

if(SCATTERCONV_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

if(SCATTERCONV_BUILD_BENCHMARKS OR SCATTERCONV_BUILD_EXAMPLES)
  find_package(benchmark QUIET)
endif()
if(SCATTERCONV_BUILD_EXAMPLES)
  add_subdirectory(examples)
endif()
if(SCATTERCONV_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(SCATTERCONV_BUILD_BENCHMARKS)
  if(benchmark_FOUND)
    add_subdirectory(bench)
  else()
    message(STATUS "scatterconv: Google Benchmark not found, benchmarks not built")
  endif()
endif()
