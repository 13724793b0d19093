// The reader on the shared LAS files, against the values the laspy and PDAL maintainers assert
// in their own tests (../shared/data/SOURCES.md).
#include "las_test_util.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <map>

using namespace las_test;

namespace {

// Half a scale step: the header bounds are doubles near the decimal values SOURCES.md lists.
constexpr double kHalfStep = 0.005;

}  // namespace

TEST_CASE("simple.las header matches laspy and PDAL", "[reader]") {
    las::Reader r(data("simple.las"));
    const las::Header& h = r.header();
    CHECK(h.version_major == 1);
    CHECK(h.version_minor == 2);
    CHECK(h.point_format == 3);
    CHECK(h.point_record_length == 34);
    CHECK(h.extra_bytes_per_record() == 0);
    CHECK(h.point_count == 1065);
    CHECK(h.legacy_point_count == 1065);
    CHECK(h.header_size == 227);
    CHECK(h.offset_to_point_data == 227);
    CHECK(h.number_of_vlrs == 0);
    CHECK(h.vlrs.empty());
    CHECK(h.generating_software == "TerraScan");
    for (int a = 0; a < 3; ++a) {
        CHECK(h.scale[a] == 0.01);
        CHECK(h.offset[a] == 0.0);
    }
    const std::uint64_t by_return[5] = {925, 114, 21, 5, 0};
    for (int i = 0; i < 5; ++i) CHECK(h.points_by_return[i] == by_return[i]);
    CHECK(h.min[0] == Approx(635619.85).margin(kHalfStep));
    CHECK(h.max[0] == Approx(638982.55).margin(kHalfStep));
    CHECK(h.min[1] == Approx(848899.70).margin(kHalfStep));
    CHECK(h.max[1] == Approx(853535.43).margin(kHalfStep));
    CHECK(h.min[2] == Approx(406.59).margin(kHalfStep));
    CHECK(h.max[2] == Approx(586.38).margin(kHalfStep));
    CHECK(h.point_data_end() == 36437);
    CHECK(r.file_size() == 36437);
    CHECK(r.trailing_bytes() == 0);
}

TEST_CASE("simple.las points match laspy and PDAL", "[reader]") {
    // A small chunk (29 records) so that reads cross chunk boundaries many times.
    las::Reader r(data("simple.las"), 1000);
    const las::Summary s = las::summarize(r);
    CHECK(s.count == 1065);
    CHECK(r.position() == 36437);  // 227 + 1065 x 34: every record read, nothing past it
    CHECK(r.points_remaining() == 0);

    CHECK(s.X.max == 63898255);
    CHECK(s.X.min == 63561985);
    CHECK(s.Y.max == 85353543);
    CHECK(s.Y.min == 84889970);
    CHECK(s.Z.max == 58638);
    CHECK(s.Z.min == 40659);
    // The decoded doubles are X * 0.01 + 0 exactly, and agree with the header bounds.
    CHECK(s.x.min == 63561985 * 0.01);
    CHECK(s.x.max == 63898255 * 0.01);
    CHECK(s.y.min == r.header().min[1]);
    CHECK(s.z.max == r.header().max[2]);
    CHECK(s.x.min == Approx(635619.85).margin(kHalfStep));
    CHECK(s.y.max == Approx(853535.43).margin(kHalfStep));

    CHECK(s.intensity.min == 0);
    CHECK(s.intensity.max == 254);
    CHECK(s.class_counts[1] == 789);
    CHECK(s.class_counts[2] == 276);
    CHECK(s.class_counts[1] + s.class_counts[2] == s.count);
    // SOURCES.md gives the GPS range to 6 decimals.
    CHECK(s.gps_time.min == Approx(245370.417075).margin(5e-7));
    CHECK(s.gps_time.max == Approx(249783.162158).margin(5e-7));
    CHECK(s.red.min == 39);
    CHECK(s.red.max == 249);
    CHECK(s.green.min == 57);
    CHECK(s.green.max == 239);
    CHECK(s.blue.min == 56);
    CHECK(s.blue.max == 249);
    CHECK(s.point_source_id.min == 7326);
    CHECK(s.point_source_id.max == 7334);
    CHECK(s.scan_angle_raw.min == -19);
    CHECK(s.scan_angle_raw.max == 18);
    CHECK(s.scan_angle.min == -19.0f);
    CHECK(s.scan_angle.max == 18.0f);
    // The per-return counts of the points agree with the header's.
    CHECK(s.return_counts[1] == 925);
    CHECK(s.return_counts[2] == 114);
    CHECK(s.return_counts[3] == 21);
    CHECK(s.return_counts[4] == 5);
    CHECK(s.return_counts[5] == 0);
}

TEST_CASE("simple.las reads the same whatever the chunk and batch sizes", "[reader]") {
    const std::vector<las::Point> ref = read_all(data("simple.las"));
    REQUIRE(ref.size() == 1065);
    for (std::size_t chunk : {std::size_t(1), std::size_t(34), std::size_t(35), std::size_t(4096),
                              las::Reader::kDefaultChunkBytes}) {
        for (std::size_t batch : {std::size_t(1), std::size_t(7), std::size_t(1065), std::size_t(100000)}) {
            INFO("chunk " << chunk << " batch " << batch);
            las::Reader r(data("simple.las"), chunk);
            std::vector<las::Point> got, part;
            while (r.read(part, batch)) got.insert(got.end(), part.begin(), part.end());
            REQUIRE(got.size() == ref.size());
            for (std::size_t i = 0; i < ref.size(); ++i) {
                INFO("point " << i);
                LAS_REQUIRE_SAME_POINT(got[i], ref[i]);
            }
        }
    }
    // From memory, the same points.
    const std::vector<std::uint8_t> bytes = slurp(data("simple.las"));
    las::Reader m = las::Reader::from_memory(bytes.data(), bytes.size(), "simple.las");
    const std::vector<las::Point> mem = read_all(m);
    REQUIRE(mem.size() == ref.size());
    for (std::size_t i = 0; i < ref.size(); ++i) LAS_REQUIRE_SAME_POINT(mem[i], ref[i]);
}

TEST_CASE("the raw path, the visitor and rewind agree with the Point path", "[reader]") {
    las::Reader r(data("simple.las"), 500);
    const std::vector<las::Point> pts = read_all(r);
    r.rewind();
    std::vector<std::uint8_t> raw;
    REQUIRE(r.read_raw(raw, 2000) == 1065);
    REQUIRE(raw.size() == 1065u * 34u);
    const std::vector<std::uint8_t> file = slurp(data("simple.las"));
    REQUIRE(std::equal(raw.begin(), raw.end(), file.begin() + 227));
    CHECK(peek<std::int32_t>(raw, 34 * 10) == pts[10].X);
    r.rewind();
    std::uint64_t n = 0;
    double zsum = 0, zref = 0;
    r.for_each([&](const las::Point& p) {
        zsum += p.z;
        ++n;
    });
    for (const auto& p : pts) zref += p.z;
    CHECK(n == 1065);
    CHECK(zsum == zref);
    las::Point spare;
    CHECK(r.read(&spare, 10) == 0);  // at the end: nothing, no crash
}

TEST_CASE("every point decodes as X * scale + offset, with the format's fields", "[reader]") {
    las::Reader r(data("simple.las"));
    const auto& h = r.header();
    for (const las::Point& p : read_all(r)) {
        REQUIRE(p.x == double(p.X) * h.scale[0] + h.offset[0]);
        REQUIRE(p.y == double(p.Y) * h.scale[1] + h.offset[1]);
        REQUIRE(p.z == double(p.Z) * h.scale[2] + h.offset[2]);
        REQUIRE(p.fields == (las::kHasGpsTime | las::kHasRgb));
        REQUIRE(p.nir == 0);
        REQUIRE(p.scanner_channel == 0);
    }
}

TEST_CASE("simple1_1.las is simple.las in LAS 1.1 format 1, without RGB", "[reader]") {
    las::Reader r(data("simple1_1.las"));
    const las::Header& h = r.header();
    CHECK(h.version_minor == 1);
    CHECK(h.point_format == 1);
    CHECK(h.point_record_length == 28);
    CHECK(h.point_count == 1065);
    const std::vector<las::Point> a = read_all(r);
    const std::vector<las::Point> b = read_all(data("simple.las"));
    REQUIRE(a.size() == b.size());
    CHECK(r.position() == 227 + 1065 * 28);
    for (std::size_t i = 0; i < a.size(); ++i) {
        INFO("point " << i);
        las::Point want = b[i];
        want.red = want.green = want.blue = 0;
        want.fields = las::kHasGpsTime;
        LAS_REQUIRE_SAME_POINT(a[i], want);
    }
}

TEST_CASE("100-points.las matches PDAL", "[reader]") {
    las::Reader r(data("100-points.las"));
    const las::Header& h = r.header();
    CHECK(h.version_minor == 2);
    CHECK(h.point_format == 3);
    CHECK(h.point_count == 100);
    CHECK(h.generating_software.rfind("PDAL 1.5.0", 0) == 0);
    CHECK(h.system_identifier == "PDAL");
    CHECK(h.creation_year == 2017);
    const las::Summary s = las::summarize(r);
    CHECK(s.count == 100);
    CHECK(s.class_counts[1] == 73);
    CHECK(s.class_counts[2] == 27);
    CHECK(s.x.min == h.min[0]);
    CHECK(s.x.max == h.max[0]);
    CHECK(s.z.min == h.min[2]);
    CHECK(s.z.max == h.max[2]);
    CHECK(r.position() == r.file_size());
}

TEST_CASE("permutation files: one point, every version 1.0-1.2 and format 0-3", "[reader]") {
    const char* names[] = {"1.0_0", "1.0_1", "1.1_0", "1.1_1", "1.2_0", "1.2_1", "1.2_2", "1.2_3"};
    for (const char* name : names) {
        INFO(name);
        const unsigned minor = unsigned(name[2] - '0');
        const unsigned format = unsigned(name[4] - '0');
        las::Reader r(data(std::string("permutations/") + name + ".las"));
        const las::Header& h = r.header();
        CHECK(h.version_minor == minor);
        CHECK(h.point_format == format);
        CHECK(h.point_count == 1);
        CHECK(h.generating_software == "libLAS 1.2");
        REQUIRE(h.vlrs.size() == 3);
        CHECK(h.vlrs[0].user_id == "LASF_Projection");
        CHECK(h.vlrs[0].record_id == 34735);
        CHECK(h.vlrs[1].user_id == "LASF_Projection");
        CHECK(h.vlrs[1].record_id == 34737);
        CHECK(h.vlrs[2].user_id == "liblas");
        CHECK(h.vlrs[2].record_id == 2112);
        std::vector<las::Point> pts;
        REQUIRE(r.read(pts, 10) == 1);
        const las::Point& p = pts[0];
        CHECK(p.X == 47069244);
        CHECK(p.Y == 460288890);
        CHECK(p.Z == 1600);
        CHECK(p.x == Approx(470692.44).margin(1e-9));
        CHECK(p.y == Approx(4602888.90).margin(1e-9));
        CHECK(p.z == Approx(16.00).margin(1e-12));
        const bool gps = format == 1 || format == 3, rgb = format == 2 || format == 3;
        CHECK(p.gps_time == (gps ? 1205902800.0 : 0.0));
        CHECK(p.red == (rgb ? 255 : 0));
        CHECK(p.green == (rgb ? 12 : 0));
        CHECK(p.blue == (rgb ? 234 : 0));
        CHECK(((p.fields & las::kHasGpsTime) != 0) == gps);
        CHECK(((p.fields & las::kHasRgb) != 0) == rgb);
        CHECK(r.read(pts, 10) == 0);
        CHECK(r.position() == r.file_size());
    }
}

TEST_CASE("point format table", "[reader]") {
    const unsigned sizes[] = {20, 28, 26, 34, 57, 63, 30, 36, 38, 59, 67};
    for (unsigned f = 0; f <= 10; ++f) {
        REQUIRE(las::point_format_info(f));
        CHECK(las::point_format_info(f)->min_record_length == sizes[f]);
    }
    CHECK_FALSE(las::point_format_info(11));
    CHECK(las::minimum_header_size(0) == 227);
    CHECK(las::minimum_header_size(3) == 235);
    CHECK(las::minimum_header_size(4) == 375);
}

namespace {

// Peak resident memory of this process in KiB (Linux), 0 where unknown.
long peak_rss_kib() {
    std::ifstream in("/proc/self/status");
    std::string key;
    while (in >> key) {
        if (key == "VmHWM:") {
            long v = 0;
            in >> v;
            return v;
        }
        in.ignore(1 << 16, '\n');
    }
    return 0;
}

}  // namespace

// Hidden (run with: test_pointpillars_las "[large]"): a 4.5 GB sparse LAS 1.4 file, so the
// 64-bit offsets and the bounded chunk are exercised for real. Not in ctest: it takes seconds
// and 4.5 GB of (sparse) disk.
TEST_CASE("a file over 4 GiB reads in bounded memory", "[.][large]") {
    TempDir tmp;
    const std::uint64_t n = 150000000;  // x 30 bytes = 4.5 GB
    LasSpec s;
    s.minor = 4;
    s.format = 6;
    s.count = n;
    const std::string path = tmp.file("big.las");
    spit(path, build_las(s));
    fs::resize_file(path, 375 + n * 30);
    const long before = peak_rss_kib();
    las::Reader r(path);
    std::vector<las::Point> pts;
    std::uint64_t total = 0;
    while (std::size_t k = r.read(pts, 65536)) total += k;
    CHECK(total == n);
    CHECK(r.position() == 375 + n * 30);
    const long grown = peak_rss_kib() - before;
    INFO("peak RSS grew by " << grown << " KiB");
    CHECK(grown < 32 * 1024);  // 1 MiB chunk + 65536 points x 72 bytes, far below 32 MiB
}
