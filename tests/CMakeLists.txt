find_package(Catch2 2 REQUIRED)

# One executable per unit; each is one CTest test.
function(scatterconv_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE scatterconv::scatterconv Catch2::Catch2)
  target_compile_options(${name} PRIVATE -Wall -Wextra)
  add_test(NAME ${name} COMMAND ${name})
endfunction()

# Catch2's main, compiled once for every test executable of the project (the subfolders link
# it too): under ASan one compile of it takes minutes on the CI machine.
add_library(scatterconv_catch_main OBJECT catch_main.cpp)
target_link_libraries(scatterconv_catch_main PUBLIC Catch2::Catch2)

foreach(unit sparse_conv_cpu site_index dense_im2col convert_concat weights bad_input determinism)
  scatterconv_test(test_${unit} test_${unit}.cpp $<TARGET_OBJECTS:scatterconv_catch_main>)
endforeach()

# The README's usage example, cut out of README.md at configure time, must compile and run.
file(READ ${PROJECT_SOURCE_DIR}/README.md readme)
string(REGEX MATCH "<!-- usage-example -->[^`]*```cpp\n(.*)```[^`]*<!-- /usage-example -->" _ "${readme}")
if(NOT CMAKE_MATCH_1)
  message(FATAL_ERROR "README.md has no usage example between <!-- usage-example --> markers")
endif()
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/readme_example.cpp "${CMAKE_MATCH_1}")
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/README.md)
add_executable(readme_example ${CMAKE_CURRENT_BINARY_DIR}/readme_example.cpp)
target_link_libraries(readme_example PRIVATE scatterconv::scatterconv)
add_test(NAME readme_example COMMAND readme_example)

# The library used from another project, installed (find_package) and in-tree (add_subdirectory).
add_test(NAME consumer_find_package
  COMMAND ${CMAKE_COMMAND} -DMODE=find_package -DSOURCE=${PROJECT_SOURCE_DIR}
          -DWORK=${CMAKE_CURRENT_BINARY_DIR}/consumer_find_package -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run.cmake)
add_test(NAME consumer_add_subdirectory
  COMMAND ${CMAKE_COMMAND} -DMODE=add_subdirectory -DSOURCE=${PROJECT_SOURCE_DIR}
          -DWORK=${CMAKE_CURRENT_BINARY_DIR}/consumer_add_subdirectory -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run.cmake)
set_tests_properties(consumer_find_package consumer_add_subdirectory PROPERTIES LABELS packaging)

add_subdirectory(torch_reference)
if(SCATTERCONV_BUILD_EXAMPLES)
  add_subdirectory(pointpillars_drone)
  add_subdirectory(digital_twin)
endif()

if(TARGET scatterconv::cuda)
  add_subdirectory(cuda)
endif()
