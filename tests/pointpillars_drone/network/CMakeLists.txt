# Tests of the detector network (examples/pointpillars_drone/network, docs/network.md).
#
# Targets: test_pointpillars_network (Catch2), test_network_cuda (network_cuda_test.cmake).
# Tests:   network_weights (loader, config and every weights-file error, on files the test
#          writes), network_parity_fixture (writes the PyTorch reference with
#          ppdrone.parity_dump --tiny), network_parity (C++ pillarizer, PFN and head outputs
#          against it; reported skipped when the python has no torch), network_cuda and
#          network_cuda_unavailable (the GPU network; skipped, 77, without / with a GPU).
if(NOT DEFINED SCATTERCONV_TORCH_PYTHON)
  set(SCATTERCONV_TORCH_PYTHON "/usr/bin/python3" CACHE FILEPATH "A python3 that has torch (Debian: python3-torch)")
endif()
find_package(Catch2 2 REQUIRED)
if(NOT TARGET pointpillars::network)
  add_subdirectory(${CMAKE_CURRENT_SOURCE_DIR}/../../../examples/pointpillars_drone/network
                   ${CMAKE_CURRENT_BINARY_DIR}/network_library)
endif()

set(_network_parity_dir ${CMAKE_CURRENT_BINARY_DIR}/parity)
add_executable(test_pointpillars_network $<TARGET_OBJECTS:scatterconv_catch_main> test_network_weights.cpp test_network_parity.cpp)
target_link_libraries(test_pointpillars_network PRIVATE pointpillars::network Catch2::Catch2)
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(test_pointpillars_network PRIVATE -Wall -Wextra)
endif()
target_compile_definitions(test_pointpillars_network PRIVATE PARITY_DIR="${_network_parity_dir}")

add_test(NAME network_weights COMMAND test_pointpillars_network "[weights]")

execute_process(COMMAND ${SCATTERCONV_TORCH_PYTHON} -c "import torch, numpy" RESULT_VARIABLE _network_no_torch
                OUTPUT_QUIET ERROR_QUIET)
if(_network_no_torch)
  message(STATUS "pointpillars network: no torch in ${SCATTERCONV_TORCH_PYTHON}; network_parity will report SKIPPED")
  add_test(NAME network_parity COMMAND ${CMAKE_COMMAND} -E echo
           "SKIPPED: ${SCATTERCONV_TORCH_PYTHON} cannot import torch and numpy (apt-get install python3-torch), so the parity fixture cannot be written")
  set_tests_properties(network_parity PROPERTIES SKIP_REGULAR_EXPRESSION "SKIPPED")
else()
  add_test(NAME network_parity_fixture
           COMMAND ${CMAKE_COMMAND} -E env PYTHONDONTWRITEBYTECODE=1
                   ${SCATTERCONV_TORCH_PYTHON} -m ppdrone.parity_dump --out ${_network_parity_dir}
                   --tiny --frames 3 --seed 7
           WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/../../../examples/pointpillars_drone/train)
  # The same random model exported by ppdrone.export with --fp16 (the F16 path of the loader).
  add_test(NAME network_parity_fixture_f16
           COMMAND ${CMAKE_COMMAND} -E env PYTHONDONTWRITEBYTECODE=1
                   ${SCATTERCONV_TORCH_PYTHON} -c
                   "from ppdrone.config import tiny_config; from ppdrone.export import export_model, random_model; export_model(random_model(tiny_config(), 7), '${_network_parity_dir}/model_f16.safetensors', fp16=True)"
           WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/../../../examples/pointpillars_drone/train)
  set_tests_properties(network_parity_fixture PROPERTIES FIXTURES_SETUP network_parity LABELS python)
  set_tests_properties(network_parity_fixture_f16 PROPERTIES FIXTURES_SETUP network_parity LABELS python
                       DEPENDS network_parity_fixture)
  add_test(NAME network_parity COMMAND test_pointpillars_network "[parity]")
  set_tests_properties(network_parity PROPERTIES FIXTURES_REQUIRED network_parity)
endif()

# The CUDA network against the CPU network (network_cuda, skipped without a GPU) and the CUDA
# path's failure without one (network_cuda_unavailable). pointpillars::detector comes from the
# examples.
if(TARGET pointpillars::detector)
  include(${CMAKE_CURRENT_SOURCE_DIR}/network_cuda_test.cmake)
  pointpillars_network_cuda_test(WORK_DIR ${CMAKE_CURRENT_BINARY_DIR}/network_cuda_work PARITY_DIR ${_network_parity_dir})
  if(TEST network_parity_fixture)
    set_tests_properties(network_cuda PROPERTIES FIXTURES_REQUIRED network_parity)
  endif()
endif()
