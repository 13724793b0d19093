// Catch2 main of the LAS test executable (test_pointpillars_las).
#define CATCH_CONFIG_MAIN
#include <catch2/catch.hpp>
