# LAS reader/writer of the PointPillars drone example (namespace scatterconv::las), the
# las-info tool and the read benchmark. Example code: the scatterconv library never links it.
#
# Targets: pointpillars_las (static library, alias pointpillars::las), las_info (the las-info
# program, needs nlohmann_json), bench_las_read (needs Google Benchmark).
#
# The tests add this folder themselves when the examples are off; a second add is a no-op.
if(TARGET pointpillars_las)
  return()
endif()

add_library(pointpillars_las STATIC
  src/types.cpp
  src/reader.cpp
  src/writer.cpp
  src/summary.cpp)
add_library(pointpillars::las ALIAS pointpillars_las)
target_include_directories(pointpillars_las PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_compile_features(pointpillars_las PUBLIC cxx_std_17)
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  # -ffp-contract=off: X * scale + offset must round exactly as laspy/PDAL compute it, and a
  # fused multiply-add (e.g. under -march=native) would change the last bit.
  target_compile_options(pointpillars_las PRIVATE -Wall -Wextra -ffp-contract=off)
endif()

find_package(nlohmann_json 3 QUIET)
if(nlohmann_json_FOUND)
  add_executable(las_info tools/las_info.cpp)
  set_target_properties(las_info PROPERTIES OUTPUT_NAME las-info)
  target_link_libraries(las_info PRIVATE pointpillars_las nlohmann_json::nlohmann_json)
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(las_info PRIVATE -Wall -Wextra)
  endif()
else()
  message(STATUS "nlohmann_json not found: las-info is not built (apt-get install nlohmann-json3-dev)")
endif()

# SCATTERCONV_BUILD_BENCHMARKS=OFF (the sanitizer build) keeps every benchmark out.
if(SCATTERCONV_BUILD_BENCHMARKS)
  find_package(benchmark QUIET)
endif()
if(SCATTERCONV_BUILD_BENCHMARKS AND benchmark_FOUND)
  add_executable(bench_las_read bench/bench_las_read.cpp)
  target_link_libraries(bench_las_read PRIVATE pointpillars_las benchmark::benchmark)
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(bench_las_read PRIVATE -Wall -Wextra)
  endif()
elseif(SCATTERCONV_BUILD_BENCHMARKS)
  message(STATUS "Google Benchmark not found: bench_las_read is not built")
endif()
