# Tests of the digital twin (examples/digital_twin, docs/twin.md). One executable per unit,
# each one CTest test named twin_<unit>; the shared data (meshes, scan pattern) comes from
# SCATTERCONV_SHARED_DATA_DIR.
find_package(Catch2 2 REQUIRED)
if(NOT TARGET digital_twin)
  add_subdirectory(${CMAKE_CURRENT_SOURCE_DIR}/../../examples/digital_twin
                   ${CMAKE_CURRENT_BINARY_DIR}/digital_twin_library)
endif()

# Catch2's main: tests/CMakeLists.txt's scatterconv_catch_main, compiled once for all tests.

set(_twin_units sensor mesh trace twinset scene dataset augment)
foreach(unit ${_twin_units})
  add_executable(test_twin_${unit} test_${unit}.cpp $<TARGET_OBJECTS:scatterconv_catch_main>)
  target_link_libraries(test_twin_${unit} PRIVATE digital_twin Catch2::Catch2)
  target_compile_options(test_twin_${unit} PRIVATE -Wall -Wextra)
  target_compile_definitions(test_twin_${unit} PRIVATE TWIN_SHARED_DATA="${SCATTERCONV_SHARED_DATA_DIR}"
                                                       TWIN_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}/../../examples/digital_twin")
  add_test(NAME twin_${unit} COMMAND test_twin_${unit})
  # Embree's TBB worker threads keep their thread-local storage until exit; LeakSanitizer
  # reports them under ASan, a library detail and not a leak of ours.
  set_tests_properties(twin_${unit} PROPERTIES ENVIRONMENT "LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan.supp")
endforeach()
# The dataset test reads the labels with the evaluation's reader (docs/labels.md).
target_link_libraries(test_twin_dataset PRIVATE pointpillars::eval)
# drone-twin end to end, with a numpy reader of the twinset (Debian's python3 has numpy).
add_test(NAME twin_cli COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/test_cli.sh $<TARGET_FILE:drone_twin> /usr/bin/python3)
set_tests_properties(twin_cli PROPERTIES ENVIRONMENT "LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan.supp")
# The issue-10 check (docs/twin.md "Earth-frame flights"): drone-twin makes an earth-frame flight,
# drone-label (examples/pointpillars_drone/labelling) labels it, the test compares with the
# twin's own sensor-frame points and labels.
if(TARGET drone_label AND TARGET pointpillars::labelling)
  add_executable(test_twin_earth_flight test_earth_flight.cpp $<TARGET_OBJECTS:scatterconv_catch_main>)
  target_link_libraries(test_twin_earth_flight PRIVATE pointpillars::labelling pointpillars::eval pointpillars::las
                                                       Catch2::Catch2)
  target_compile_options(test_twin_earth_flight PRIVATE -Wall -Wextra)
  target_compile_definitions(test_twin_earth_flight PRIVATE
    TWIN_SHARED_DATA="${SCATTERCONV_SHARED_DATA_DIR}"
    TWIN_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}/../../examples/digital_twin"
    DRONE_TWIN_EXE="$<TARGET_FILE:drone_twin>" DRONE_LABEL_EXE="$<TARGET_FILE:drone_label>")
  add_dependencies(test_twin_earth_flight drone_twin drone_label)
  add_test(NAME twin_earth_flight COMMAND test_twin_earth_flight)
  set_tests_properties(twin_earth_flight PROPERTIES ENVIRONMENT "LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan.supp")
else()
  message(STATUS "drone_label not built: twin_earth_flight not registered")
endif()
