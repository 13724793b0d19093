// The las-info program: --help, text and --json output on simple.las, and a bad file.
#include "las_test_util.hpp"

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <sys/wait.h>

#ifndef LAS_INFO_EXE
#error "LAS_INFO_EXE must name the las-info program"
#endif

using namespace las_test;

namespace {

struct Run {
    int status;
    std::string out;
};

// Runs las-info with `args`, stdout and stderr together.
Run las_info(const std::string& args) {
    const std::string cmd = std::string("\"") + LAS_INFO_EXE + "\" " + args + " 2>&1";
    std::FILE* p = popen(cmd.c_str(), "r");
    REQUIRE(p != nullptr);
    std::string out;
    char buf[4096];
    while (std::size_t n = std::fread(buf, 1, sizeof buf, p)) out.append(buf, n);
    const int st = pclose(p);
    return {WIFEXITED(st) ? WEXITSTATUS(st) : -1, out};
}

}  // namespace

TEST_CASE("las-info --help", "[las_info]") {
    const Run r = las_info("--help");
    CHECK(r.status == 0);
    CHECK_THAT(r.out, Catch::Contains("usage: las-info [--json] FILE"));
    CHECK(las_info("").status == 2);
    CHECK(las_info("--bogus x").status == 2);
}

TEST_CASE("las-info prints the header and the field ranges", "[las_info]") {
    const Run r = las_info("\"" + data("simple.las") + "\"");
    REQUIRE(r.status == 0);
    CHECK_THAT(r.out, Catch::Contains("LAS 1.2, point format 3, 34-byte records (0 extra bytes), 1065 points"));
    CHECK_THAT(r.out, Catch::Contains("points by return     925 114 21 5 0"));
    CHECK_THAT(r.out, Catch::Contains("63561985") && Catch::Contains("63898255"));
}

TEST_CASE("las-info --json", "[las_info]") {
    const Run r = las_info("--json \"" + data("simple.las") + "\"");
    REQUIRE(r.status == 0);
    const auto j = nlohmann::json::parse(r.out);
    CHECK(j["header"]["point_count"] == 1065);
    CHECK(j["header"]["version"] == "1.2");
    CHECK(j["header"]["point_data_end"] == 36437);
    CHECK(j["header"]["scale"][0] == 0.01);
    CHECK(j["summary"]["num_points"] == 1065);
    CHECK(j["summary"]["classification_counts"]["1"] == 789);
    CHECK(j["summary"]["classification_counts"]["2"] == 276);
    CHECK(j["summary"]["dimensions"]["X"]["max"] == 63898255);
    CHECK(j["summary"]["dimensions"]["intensity"]["max"] == 254);
    CHECK(j["summary"]["dimensions"]["red"]["min"] == 39);
    CHECK(j["summary"]["dimensions"]["point_source_id"]["max"] == 7334);
    CHECK(j["summary"]["dimensions"]["scan_angle_raw"]["min"] == -19);
    CHECK(j["summary"]["return_number_counts"]["1"] == 925);
    CHECK(j["vlrs"].empty());

    const Run p = las_info("--json \"" + data("permutations/1.0_1.las") + "\"");
    REQUIRE(p.status == 0);
    const auto k = nlohmann::json::parse(p.out);
    CHECK(k["vlrs"].size() == 3);
    CHECK(k["vlrs"][2]["user_id"] == "liblas");
    CHECK(k["summary"]["dimensions"]["gps_time"]["min"] == 1205902800.0);
    CHECK_FALSE(k["summary"]["dimensions"].contains("red"));
}

TEST_CASE("las-info on a bad file exits 1 with the reader's message", "[las_info]") {
    TempDir tmp;
    auto b = slurp(data("simple.las"));
    b[104] = 0x83;
    spit(tmp.file("x.laz"), b);
    const Run r = las_info("\"" + tmp.file("x.laz") + "\"");
    CHECK(r.status == 1);
    CHECK_THAT(r.out, Catch::Contains("has the LAZ compression bit set at byte 104: LAZ is not supported"));
    const Run m = las_info("\"" + tmp.file("missing.las") + "\"");
    CHECK(m.status == 1);
    CHECK_THAT(m.out, Catch::Contains("cannot be opened"));
}
