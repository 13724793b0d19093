# The digital twin (docs/twin.md): a simulated Livox LiDAR that ray-traces drone meshes into
# procedural or LAS backgrounds and writes labelled datasets and the compact training set.
# Example code: the scatterconv library never links it.
#
# Targets: digital_twin (static library, alias digital_twin::twin), drone_twin (the drone-twin
# program), bench_twin (Google Benchmark, when found).
# Needs: Embree 3 (Debian libembree-dev), assimp (libassimp-dev), nlohmann-json, libpng, and
# pointpillars::las (the project's LAS writer), pointpillars::labelling (earth-frame flights;
# examples/pointpillars_drone adds it before this folder).
if(TARGET digital_twin)
  return()
endif()

find_package(embree 3 REQUIRED)
find_package(assimp REQUIRED)
find_package(PNG REQUIRED)
if(NOT TARGET nlohmann_json::nlohmann_json)
  find_package(nlohmann_json 3 REQUIRED)
endif()
if(NOT TARGET pointpillars_las)
  add_subdirectory(${CMAKE_CURRENT_SOURCE_DIR}/../pointpillars_drone/las
                   ${CMAKE_CURRENT_BINARY_DIR}/las_library)
endif()

add_library(digital_twin STATIC
  src/scan_pattern.cpp
  src/mesh_loader.cpp
  src/embree_scene.cpp
  src/drone_tracer.cpp
  src/procedural_scenes.cpp
  src/background.cpp
  src/twinset.cpp
  src/scenario.cpp
  src/sequence.cpp
  src/dataset_writer.cpp
  src/augment.cpp
  src/directivity.cpp
  src/png_writer.cpp
  src/earth_flight.cpp)
add_library(digital_twin::twin ALIAS digital_twin)
target_include_directories(digital_twin PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_compile_features(digital_twin PUBLIC cxx_std_17)
target_link_libraries(digital_twin PUBLIC embree assimp::assimp PNG::PNG nlohmann_json::nlohmann_json
                                          pointpillars::las pointpillars::frames pointpillars::eval)
# Earth-frame flights (src/earth_flight.cpp) use the labelling library's geodesy, attitude,
# mounting and SBET writer, so that the twin's pose model is drone-label's (docs/labelling.md).
target_link_libraries(digital_twin PRIVATE pointpillars::labelling)
target_compile_options(digital_twin PRIVATE -Wall -Wextra)
# The simulation must give the same bytes on every machine for a seed: no fused multiply-add
# from -march=native (the library is built without it) and no fast-math.
target_compile_options(digital_twin PRIVATE -ffp-contract=off)
# Where the shared meshes and scan patterns are, for the defaults of drone-twin.
target_compile_definitions(digital_twin PUBLIC
  DIGITAL_TWIN_SHARED_DATA_DIR="${SCATTERCONV_SHARED_DATA_DIR}")

add_executable(drone_twin tools/drone_twin.cpp)
set_target_properties(drone_twin PROPERTIES OUTPUT_NAME drone-twin)
target_link_libraries(drone_twin PRIVATE digital_twin)
target_compile_options(drone_twin PRIVATE -Wall -Wextra)

if(SCATTERCONV_BUILD_BENCHMARKS AND benchmark_FOUND)
  add_executable(bench_twin bench/bench_twin.cpp)
  target_link_libraries(bench_twin PRIVATE digital_twin benchmark::benchmark)
  target_compile_options(bench_twin PRIVATE -Wall -Wextra)
endif()
