# PyTorch as an independent reference: make_cases.py writes dense PyTorch results (fixture),
# test_torch_reference compares the scatter operators with them. Skipped with a message when
# no python3 with torch is found.
set(SCATTERCONV_TORCH_PYTHON "/usr/bin/python3" CACHE FILEPATH "A python3 that has torch (Debian: python3-torch)")
execute_process(COMMAND ${SCATTERCONV_TORCH_PYTHON} -c "import torch" RESULT_VARIABLE torch_missing
                OUTPUT_QUIET ERROR_QUIET)
add_executable(test_torch_reference test_torch_reference.cpp)
target_link_libraries(test_torch_reference PRIVATE scatterconv::scatterconv Catch2::Catch2)
if(torch_missing)
  message(STATUS "scatterconv: no torch in ${SCATTERCONV_TORCH_PYTHON}; the PyTorch reference test will report SKIPPED")
  add_test(NAME test_torch_reference COMMAND ${CMAKE_COMMAND} -E echo
           "SKIPPED: ${SCATTERCONV_TORCH_PYTHON} has no torch (apt-get install python3-torch)")
  set_tests_properties(test_torch_reference PROPERTIES SKIP_REGULAR_EXPRESSION "SKIPPED")
else()
  add_test(NAME torch_reference_cases
           COMMAND ${SCATTERCONV_TORCH_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/make_cases.py
                   ${CMAKE_CURRENT_BINARY_DIR}/torch_cases.txt)
  set_tests_properties(torch_reference_cases PROPERTIES FIXTURES_SETUP torch_cases)
  add_test(NAME test_torch_reference COMMAND test_torch_reference --cases ${CMAKE_CURRENT_BINARY_DIR}/torch_cases.txt)
  set_tests_properties(test_torch_reference PROPERTIES FIXTURES_REQUIRED torch_cases)
endif()
