# Tests of the drone detector's evaluation (examples/pointpillars_drone/eval, docs/evaluation.md).
#
# Targets: test_pointpillars_eval (library unit tests), test_drone_eval_cli (runs drone-eval).
# Tests:   eval_records, eval_bad_input, eval_matching, eval_hard_cases, eval_bins, eval_empty,
#          eval_report, eval_config, drone_eval_cli.
if(NOT TARGET pointpillars::eval)
  if(NOT TARGET pointpillars::postprocess)
    add_subdirectory(${CMAKE_CURRENT_SOURCE_DIR}/../../../examples/pointpillars_drone/postprocess
                     ${CMAKE_CURRENT_BINARY_DIR}/postprocess_lib)
  endif()
  add_subdirectory(${CMAKE_CURRENT_SOURCE_DIR}/../../../examples/pointpillars_drone/eval
                   ${CMAKE_CURRENT_BINARY_DIR}/eval_lib)
endif()

if(NOT TARGET nlohmann_json::nlohmann_json)
  find_package(nlohmann_json 3 REQUIRED)
endif()

set(_eval_warnings "")
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  set(_eval_warnings -Wall -Wextra)
endif()

# Catch2's main: tests/CMakeLists.txt's scatterconv_catch_main, compiled once for all tests.

add_executable(test_pointpillars_eval $<TARGET_OBJECTS:scatterconv_catch_main> test_eval.cpp)
target_link_libraries(test_pointpillars_eval PRIVATE pointpillars::eval Catch2::Catch2)
target_compile_options(test_pointpillars_eval PRIVATE ${_eval_warnings})
add_test(NAME eval_records COMMAND test_pointpillars_eval "[records]")
add_test(NAME eval_bad_input COMMAND test_pointpillars_eval "[bad]")
add_test(NAME eval_matching COMMAND test_pointpillars_eval "[match]")
add_test(NAME eval_hard_cases COMMAND test_pointpillars_eval "[hard]")
add_test(NAME eval_bins COMMAND test_pointpillars_eval "[bins]")
add_test(NAME eval_empty COMMAND test_pointpillars_eval "[empty]")
add_test(NAME eval_report COMMAND test_pointpillars_eval "[report]")
add_test(NAME eval_config COMMAND test_pointpillars_eval "[config]")

add_executable(test_drone_eval_cli $<TARGET_OBJECTS:scatterconv_catch_main> test_drone_eval_cli.cpp)
target_link_libraries(test_drone_eval_cli PRIVATE nlohmann_json::nlohmann_json Catch2::Catch2)
target_compile_options(test_drone_eval_cli PRIVATE ${_eval_warnings})
target_compile_definitions(test_drone_eval_cli PRIVATE DRONE_EVAL_EXE="$<TARGET_FILE:drone_eval>")
add_dependencies(test_drone_eval_cli drone_eval)
add_test(NAME drone_eval_cli COMMAND test_drone_eval_cli "[cli]")
