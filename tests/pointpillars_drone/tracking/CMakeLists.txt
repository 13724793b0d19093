# Tests of tracking, the separation monitor and the ground link (docs/tracking.md).
#
# Targets: test_pointpillars_tracking (Catch2; main: tests/CMakeLists.txt's scatterconv_catch_main).
# Tests:   tracking_assignment, tracking_paper, tracking_kalman, tracking_compare,
#          tracking_separation, tracking_ground_link, tracking_drone_ground, tracking_realtime,
#          tracking_track_eval_cli,
#          drone_detect_live (drone-detect's tracking / alert / real-time options end to end;
#          needs torch for the network parity fixture).
if(NOT TARGET pointpillars::alerts)
  message(FATAL_ERROR "tests/pointpillars_drone/tracking needs the examples (SCATTERCONV_BUILD_EXAMPLES=ON)")
endif()
if(NOT TARGET nlohmann_json::nlohmann_json)
  find_package(nlohmann_json 3 REQUIRED)
endif()

set(_tracking_warnings "")
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  set(_tracking_warnings -Wall -Wextra)
endif()

# Catch2's main: tests/CMakeLists.txt's scatterconv_catch_main, compiled once for all tests.

add_executable(test_pointpillars_tracking $<TARGET_OBJECTS:scatterconv_catch_main>
  test_assignment.cpp test_trackers.cpp test_separation.cpp test_ground_link.cpp test_drone_ground.cpp
  test_realtime.cpp test_drone_track_eval.cpp)
target_link_libraries(test_pointpillars_tracking PRIVATE pointpillars::alerts Eigen3::Eigen
                      nlohmann_json::nlohmann_json Catch2::Catch2)
target_compile_options(test_pointpillars_tracking PRIVATE ${_tracking_warnings})
set(_track_eval_work ${CMAKE_CURRENT_BINARY_DIR}/track_eval_work)
file(MAKE_DIRECTORY ${_track_eval_work})
target_compile_definitions(test_pointpillars_tracking PRIVATE DRONE_GROUND_EXE="$<TARGET_FILE:drone_ground>"
  DRONE_TRACK_EVAL_EXE="$<TARGET_FILE:drone_track_eval>" TRACK_EVAL_WORK_DIR="${_track_eval_work}")
add_dependencies(test_pointpillars_tracking drone_ground drone_track_eval)

add_test(NAME tracking_assignment COMMAND test_pointpillars_tracking "[assign]")
add_test(NAME tracking_paper COMMAND test_pointpillars_tracking "[paper]")
add_test(NAME tracking_kalman COMMAND test_pointpillars_tracking "[kalman]")
add_test(NAME tracking_compare COMMAND test_pointpillars_tracking "[compare]")
add_test(NAME tracking_separation COMMAND test_pointpillars_tracking "[separation]")
add_test(NAME tracking_ground_link COMMAND test_pointpillars_tracking "[ground_link]")
add_test(NAME tracking_drone_ground COMMAND test_pointpillars_tracking "[ground_cli]")
add_test(NAME tracking_realtime COMMAND test_pointpillars_tracking "[realtime]")
add_test(NAME tracking_track_eval_cli COMMAND test_pointpillars_tracking "[track_eval_cli]")
set_tests_properties(tracking_ground_link tracking_drone_ground PROPERTIES TIMEOUT 120)

# drone-detect with --tracks / --alerts / --alert-port / --realtime against the library, on the
# network parity fixture (written by python with torch; see tests/pointpillars_drone/network).
execute_process(COMMAND ${SCATTERCONV_TORCH_PYTHON} -c "import torch, numpy" RESULT_VARIABLE _live_no_torch
                OUTPUT_QUIET ERROR_QUIET)
if(TARGET drone_detect AND NOT _live_no_torch)
  set(_live_work ${CMAKE_CURRENT_BINARY_DIR}/drone_detect_live_work)
  file(MAKE_DIRECTORY ${_live_work})
  add_executable(test_drone_detect_live $<TARGET_OBJECTS:scatterconv_catch_main> test_drone_detect_live.cpp)
  target_link_libraries(test_drone_detect_live PRIVATE pointpillars::detector pointpillars::alerts Catch2::Catch2)
  target_compile_options(test_drone_detect_live PRIVATE ${_tracking_warnings})
  target_compile_definitions(test_drone_detect_live PRIVATE
    PARITY_DIR="${CMAKE_CURRENT_BINARY_DIR}/../network/parity" LIVE_WORK_DIR="${_live_work}"
    DRONE_DETECT_EXE="$<TARGET_FILE:drone_detect>")
  add_dependencies(test_drone_detect_live drone_detect)
  add_test(NAME drone_detect_live COMMAND test_drone_detect_live "[drone_detect_live]")
  set_tests_properties(drone_detect_live PROPERTIES FIXTURES_REQUIRED network_parity TIMEOUT 300)
endif()
