# The PointPillars drone detector: example code built on scatterconv (the library never links
# any of it).
#
# Targets: pointpillars::las (LAS reader/writer, las-info), pointpillars::frames (frame
# splitter, sensor transform, LAS framing), pointpillars::pillars (the pillarizer),
# pointpillars::postprocess (anchors, decode, IoU, NMS), pointpillars::network (weights file,
# CPU inference), bench_pillarize.
add_subdirectory(las)

add_library(pointpillars_frames INTERFACE)
add_library(pointpillars::frames ALIAS pointpillars_frames)
target_include_directories(pointpillars_frames INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/frames/include)
target_link_libraries(pointpillars_frames INTERFACE Eigen3::Eigen pointpillars::las)

add_library(pointpillars_pillars INTERFACE)
add_library(pointpillars::pillars ALIAS pointpillars_pillars)
target_include_directories(pointpillars_pillars INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/pillars/include)
target_link_libraries(pointpillars_pillars INTERFACE pointpillars::frames)

# Anchors, box decoding, rotated IoU, NMS (docs/postprocess.md).
add_subdirectory(postprocess)
# The network on the library's CPU operators, from a safetensors file (docs/network.md).
add_subdirectory(network)
# drone-eval: precision, recall, F1 at 3D IoU >= 0.3 over labelled frames (docs/evaluation.md).
add_subdirectory(eval)
# Tracking, separation alerts, the TCP ground link and drone-ground (docs/tracking.md).
add_subdirectory(tracking)
add_subdirectory(alerts)

if(SCATTERCONV_BUILD_BENCHMARKS AND benchmark_FOUND)
  add_executable(bench_pillarize pillars/bench_pillarize.cpp)
  target_link_libraries(bench_pillarize PRIVATE pointpillars::pillars scatterconv::scatterconv benchmark::benchmark)
  target_compile_options(bench_pillarize PRIVATE -Wall -Wextra)
endif()
# The pillarizer's rounding must be the training reference's: no fused multiply-add.
target_compile_options(pointpillars_pillars INTERFACE $<$<COMPILE_LANGUAGE:CXX>:-ffp-contract=off>
                                                      $<$<COMPILE_LANGUAGE:CUDA>:--fmad=false>)

# The detector of one frame (pillarize, network, post-process) and the drone-detect tool.
add_library(pointpillars_detector INTERFACE)
add_library(pointpillars::detector ALIAS pointpillars_detector)
target_include_directories(pointpillars_detector INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/detector/include)
target_link_libraries(pointpillars_detector INTERFACE pointpillars::network pointpillars::network_cuda
                                                      pointpillars::postprocess pointpillars::frames)
add_executable(drone_detect tools/drone_detect.cpp)
set_target_properties(drone_detect PROPERTIES OUTPUT_NAME drone-detect)
target_link_libraries(drone_detect PRIVATE pointpillars::detector)
target_compile_definitions(drone_detect PRIVATE
  SCATTERCONV_DRONE_DEFAULT_WEIGHTS="${PROJECT_SOURCE_DIR}/models/ppdrone_drone.safetensors")
target_link_libraries(drone_detect PRIVATE pointpillars::alerts)  # --tracks, --alert-port, --realtime
target_compile_options(drone_detect PRIVATE -Wall -Wextra)
if(SCATTERCONV_BUILD_BENCHMARKS AND benchmark_FOUND)
  add_executable(bench_detector bench/bench_detector.cpp)
  target_link_libraries(bench_detector PRIVATE pointpillars::detector benchmark::benchmark)
  target_compile_options(bench_detector PRIVATE -Wall -Wextra)
  target_compile_definitions(bench_detector PRIVATE
    SCATTERCONV_DRONE_DEFAULT_WEIGHTS="${PROJECT_SOURCE_DIR}/models/ppdrone_drone.safetensors"
    SCATTERCONV_DRONE_DEMO_LAS="${PROJECT_SOURCE_DIR}/data/demo/demo_lock_inspection.las")
  if(SCATTERCONV_NATIVE_ARCH)
    target_compile_options(bench_detector PRIVATE -march=native -Wno-maybe-uninitialized)
  endif()
endif()

# The GPU detector's benchmark (bench_detector_cuda, docs/network.md).
add_subdirectory(detector)

# Labelling of real flights: SBET, WGS84, flight logs to labelled frames; drone-label
# (docs/labelling.md).
add_subdirectory(labelling)
