// Point formats 0..10 in versions 1.0..1.4, with extra bytes, EVLRs and waveform records:
// files built byte by byte from the specification's offsets (las_test_util.hpp).
#include "las_test_util.hpp"

#include <catch2/catch.hpp>

using namespace las_test;

namespace {

struct Expect {
    bool gps, rgb, nir, wave;
};

Expect expect_for(unsigned f) {
    return {f == 1 || f >= 3, f == 2 || f == 3 || f == 5 || f == 7 || f == 8 || f == 10,
            f == 8 || f == 10, f == 4 || f == 5 || f == 9 || f == 10};
}

// One record of format f for point i, laid out by hand from the LAS 1.4 R15 tables.
std::vector<std::uint8_t> record(unsigned f, std::uint16_t length, int i) {
    std::vector<std::uint8_t> r(length, 0xEE);  // 0xEE fills the wave packet and extra bytes
    poke<std::int32_t>(r, 0, 1000 + i);
    poke<std::int32_t>(r, 4, -2000 - i);
    poke<std::int32_t>(r, 8, 30);
    poke<std::uint16_t>(r, 12, 500);
    const Expect e = expect_for(f);
    if (f < 6) {
        r[14] = std::uint8_t(2 | (3 << 3) | (1 << 6) | (1 << 7));   // return 2 of 3, scan dir, edge
        r[15] = std::uint8_t(9 | (1 << 5) | (1 << 7));              // class 9, synthetic, withheld
        r[16] = std::uint8_t(std::int8_t(-12));                     // scan angle rank
        r[17] = 7;                                                  // user data
        poke<std::uint16_t>(r, 18, 42);
        std::size_t at = 20;
        if (e.gps) {
            poke<double>(r, at, 123456.5 + i);
            at += 8;
        }
        if (e.rgb) {
            poke<std::uint16_t>(r, at, 1);
            poke<std::uint16_t>(r, at + 2, 2);
            poke<std::uint16_t>(r, at + 4, 65535);
        }
    } else {
        r[14] = std::uint8_t(11 | (13 << 4));                      // return 11 of 13
        r[15] = std::uint8_t(0x9 | (2 << 4) | (1 << 6));            // synthetic+overlap, channel 2, scan dir
        r[16] = 200;                                                // class
        r[17] = 7;
        poke<std::int16_t>(r, 18, -5000);                           // -30 degrees
        poke<std::uint16_t>(r, 20, 42);
        poke<double>(r, 22, 123456.5 + i);
        if (e.rgb) {
            poke<std::uint16_t>(r, 30, 1);
            poke<std::uint16_t>(r, 32, 2);
            poke<std::uint16_t>(r, 34, 65535);
        }
        if (e.nir) poke<std::uint16_t>(r, 36, 4321);
    }
    return r;
}

}  // namespace

TEST_CASE("every point format 0..10 decodes its fields, extra bytes tolerated", "[formats]") {
    for (unsigned f = 0; f <= 10; ++f) {
        for (std::uint16_t extra : {0, 3}) {
            INFO("format " << f << " extra bytes " << extra);
            LasSpec s;
            s.minor = f <= 1 ? 0 : f <= 3 ? 2 : f <= 5 ? 3 : 4;
            s.format = std::uint8_t(f);
            s.record_length = std::uint16_t(las::point_format_info(f)->min_record_length + extra);
            s.count = 3;
            s.scale = {0.001, 0.01, 0.5};
            s.offset = {100, -7, 0.25};
            for (int i = 0; i < 3; ++i) {
                const auto r = record(f, s.record_length, i);
                s.records.insert(s.records.end(), r.begin(), r.end());
            }
            const std::vector<std::uint8_t> bytes = build_las(s);
            las::Reader rd = las::Reader::from_memory(bytes.data(), bytes.size(), "built.las");
            CHECK(rd.header().extra_bytes_per_record() == extra);
            CHECK(rd.header().point_count == 3);
            std::vector<las::Point> pts;
            REQUIRE(rd.read(pts, 100) == 3);
            const Expect e = expect_for(f);
            for (int i = 0; i < 3; ++i) {
                const las::Point& p = pts[std::size_t(i)];
                CHECK(p.X == 1000 + i);
                CHECK(p.Y == -2000 - i);
                CHECK(p.Z == 30);
                CHECK(p.x == double(1000 + i) * 0.001 + 100);
                CHECK(p.y == double(-2000 - i) * 0.01 + -7);
                CHECK(p.z == 30 * 0.5 + 0.25);
                CHECK(p.intensity == 500);
                CHECK(p.user_data == 7);
                CHECK(p.point_source_id == 42);
                if (f < 6) {
                    CHECK(p.return_number == 2);
                    CHECK(p.number_of_returns == 3);
                    CHECK(p.scan_direction_flag == 1);
                    CHECK(p.edge_of_flight_line == 1);
                    CHECK(p.classification == 9);
                    CHECK(p.classification_flags == (las::kSynthetic | las::kWithheld));
                    CHECK(p.scan_angle_raw == -12);
                    CHECK(p.scan_angle == -12.0f);
                    CHECK(p.scanner_channel == 0);
                } else {
                    CHECK(p.return_number == 11);
                    CHECK(p.number_of_returns == 13);
                    CHECK(p.scan_direction_flag == 1);
                    CHECK(p.edge_of_flight_line == 0);
                    CHECK(p.classification == 200);
                    CHECK(p.classification_flags == (las::kSynthetic | las::kOverlap));
                    CHECK(p.scanner_channel == 2);
                    CHECK(p.scan_angle_raw == -5000);
                    CHECK(p.scan_angle == float(-5000 * 0.006));
                }
                CHECK(p.gps_time == (e.gps ? 123456.5 + i : 0.0));
                CHECK(p.red == (e.rgb ? 1 : 0));
                CHECK(p.green == (e.rgb ? 2 : 0));
                CHECK(p.blue == (e.rgb ? 65535 : 0));
                CHECK(p.nir == (e.nir ? 4321 : 0));
                CHECK(((p.fields & las::kHasGpsTime) != 0) == e.gps);
                CHECK(((p.fields & las::kHasRgb) != 0) == e.rgb);
                CHECK(((p.fields & las::kHasNir) != 0) == e.nir);
                CHECK(((p.fields & las::kHasWavePacket) != 0) == e.wave);
                CHECK(((p.fields & las::kExtended) != 0) == (f >= 6));
            }
            // The raw path hands out the whole record, extra bytes included.
            rd.rewind();
            std::vector<std::uint8_t> raw;
            REQUIRE(rd.read_raw(raw, 100) == 3);
            CHECK(raw.size() == 3u * s.record_length);
            if (extra) CHECK(raw[s.record_length - 1] == 0xEE);
        }
    }
}

TEST_CASE("LAS 1.4: 64-bit count, EVLRs listed", "[formats]") {
    LasSpec s;
    s.minor = 4;
    s.format = 6;
    s.count = 2;
    for (int i = 0; i < 2; ++i) {
        const auto r = record(6, 30, i);
        s.records.insert(s.records.end(), r.begin(), r.end());
    }
    s.vlrs.push_back({"LASF_Projection", 2112, {'W', 'K', 'T', 0}});
    s.evlrs.push_back({"first", 7, std::vector<std::uint8_t>(1000, 1)});
    s.evlrs.push_back({"second", 8, {}});
    const auto bytes = build_las(s);
    las::Reader r = las::Reader::from_memory(bytes.data(), bytes.size(), "evlr.las");
    const las::Header& h = r.header();
    CHECK(h.point_count == 2);
    CHECK(h.legacy_point_count == 0);
    REQUIRE(h.vlrs.size() == 1);
    CHECK(h.vlrs[0].user_id == "LASF_Projection");
    CHECK(h.vlrs[0].record_length == 4);
    CHECK(h.vlrs[0].data_offset == 375 + 54);
    REQUIRE(h.evlrs.size() == 2);
    CHECK(h.evlrs[0].user_id == "first");
    CHECK(h.evlrs[0].record_id == 7);
    CHECK(h.evlrs[0].record_length == 1000);
    CHECK(h.evlrs[0].extended);
    CHECK(h.evlrs[0].header_offset == h.point_data_end());
    CHECK(h.evlrs[1].user_id == "second");
    CHECK(h.evlrs[1].data_offset == bytes.size());
    CHECK(r.trailing_bytes() == 0);
    std::vector<las::Point> pts;
    CHECK(r.read(pts, 10) == 2);
    CHECK(r.position() == h.point_data_end());

    // A 1.4 file whose writer filled only the legacy count is still read.
    auto legacy_only = bytes;
    poke<std::uint64_t>(legacy_only, 247, 0);
    poke<std::uint32_t>(legacy_only, 107, 2);
    las::Reader r2 = las::Reader::from_memory(legacy_only.data(), legacy_only.size(), "legacy.las");
    CHECK(r2.header().point_count == 2);
}

TEST_CASE("LAS 1.3: waveform data after the points is accepted", "[formats]") {
    LasSpec s;
    s.minor = 3;
    s.format = 4;
    s.count = 1;
    s.records = record(4, 57, 0);
    s.evlrs.push_back({"LASF_Spec", 65535, std::vector<std::uint8_t>(300, 9)});
    const auto bytes = build_las(s);
    las::Reader r = las::Reader::from_memory(bytes.data(), bytes.size(), "wave.las");
    CHECK(r.header().start_of_waveform_data == 235 + 57);
    REQUIRE(r.header().evlrs.size() == 1);
    CHECK(r.header().evlrs[0].record_length == 300);
    std::vector<las::Point> pts;
    CHECK(r.read(pts, 10) == 1);
}

TEST_CASE("a file with no points reads as empty", "[formats]") {
    LasSpec s;
    s.count = 0;
    const auto bytes = build_las(s);
    las::Reader r = las::Reader::from_memory(bytes.data(), bytes.size(), "empty.las");
    std::vector<las::Point> pts;
    CHECK(r.read(pts, 10) == 0);
    CHECK(pts.empty());
    CHECK(las::summarize(r).count == 0);
}
