# The PyTorch training reference (examples/pointpillars_drone/train/): its pytest suite, run by
# CTest with a python3 that has torch (Debian: /usr/bin/python3 + python3-torch). When torch,
# numpy or pytest is missing, run_tests.py prints why and exits 77, which CTest reports as
# skipped. The same suite by hand:  /usr/bin/python3 -m pytest tests/pointpillars_drone/train -q
#   pointpillars_drone_train_pytest   everything but the data-parallel test
#   pointpillars_drone_train_ddp      2 gloo processes vs one process (test_ddp_gloo.py, ~30 s)
# Label python_only: they run no binary of this build, so scripts/test.sh's sanitizer run
# skips them (-LE 'packaging|python_only'). The python fixtures that write inputs for C++
# tests (network_parity_fixture, ...) are not python_only: their C++ tests need them.
set(SCATTERCONV_TORCH_PYTHON "/usr/bin/python3" CACHE FILEPATH "A python3 that has torch (Debian: python3-torch)")
add_test(NAME pointpillars_drone_train_pytest
         COMMAND ${SCATTERCONV_TORCH_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/run_tests.py
                 --ignore=${CMAKE_CURRENT_SOURCE_DIR}/test_ddp_gloo.py
         WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
add_test(NAME pointpillars_drone_train_ddp
         COMMAND ${SCATTERCONV_TORCH_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/run_tests.py
                 ${CMAKE_CURRENT_SOURCE_DIR}/test_ddp_gloo.py
         WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
set_tests_properties(pointpillars_drone_train_pytest pointpillars_drone_train_ddp PROPERTIES
  SKIP_RETURN_CODE 77
  TIMEOUT 600
  LABELS "python;training;python_only")
# No __pycache__ in the source tree; the DDP test's 2 processes get one torch thread each.
set_tests_properties(pointpillars_drone_train_pytest PROPERTIES ENVIRONMENT "PYTHONDONTWRITEBYTECODE=1")
set_tests_properties(pointpillars_drone_train_ddp PROPERTIES ENVIRONMENT "PYTHONDONTWRITEBYTECODE=1;OMP_NUM_THREADS=1")
