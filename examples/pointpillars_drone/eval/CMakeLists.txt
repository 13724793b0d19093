# Evaluation of the drone detector: label / detection readers (JSON lines, docs/labels.md),
# greedy 3D-IoU matching, precision / recall / F1 overall, by range and by altitude layer
# (docs/evaluation.md), and the drone-eval tool.
#
# Targets: pointpillars_eval (INTERFACE, header-only), alias pointpillars::eval;
#          drone_eval (executable drone-eval).
if(NOT TARGET nlohmann_json::nlohmann_json)
  find_package(nlohmann_json 3 REQUIRED)
endif()

add_library(pointpillars_eval INTERFACE)
add_library(pointpillars::eval ALIAS pointpillars_eval)
target_include_directories(pointpillars_eval INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_compile_features(pointpillars_eval INTERFACE cxx_std_17)
target_link_libraries(pointpillars_eval INTERFACE pointpillars::postprocess nlohmann_json::nlohmann_json)

add_executable(drone_eval drone_eval.cpp)
set_target_properties(drone_eval PROPERTIES OUTPUT_NAME drone-eval)
target_link_libraries(drone_eval PRIVATE pointpillars::eval)
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(drone_eval PRIVATE -Wall -Wextra)
endif()
