# Tests of the PointPillars drone example's LAS reader/writer and las-info.
#
# Targets:  test_pointpillars_las and test_las_info (Catch2, main in the object library
#           scatterconv_catch_main of tests/CMakeLists.txt), las_peer_tool (helper of the laspy check),
#           fuzz_las_reader (libFuzzer, only with SCATTERCONV_BUILD_FUZZERS=ON and clang).
# Tests:    las_reader, las_formats, las_writer, las_bad_input, las_fuzz_corpus, las_info,
#           las_laspy_peer_check (skipped, exit 77, when laspy is not importable),
#           las_fuzz (only with SCATTERCONV_BUILD_FUZZERS=ON).

# The shared test data lives beside the repository: ../shared/data from its root.
if(NOT DEFINED SCATTERCONV_SHARED_DATA_DIR)
  set(SCATTERCONV_SHARED_DATA_DIR "${CMAKE_SOURCE_DIR}/../shared/data" CACHE PATH
      "Folder of the shared test data (../shared/data from the repository root)")
endif()
set(_las_data "${SCATTERCONV_SHARED_DATA_DIR}/las")
if(NOT EXISTS "${_las_data}/simple.las")
  message(WARNING "LAS test data not found at ${_las_data}: the LAS tests will fail "
                  "(set SCATTERCONV_SHARED_DATA_DIR)")
endif()

# The library target comes from the examples; add it here when the examples are off.
if(NOT TARGET pointpillars_las)
  add_subdirectory(${CMAKE_CURRENT_SOURCE_DIR}/../../examples/pointpillars_drone/las
                   ${CMAKE_CURRENT_BINARY_DIR}/las_library)
endif()

find_package(Catch2 2 REQUIRED)

set(_las_warnings "")
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  set(_las_warnings -Wall -Wextra)
endif()

# Catch2's main is tests/CMakeLists.txt's scatterconv_catch_main, compiled once for every test
# executable (under ASan it is the slowest file of the build).

add_executable(test_pointpillars_las
  $<TARGET_OBJECTS:scatterconv_catch_main>
  test_las_reader.cpp
  test_las_formats.cpp
  test_las_writer.cpp
  test_las_bad_input.cpp
  test_las_fuzz_corpus.cpp)
target_link_libraries(test_pointpillars_las PRIVATE pointpillars_las Catch2::Catch2)
target_compile_options(test_pointpillars_las PRIVATE ${_las_warnings})
target_compile_definitions(test_pointpillars_las PRIVATE
  LAS_TEST_DATA_DIR="${_las_data}"
  LAS_FUZZ_CORPUS_DIR="${CMAKE_CURRENT_SOURCE_DIR}/fuzz_corpus")

# One executable, one ctest entry per unit (Catch2 tags).
add_test(NAME las_reader COMMAND test_pointpillars_las "[reader]")
add_test(NAME las_formats COMMAND test_pointpillars_las "[formats]")
add_test(NAME las_writer COMMAND test_pointpillars_las "[writer]")
add_test(NAME las_bad_input COMMAND test_pointpillars_las "[bad]")
add_test(NAME las_fuzz_corpus COMMAND test_pointpillars_las "[fuzz_corpus]")

if(TARGET las_info)
  find_package(nlohmann_json 3 REQUIRED)
  add_executable(test_las_info $<TARGET_OBJECTS:scatterconv_catch_main> test_las_info.cpp)
  target_link_libraries(test_las_info PRIVATE pointpillars_las Catch2::Catch2 nlohmann_json::nlohmann_json)
  target_compile_options(test_las_info PRIVATE ${_las_warnings})
  target_compile_definitions(test_las_info PRIVATE
    LAS_TEST_DATA_DIR="${_las_data}"
    LAS_INFO_EXE="$<TARGET_FILE:las_info>")
  add_dependencies(test_las_info las_info)
  add_test(NAME las_info COMMAND test_las_info)

  # Peer check against laspy (PyPI). The python3 first on PATH, with laspy and numpy installed
  # by pip; the script exits 77 (skipped) when it cannot import them.
  add_executable(las_peer_tool las_peer_tool.cpp)
  target_link_libraries(las_peer_tool PRIVATE pointpillars_las)
  target_compile_options(las_peer_tool PRIVATE ${_las_warnings})
  find_program(SCATTERCONV_PYTHON3 NAMES python3 DOC "python3 for the laspy peer check")
  if(SCATTERCONV_PYTHON3)
    add_test(NAME las_laspy_peer_check
             COMMAND ${SCATTERCONV_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/laspy_peer_check.py
                     --tool $<TARGET_FILE:las_peer_tool>
                     --info $<TARGET_FILE:las_info>
                     --data ${_las_data}
                     --work ${CMAKE_CURRENT_BINARY_DIR}/laspy_peer_work)
    set_tests_properties(las_laspy_peer_check PROPERTIES SKIP_RETURN_CODE 77)
  else()
    message(STATUS "python3 not found: las_laspy_peer_check is not registered")
  endif()
endif()

# libFuzzer target for the reader. clang only (-fsanitize=fuzzer). The reader's sources are
# compiled into it with the sanitizers and coverage instrumentation, not linked from the
# uninstrumented library.
option(SCATTERCONV_BUILD_FUZZERS "Build the libFuzzer targets (clang only)" OFF)
set(SCATTERCONV_FUZZ_SECONDS 60 CACHE STRING "How long the las_fuzz test fuzzes the LAS reader")
if(SCATTERCONV_BUILD_FUZZERS)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(WARNING "SCATTERCONV_BUILD_FUZZERS needs clang; fuzz_las_reader is not built")
  else()
    set(_las_src ${CMAKE_CURRENT_SOURCE_DIR}/../../examples/pointpillars_drone/las)
    add_executable(fuzz_las_reader fuzz_las_reader.cpp
      ${_las_src}/src/types.cpp ${_las_src}/src/reader.cpp ${_las_src}/src/summary.cpp)
    target_include_directories(fuzz_las_reader PRIVATE ${_las_src}/include)
    target_compile_features(fuzz_las_reader PRIVATE cxx_std_17)
    target_compile_options(fuzz_las_reader PRIVATE -g -O1 -fno-omit-frame-pointer
      -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all ${_las_warnings})
    target_link_options(fuzz_las_reader PRIVATE -fsanitize=fuzzer,address,undefined)
    add_test(NAME las_fuzz
             COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_fuzz.sh ${SCATTERCONV_FUZZ_SECONDS}
                     ${CMAKE_CURRENT_BINARY_DIR}/fuzz_work)
    set_tests_properties(las_fuzz PROPERTIES
      ENVIRONMENT "FUZZ_BINARY=$<TARGET_FILE:fuzz_las_reader>;SCATTERCONV_SHARED_DATA_DIR=${SCATTERCONV_SHARED_DATA_DIR}"
      TIMEOUT 1800)
  endif()
endif()

# Frames and pillars of the detector's data path.
add_executable(test_pointpillars_data $<TARGET_OBJECTS:scatterconv_catch_main>
  test_frame_splitter.cpp test_las_frames.cpp test_pillarizer.cpp)
if(NOT TARGET pointpillars::pillars)
  message(FATAL_ERROR "tests/pointpillars_drone needs the examples (SCATTERCONV_BUILD_EXAMPLES=ON)")
endif()
target_link_libraries(test_pointpillars_data PRIVATE pointpillars::pillars Catch2::Catch2)
target_compile_options(test_pointpillars_data PRIVATE ${_las_warnings})
target_compile_definitions(test_pointpillars_data PRIVATE LAS_TEST_DATA_DIR="${_las_data}")
add_test(NAME frame_splitter COMMAND test_pointpillars_data "[frames]")
add_test(NAME las_frames COMMAND test_pointpillars_data "[las_frames]")
add_test(NAME pillarizer COMMAND test_pointpillars_data "[pillars]")

# The CUDA pillarizer against the CPU one; built wherever nvcc is, skipped (77) without a GPU.
if(TARGET scatterconv::cuda)
  enable_language(CUDA)
  add_executable(test_pillarizer_cuda test_pillarizer_cuda.cu)
  target_link_libraries(test_pillarizer_cuda PRIVATE pointpillars::pillars scatterconv::cuda Catch2::Catch2)
  target_compile_features(test_pillarizer_cuda PRIVATE cxx_std_17 cuda_std_17)
  target_compile_options(test_pillarizer_cuda PRIVATE $<$<COMPILE_LANGUAGE:CUDA>:-diag-suppress=20012,20013,20015>)
  add_test(NAME pillarizer_cuda COMMAND test_pillarizer_cuda)
  set_tests_properties(pillarizer_cuda PROPERTIES SKIP_RETURN_CODE 77 LABELS cuda)
endif()

# The PyTorch training reference's tests (pytest through CTest).
add_subdirectory(train)

# Post-processing (anchors, decode, IoU, NMS) and its parity with the PyTorch reference.
add_subdirectory(postprocess)

# The evaluation tool.
add_subdirectory(eval)

# Tracking, the separation monitor, the TCP ground link and drone-ground (docs/tracking.md).
add_subdirectory(tracking)

# The network: weights-file checks and parity of the head outputs with the PyTorch reference.
add_subdirectory(network)

# The altitude refinement after NMS (detector/refine_altitude.hpp).
add_executable(test_refine_altitude $<TARGET_OBJECTS:scatterconv_catch_main> test_refine_altitude.cpp)
target_link_libraries(test_refine_altitude PRIVATE pointpillars::detector Catch2::Catch2)
target_compile_options(test_refine_altitude PRIVATE ${_las_warnings})
add_test(NAME refine_altitude COMMAND test_refine_altitude "[refine_altitude]")

# drone-detect end to end on the network parity fixture's frames and random model.
execute_process(COMMAND ${SCATTERCONV_TORCH_PYTHON} -c "import torch, numpy" RESULT_VARIABLE _detect_no_torch
                OUTPUT_QUIET ERROR_QUIET)
if(TARGET drone_detect AND NOT _detect_no_torch)
  set(_detect_work ${CMAKE_CURRENT_BINARY_DIR}/drone_detect_work)
  file(MAKE_DIRECTORY ${_detect_work})
  add_executable(test_drone_detect $<TARGET_OBJECTS:scatterconv_catch_main> test_drone_detect.cpp)
  target_link_libraries(test_drone_detect PRIVATE pointpillars::detector Catch2::Catch2)
  target_compile_options(test_drone_detect PRIVATE ${_las_warnings})
  target_compile_definitions(test_drone_detect PRIVATE
    PARITY_DIR="${CMAKE_CURRENT_BINARY_DIR}/network/parity" DETECT_WORK_DIR="${_detect_work}"
    DRONE_DETECT_EXE="$<TARGET_FILE:drone_detect>")
  add_dependencies(test_drone_detect drone_detect)
  add_test(NAME drone_detect COMMAND test_drone_detect "[drone_detect]")
  set_tests_properties(drone_detect PROPERTIES FIXTURES_REQUIRED network_parity)
endif()

# Labelling of real flights: SBET, WGS84, flight logs, drone-label end to end.
add_subdirectory(labelling)

# The model evaluation's helpers (examples/pointpillars_drone/model_eval, docs/model.md), run
# by the python3 first on PATH (standard library only) against the drone-eval executable.
find_program(SCATTERCONV_PYTHON3 NAMES python3 DOC "python3 for the laspy peer check")
if(TARGET drone_eval AND SCATTERCONV_PYTHON3)
  foreach(_case iou matching merge report variants cross_frame)
    add_test(NAME model_eval_${_case}
             COMMAND ${SCATTERCONV_PYTHON3}
                     ${CMAKE_CURRENT_SOURCE_DIR}/../../examples/pointpillars_drone/model_eval/test_model_eval.py
                     ${_case} --drone-eval $<TARGET_FILE:drone_eval>
                     --work ${CMAKE_CURRENT_BINARY_DIR}/model_eval_work/${_case})
  endforeach()
endif()
