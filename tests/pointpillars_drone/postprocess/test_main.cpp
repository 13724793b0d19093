// Catch2 main of the post-processing tests.
#define CATCH_CONFIG_MAIN
#include <catch2/catch.hpp>
