# Tests of the labelling of real flights (examples/pointpillars_drone/labelling, docs/labelling.md).
#
# Target: test_pointpillars_labelling (Catch2; drone-label is run as a program by the [e2e] tests).
# Tests:  labelling_wgs84, labelling_attitude, labelling_sbet, labelling_sbet_bad,
#         labelling_interpolation, labelling_flight_log, labelling_flight_log_bad,
#         labelling_e2e, labelling_refine, labelling_cli_bad, labelling_geographiclib_peer (only
#         where GeographicLib's CartConvert is installed).
if(NOT TARGET pointpillars::labelling OR NOT TARGET pointpillars::eval)
  message(WARNING "labelling tests need the examples' labelling and eval targets; not built")
  return()
endif()

set(_labelling_work ${CMAKE_CURRENT_BINARY_DIR}/work)
file(MAKE_DIRECTORY ${_labelling_work})

add_executable(test_pointpillars_labelling $<TARGET_OBJECTS:scatterconv_catch_main> test_wgs84.cpp test_sbet.cpp test_flight_log.cpp
                                           test_drone_label.cpp)
target_link_libraries(test_pointpillars_labelling PRIVATE pointpillars::labelling pointpillars::eval Catch2::Catch2)
target_compile_definitions(test_pointpillars_labelling PRIVATE LABELLING_WORK_DIR="${_labelling_work}"
                                                               DRONE_LABEL_EXE="$<TARGET_FILE:drone_label>")
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(test_pointpillars_labelling PRIVATE -Wall -Wextra)
endif()
add_dependencies(test_pointpillars_labelling drone_label)

add_test(NAME labelling_wgs84 COMMAND test_pointpillars_labelling "[wgs84]")
add_test(NAME labelling_attitude COMMAND test_pointpillars_labelling "[attitude]")
add_test(NAME labelling_sbet COMMAND test_pointpillars_labelling "[sbet]~[bad]~[interp]")
add_test(NAME labelling_sbet_bad COMMAND test_pointpillars_labelling "[sbet][bad]")
add_test(NAME labelling_interpolation COMMAND test_pointpillars_labelling "[interp]")
add_test(NAME labelling_flight_log COMMAND test_pointpillars_labelling "[flight_log]~[bad]")
add_test(NAME labelling_flight_log_bad COMMAND test_pointpillars_labelling "[flight_log][bad]")
add_test(NAME labelling_e2e COMMAND test_pointpillars_labelling "[e2e]~[refine]~[bad]")
add_test(NAME labelling_refine COMMAND test_pointpillars_labelling "[refine]")
add_test(NAME labelling_cli_bad COMMAND test_pointpillars_labelling "[e2e][bad]")
# Peer check against GeographicLib's CartConvert (Debian geographiclib-tools), where installed.
find_program(SCATTERCONV_CARTCONVERT NAMES CartConvert DOC "GeographicLib CartConvert for the WGS84 peer check")
if(SCATTERCONV_CARTCONVERT)
  target_compile_definitions(test_pointpillars_labelling PRIVATE CARTCONVERT_EXE="${SCATTERCONV_CARTCONVERT}")
  add_test(NAME labelling_geographiclib_peer COMMAND test_pointpillars_labelling "[geographiclib_peer]")
else()
  message(STATUS "CartConvert not found (apt-get install geographiclib-tools): labelling_geographiclib_peer not registered")
endif()
# The e2e tests share their work folder's scene files: run them one at a time.
set_tests_properties(labelling_e2e labelling_refine labelling_cli_bad PROPERTIES RESOURCE_LOCK labelling_work)
