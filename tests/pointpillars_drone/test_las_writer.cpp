// The writer: LAS 1.2 format 3 and LAS 1.4 format 6 round trips, header fields, errors.
#include "las_test_util.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

using namespace las_test;

namespace {

las::WriterOptions same_quantization(const las::Header& h, las::WriteFormat format) {
    las::WriterOptions o;
    o.format = format;
    o.scale = h.scale;
    o.offset = h.offset;
    o.creation_day = 100;
    o.creation_year = 2024;
    o.system_identifier = "round trip";
    return o;
}

// Synthetic drone-scene points: doubles that are not on any grid, every field set.
std::vector<las::Point> synthetic(std::size_t n, unsigned seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> ux(0, 80.64), uy(-40.32, 40.32), uz(-10.5, 10.5);
    std::vector<las::Point> pts(n);
    for (std::size_t i = 0; i < n; ++i) {
        las::Point& p = pts[i];
        p.x = ux(rng);
        p.y = uy(rng);
        p.z = uz(rng);
        p.gps_time = 1.7e9 + double(i) * 1e-5;
        p.intensity = std::uint16_t(rng());
        p.number_of_returns = std::uint8_t(1 + rng() % 7);
        p.return_number = std::uint8_t(1 + rng() % p.number_of_returns);
        p.classification = std::uint8_t(rng() % 32);
        p.classification_flags = std::uint8_t(rng() % 8);
        p.scan_direction_flag = std::uint8_t(rng() % 2);
        p.edge_of_flight_line = std::uint8_t(rng() % 2);
        p.scan_angle = float(int(rng() % 181) - 90);
        p.user_data = std::uint8_t(rng());
        p.point_source_id = std::uint16_t(rng());
        p.red = std::uint16_t(rng());
        p.green = std::uint16_t(rng());
        p.blue = std::uint16_t(rng());
    }
    return pts;
}

std::vector<std::uint8_t> point_bytes(const std::string& path) {
    las::Reader r(path);
    std::vector<std::uint8_t> raw;
    r.read_raw(raw, std::numeric_limits<std::size_t>::max());
    return raw;
}

}  // namespace

TEST_CASE("simple.las rewritten as 1.2 format 3 is byte-identical in its points", "[writer]") {
    TempDir tmp;
    las::Reader in(data("simple.las"));
    const las::Header src = in.header();
    const std::vector<las::Point> pts = read_all(in);
    const std::string out = tmp.file("simple_f3.las");
    {
        las::Writer w(out, same_quantization(src, las::WriteFormat::Las12Format3));
        // Several batches, crossing the writer's buffer more than once.
        for (std::size_t i = 0; i < pts.size(); i += 100)
            w.write(pts.data() + i, std::min<std::size_t>(100, pts.size() - i));
        w.close();
        CHECK(w.points_written() == 1065);
    }
    CHECK(point_bytes(out) == point_bytes(data("simple.las")));

    las::Reader back(out);
    const las::Header& h = back.header();
    CHECK(h.version_minor == 2);
    CHECK(h.point_format == 3);
    CHECK(h.point_record_length == 34);
    CHECK(h.header_size == 227);
    CHECK(h.offset_to_point_data == 227);
    CHECK(h.point_count == 1065);
    CHECK(h.legacy_point_count == 1065);
    CHECK(h.points_by_return == src.points_by_return);
    CHECK(h.scale == src.scale);
    CHECK(h.offset == src.offset);
    CHECK(h.min == src.min);
    CHECK(h.max == src.max);
    CHECK(h.system_identifier == "round trip");
    CHECK(h.generating_software == "scatterconv las writer");
    CHECK(h.creation_day == 100);
    CHECK(h.creation_year == 2024);
    CHECK(h.global_encoding == 0);
    CHECK(back.file_size() == 36437);
    const std::vector<las::Point> again = read_all(back);
    REQUIRE(again.size() == pts.size());
    for (std::size_t i = 0; i < pts.size(); ++i) {
        INFO("point " << i);
        LAS_REQUIRE_SAME_POINT(again[i], pts[i]);
    }
}

TEST_CASE("simple.las rewritten as 1.4 format 6 keeps every field format 6 has", "[writer]") {
    TempDir tmp;
    las::Reader in(data("simple.las"));
    const las::Header src = in.header();
    const std::vector<las::Point> pts = read_all(in);
    const std::string out = tmp.file("simple_f6.las");
    las::write_file(out, pts, same_quantization(src, las::WriteFormat::Las14Format6));

    las::Reader back(out);
    const las::Header& h = back.header();
    CHECK(h.version_minor == 4);
    CHECK(h.point_format == 6);
    CHECK(h.point_record_length == 30);
    CHECK(h.header_size == 375);
    CHECK(h.offset_to_point_data == 375);
    CHECK(h.point_count == 1065);
    CHECK(h.legacy_point_count == 0);  // 1.4 with format 6: the legacy fields stay 0
    for (auto c : h.legacy_points_by_return) CHECK(c == 0);
    CHECK(h.points_by_return == src.points_by_return);
    CHECK(h.global_encoding == 0x10);
    CHECK(h.min == src.min);
    CHECK(h.max == src.max);
    CHECK(h.number_of_evlrs == 0);
    CHECK(back.file_size() == 375 + 1065 * 30);
    const std::vector<las::Point> got = read_all(back);
    REQUIRE(got.size() == pts.size());
    for (std::size_t i = 0; i < pts.size(); ++i) {
        INFO("point " << i);
        const las::Point &a = got[i], &b = pts[i];
        REQUIRE(a.X == b.X);
        REQUIRE(a.Y == b.Y);
        REQUIRE(a.Z == b.Z);
        REQUIRE(a.x == b.x);
        REQUIRE(a.y == b.y);
        REQUIRE(a.z == b.z);
        REQUIRE(a.gps_time == b.gps_time);
        REQUIRE(a.intensity == b.intensity);
        REQUIRE(a.return_number == b.return_number);
        REQUIRE(a.number_of_returns == b.number_of_returns);
        REQUIRE(a.classification == b.classification);
        REQUIRE(a.classification_flags == b.classification_flags);
        REQUIRE(a.scan_direction_flag == b.scan_direction_flag);
        REQUIRE(a.edge_of_flight_line == b.edge_of_flight_line);
        REQUIRE(a.user_data == b.user_data);
        REQUIRE(a.point_source_id == b.point_source_id);
        // Whole degrees in 0.006-degree steps: within half a step.
        REQUIRE(std::abs(a.scan_angle - b.scan_angle) <= 0.003f);
        REQUIRE(a.red == 0);  // format 6 has no colour
        REQUIRE(a.fields == (las::kExtended | las::kHasGpsTime));
    }

    // Written again from what was read, the file is the same byte for byte.
    const std::string out2 = tmp.file("simple_f6_again.las");
    las::write_file(out2, got, same_quantization(h, las::WriteFormat::Las14Format6));
    CHECK(slurp(out2) == slurp(out));
}

TEST_CASE("automatic scale and offset: quantized to the resolution, stable on re-write", "[writer]") {
    TempDir tmp;
    for (las::WriteFormat f : {las::WriteFormat::Las12Format3, las::WriteFormat::Las14Format6}) {
        const std::vector<las::Point> pts = synthetic(5000, 7);
        const std::string a = tmp.file("auto_a.las"), b = tmp.file("auto_b.las");
        las::WriterOptions o;
        o.format = f;
        o.creation_day = 1;
        o.creation_year = 2025;
        las::write_file(a, pts, o);
        las::Reader r(a);
        const las::Header h = r.header();
        for (int ax = 0; ax < 3; ++ax) CHECK(h.scale[ax] == 0.001);
        CHECK(h.offset[0] == std::floor(0.0 + h.min[0]));
        const std::vector<las::Point> got = read_all(r);
        REQUIRE(got.size() == pts.size());
        for (std::size_t i = 0; i < pts.size(); ++i) {
            INFO("point " << i);
            REQUIRE(got[i].X == std::int32_t(std::nearbyint((pts[i].x - h.offset[0]) / h.scale[0])));
            REQUIRE(std::abs(got[i].x - pts[i].x) <= 0.0005 + 1e-12);
            REQUIRE(std::abs(got[i].y - pts[i].y) <= 0.0005 + 1e-12);
            REQUIRE(std::abs(got[i].z - pts[i].z) <= 0.0005 + 1e-12);
            REQUIRE(got[i].gps_time == pts[i].gps_time);
            REQUIRE(got[i].intensity == pts[i].intensity);
            REQUIRE(got[i].classification == pts[i].classification);
        }
        // The header bounds are the extremes of the decoded points.
        const las::Summary s = [&] {
            las::Reader rr(a);
            return las::summarize(rr);
        }();
        CHECK(h.min[0] == s.x.min);
        CHECK(h.max[0] == s.x.max);
        CHECK(h.min[1] == s.y.min);
        CHECK(h.max[1] == s.y.max);
        CHECK(h.min[2] == s.z.min);
        CHECK(h.max[2] == s.z.max);
        for (unsigned k = 1; k <= 7; ++k)
            if (k <= 5 || f == las::WriteFormat::Las14Format6)
                CHECK(h.points_by_return[k - 1] == s.return_counts[k]);

        // Re-written with the same quantization, from the doubles: identical file.
        las::WriterOptions same = o;
        same.scale = h.scale;
        same.offset = h.offset;
        las::write_file(b, got, same);
        CHECK(slurp(b) == slurp(a));
        // And from the raw integers.
        same.use_raw_xyz = true;
        las::write_file(b, got, same);
        CHECK(slurp(b) == slurp(a));
    }
}

TEST_CASE("a streaming writer picks its quantization from the first batch", "[writer]") {
    TempDir tmp;
    las::WriterOptions o;
    o.format = las::WriteFormat::Las14Format6;
    las::Writer w(tmp.file("stream.las"), o);
    std::vector<las::Point> first = synthetic(10, 1);
    w.write(first);
    CHECK(w.scale()[0] == 0.001);
    las::Point far = first[0];
    far.x = 1e9;  // 1e12 mm from the offset: outside int32
    try {
        w.write(far);
        FAIL("expected an error");
    } catch (const las::Error& e) {
        CHECK(std::string(e.what()).find("point 10") != std::string::npos);
        CHECK(std::string(e.what()).find("does not fit int32") != std::string::npos);
        CHECK(e.byte_offset() == 375 + 10 * 30);
    }
    w.write(first);  // the writer is still usable
    w.close();
    CHECK(las::Reader(tmp.file("stream.las")).header().point_count == 20);
}

TEST_CASE("values a format cannot hold are errors, not silent truncation", "[writer]") {
    TempDir tmp;
    las::WriterOptions o3;
    o3.format = las::WriteFormat::Las12Format3;
    o3.scale = std::array<double, 3>{0.01, 0.01, 0.01};
    o3.offset = std::array<double, 3>{0, 0, 0};
    las::Writer w(tmp.file("bad.las"), o3);
    las::Point p;
    p.classification = 40;
    CHECK_THROWS_WITH(w.write(p), Catch::Contains("classification 40 does not fit point format 3"));
    p.classification = 2;
    p.return_number = 9;
    CHECK_THROWS_WITH(w.write(p), Catch::Contains("return 9 of 0 does not fit point format 3"));
    p.return_number = 1;
    p.x = std::numeric_limits<double>::quiet_NaN();
    CHECK_THROWS_AS(w.write(p), las::Error);
    p.x = 0;
    p.scan_angle = 200;
    CHECK_THROWS_WITH(w.write(p), Catch::Contains("scan angle 200"));
    w.close();

    las::WriterOptions both;
    both.scale = std::array<double, 3>{0.01, 0.01, 0.01};
    CHECK_THROWS_WITH(las::Writer(tmp.file("x.las"), both), Catch::Contains("both scale and offset"));
    CHECK_THROWS_WITH(las::Writer(tmp.file("no_such_dir/x.las"), o3), Catch::Contains("cannot be created"));
    std::vector<las::Point> nan(1);
    nan[0].z = std::numeric_limits<double>::infinity();
    CHECK_THROWS_WITH(las::write_file(tmp.file("y.las"), nan, las::WriterOptions{}),
                      Catch::Contains("non-finite"));
}

TEST_CASE("format 6 keeps 4-bit returns, 8-bit classes, channel and overlap", "[writer]") {
    TempDir tmp;
    las::Point p;
    p.x = 1.5;
    p.y = -2.25;
    p.z = 3.125;
    p.return_number = 15;
    p.number_of_returns = 15;
    p.classification = 255;
    p.classification_flags = las::kOverlap | las::kKeyPoint;
    p.scanner_channel = 3;
    p.scan_angle = -29.994f;
    p.gps_time = 1234.5;
    las::WriterOptions o;
    o.format = las::WriteFormat::Las14Format6;
    o.scale = std::array<double, 3>{0.001, 0.001, 0.001};
    o.offset = std::array<double, 3>{0, 0, 0};
    o.vlrs.push_back({"scatterconv", 1, "simulator settings", {1, 2, 3}});
    las::write_file(tmp.file("f6.las"), {p}, o);
    las::Reader r(tmp.file("f6.las"));
    REQUIRE(r.header().vlrs.size() == 1);
    CHECK(r.header().vlrs[0].user_id == "scatterconv");
    CHECK(r.header().vlrs[0].description == "simulator settings");
    CHECK(r.header().vlrs[0].record_length == 3);
    CHECK(r.header().offset_to_point_data == 375 + 54 + 3);
    CHECK(r.header().points_by_return[14] == 1);
    const auto got = read_all(r);
    REQUIRE(got.size() == 1);
    CHECK(got[0].return_number == 15);
    CHECK(got[0].number_of_returns == 15);
    CHECK(got[0].classification == 255);
    CHECK(got[0].classification_flags == (las::kOverlap | las::kKeyPoint));
    CHECK(got[0].scanner_channel == 3);
    CHECK(got[0].scan_angle_raw == -4999);
    CHECK(got[0].x == 1.5);
    CHECK(got[0].z == 3.125);
}

TEST_CASE("an empty dataset writes a valid file", "[writer]") {
    TempDir tmp;
    for (las::WriteFormat f : {las::WriteFormat::Las12Format3, las::WriteFormat::Las14Format6}) {
        las::WriterOptions o;
        o.format = f;
        las::write_file(tmp.file("empty.las"), {}, o);
        las::Reader r(tmp.file("empty.las"));
        CHECK(r.header().point_count == 0);
        CHECK(r.header().creation_year >= 2024);  // stamped with today's date
        CHECK(read_all(r).empty());
    }
}
