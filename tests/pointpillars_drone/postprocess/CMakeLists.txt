# Tests of the drone detector's post-processing (examples/pointpillars_drone/postprocess).
#
# Targets: test_pointpillars_postprocess (unit tests), test_pointpillars_postprocess_parity
#          (against ppdrone.parity_dump; needs nlohmann_json).
# Tests:   postprocess_anchors, postprocess_coder, postprocess_iou, postprocess_nms,
#          postprocess_rules, postprocess_far_score, postprocess_parity_fixture + postprocess_parity
#          (skipped when SCATTERCONV_TORCH_PYTHON has no torch, or nlohmann_json is missing).
if(NOT TARGET pointpillars::postprocess)
  add_subdirectory(${CMAKE_CURRENT_SOURCE_DIR}/../../../examples/pointpillars_drone/postprocess
                   ${CMAKE_CURRENT_BINARY_DIR}/postprocess_lib)
endif()

set(_post_warnings "")
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  set(_post_warnings -Wall -Wextra)
endif()

# Catch2's main: tests/CMakeLists.txt's scatterconv_catch_main, compiled once for all tests.

add_executable(test_pointpillars_postprocess $<TARGET_OBJECTS:scatterconv_catch_main>
               test_postprocess.cpp)
target_link_libraries(test_pointpillars_postprocess PRIVATE pointpillars::postprocess Catch2::Catch2)
target_compile_options(test_pointpillars_postprocess PRIVATE ${_post_warnings})
add_test(NAME postprocess_anchors COMMAND test_pointpillars_postprocess "[anchors]")
add_test(NAME postprocess_coder COMMAND test_pointpillars_postprocess "[coder]")
add_test(NAME postprocess_iou COMMAND test_pointpillars_postprocess "[iou]")
add_test(NAME postprocess_nms COMMAND test_pointpillars_postprocess "[nms]")
add_test(NAME postprocess_rules COMMAND test_pointpillars_postprocess "[post]")
add_test(NAME postprocess_far_score COMMAND test_pointpillars_postprocess "[far_score]")

# Parity with the PyTorch reference: the fixture runs ppdrone.parity_dump --tiny.
set(SCATTERCONV_TORCH_PYTHON "/usr/bin/python3" CACHE FILEPATH "A python3 that has torch (Debian: python3-torch)")
if(NOT TARGET nlohmann_json::nlohmann_json)
  find_package(nlohmann_json 3 QUIET)
endif()
if(NOT TARGET nlohmann_json::nlohmann_json)
  message(STATUS "pointpillars postprocess: no nlohmann_json; postprocess_parity will report SKIPPED")
  add_test(NAME postprocess_parity COMMAND ${CMAKE_COMMAND} -E echo
           "SKIPPED: nlohmann_json not found (apt-get install nlohmann-json3-dev)")
  set_tests_properties(postprocess_parity PROPERTIES SKIP_REGULAR_EXPRESSION "SKIPPED")
else()
  add_executable(test_pointpillars_postprocess_parity $<TARGET_OBJECTS:scatterconv_catch_main>
                 test_postprocess_parity.cpp)
  target_link_libraries(test_pointpillars_postprocess_parity PRIVATE pointpillars::postprocess Catch2::Catch2
                        nlohmann_json::nlohmann_json)
  target_compile_options(test_pointpillars_postprocess_parity PRIVATE ${_post_warnings})
  execute_process(COMMAND ${SCATTERCONV_TORCH_PYTHON} -c "import torch, numpy" RESULT_VARIABLE _post_torch_missing
                  OUTPUT_QUIET ERROR_QUIET)
  if(_post_torch_missing)
    message(STATUS "pointpillars postprocess: no torch in ${SCATTERCONV_TORCH_PYTHON}; postprocess_parity will report SKIPPED")
    add_test(NAME postprocess_parity COMMAND ${CMAKE_COMMAND} -E echo
             "SKIPPED: ${SCATTERCONV_TORCH_PYTHON} has no torch (apt-get install python3-torch)")
    set_tests_properties(postprocess_parity PROPERTIES SKIP_REGULAR_EXPRESSION "SKIPPED")
  else()
    set(_post_fixture ${CMAKE_CURRENT_BINARY_DIR}/parity_fixture)
    add_test(NAME postprocess_parity_fixture
             COMMAND ${SCATTERCONV_TORCH_PYTHON} -m ppdrone.parity_dump --out ${_post_fixture} --tiny --frames 3 --seed 7
             WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/../../../examples/pointpillars_drone/train)
    set_tests_properties(postprocess_parity_fixture PROPERTIES
      FIXTURES_SETUP postprocess_parity_data TIMEOUT 300 LABELS python
      ENVIRONMENT "PYTHONDONTWRITEBYTECODE=1")
    add_test(NAME postprocess_parity COMMAND test_pointpillars_postprocess_parity "[parity]")
    set_tests_properties(postprocess_parity PROPERTIES
      FIXTURES_REQUIRED postprocess_parity_data LABELS python
      ENVIRONMENT "PPDRONE_PARITY_DIR=${_post_fixture}")
  endif()
endif()
