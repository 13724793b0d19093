# The detector network on the CPU: safetensors loader, config, Network (header-only).
# Target: pointpillars::network (docs/network.md).
find_package(nlohmann_json 3 REQUIRED)
add_library(pointpillars_network INTERFACE)
add_library(pointpillars::network ALIAS pointpillars_network)
target_include_directories(pointpillars_network INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(pointpillars_network INTERFACE scatterconv::scatterconv pointpillars::pillars
                                                     nlohmann_json::nlohmann_json)
