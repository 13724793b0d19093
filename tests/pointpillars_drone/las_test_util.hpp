// Helpers shared by the LAS tests: where the shared data is, a scratch folder, byte patching.
#pragma once

#include "pointpillars_drone/las/las.hpp"

#include <cstdint>
#include <algorithm>
#include <array>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#ifndef LAS_TEST_DATA_DIR
#error "LAS_TEST_DATA_DIR must name ../shared/data/las (set by tests/pointpillars_drone/CMakeLists.txt)"
#endif

namespace las_test {

namespace fs = std::filesystem;
namespace las = scatterconv::las;

inline std::string data(const std::string& name) { return std::string(LAS_TEST_DATA_DIR) + "/" + name; }

inline std::vector<std::uint8_t> slurp(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw std::runtime_error("cannot open " + path);
    return std::vector<std::uint8_t>(std::istreambuf_iterator<char>(in), {});
}

inline void spit(const std::string& path, const std::vector<std::uint8_t>& bytes) {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
    if (!out) throw std::runtime_error("cannot write " + path);
}

template <class T>
void poke(std::vector<std::uint8_t>& b, std::size_t at, T v) {
    if (at + sizeof v > b.size()) throw std::out_of_range("poke past the end");
    std::memcpy(b.data() + at, &v, sizeof v);
}

template <class T>
T peek(const std::vector<std::uint8_t>& b, std::size_t at) {
    T v;
    std::memcpy(&v, b.data() + at, sizeof v);
    return v;
}

// Builds a LAS file byte by byte from the specification's offsets, independently of the
// reader's own layout tables, so that tests can make any version and format.
struct LasSpec {
    std::uint8_t minor = 2;
    std::uint8_t format = 3;
    std::uint16_t record_length = 0;  // 0: the format's size
    std::uint64_t count = 0;          // written to the legacy field (<= 1.3) or both (1.4)
    std::vector<std::uint8_t> records;
    struct Rec {
        std::string user_id;
        std::uint16_t record_id;
        std::vector<std::uint8_t> data;
    };
    std::vector<Rec> vlrs;
    std::vector<Rec> evlrs;  // 1.4: after the points; 1.3: the first one is the waveform record
    std::array<double, 3> scale{0.01, 0.01, 0.01};
    std::array<double, 3> offset{0, 0, 0};
};

inline std::vector<std::uint8_t> build_las(const LasSpec& s) {
    const std::uint16_t hsize = s.minor >= 4 ? 375 : s.minor == 3 ? 235 : 227;
    const std::uint16_t rl =
        s.record_length ? s.record_length : scatterconv::las::point_format_info(s.format)->min_record_length;
    std::size_t off = hsize;
    for (const auto& v : s.vlrs) off += 54 + v.data.size();
    std::vector<std::uint8_t> b(off, 0);
    std::memcpy(b.data(), "LASF", 4);
    b[24] = 1;
    b[25] = s.minor;
    std::memcpy(&b[58], "las_test_util", 13);
    poke<std::uint16_t>(b, 94, hsize);
    poke<std::uint32_t>(b, 96, std::uint32_t(off));
    poke<std::uint32_t>(b, 100, std::uint32_t(s.vlrs.size()));
    b[104] = s.format;
    poke<std::uint16_t>(b, 105, rl);
    if (s.format < 6 || s.minor < 4) poke<std::uint32_t>(b, 107, std::uint32_t(s.count));
    for (int a = 0; a < 3; ++a) {
        poke<double>(b, 131 + 8 * a, s.scale[a]);
        poke<double>(b, 155 + 8 * a, s.offset[a]);
    }
    std::size_t at = hsize;
    for (const auto& v : s.vlrs) {
        std::memcpy(&b[at + 2], v.user_id.data(), std::min<std::size_t>(16, v.user_id.size()));
        poke<std::uint16_t>(b, at + 18, v.record_id);
        poke<std::uint16_t>(b, at + 20, std::uint16_t(v.data.size()));
        std::copy(v.data.begin(), v.data.end(), b.begin() + std::ptrdiff_t(at + 54));
        at += 54 + v.data.size();
    }
    b.insert(b.end(), s.records.begin(), s.records.end());
    const std::uint64_t evlr_start = b.size();
    for (const auto& v : s.evlrs) {
        std::vector<std::uint8_t> h(60, 0);
        std::memcpy(&h[2], v.user_id.data(), std::min<std::size_t>(16, v.user_id.size()));
        poke<std::uint16_t>(h, 18, v.record_id);
        poke<std::uint64_t>(h, 20, v.data.size());
        b.insert(b.end(), h.begin(), h.end());
        b.insert(b.end(), v.data.begin(), v.data.end());
    }
    if (s.minor == 3 && !s.evlrs.empty()) poke<std::uint64_t>(b, 227, evlr_start);
    if (s.minor >= 4) {
        if (!s.evlrs.empty()) poke<std::uint64_t>(b, 235, evlr_start);
        poke<std::uint32_t>(b, 243, std::uint32_t(s.evlrs.size()));
        poke<std::uint64_t>(b, 247, s.count);
    }
    return b;
}

// A fresh folder under the system temp dir, removed when the object goes.
class TempDir {
public:
    TempDir() {
        std::random_device rd;
        for (int tries = 0; tries < 100; ++tries) {
            path_ = fs::temp_directory_path() / ("scatterconv_las_test_" + std::to_string(rd()));
            if (fs::create_directory(path_)) return;
        }
        throw std::runtime_error("cannot make a temp dir");
    }
    ~TempDir() {
        std::error_code ec;
        fs::remove_all(path_, ec);
    }
    TempDir(const TempDir&) = delete;
    TempDir& operator=(const TempDir&) = delete;
    std::string file(const std::string& name) const { return (path_ / name).string(); }

private:
    fs::path path_;
};

inline std::vector<las::Point> read_all(las::Reader& r) {
    std::vector<las::Point> all, chunk;
    while (r.read(chunk, 1000)) all.insert(all.end(), chunk.begin(), chunk.end());
    return all;
}

inline std::vector<las::Point> read_all(const std::string& path) {
    las::Reader r(path);
    return read_all(r);
}

// Field-by-field equality, so that a failure says which field differs.
#define LAS_REQUIRE_SAME_POINT(a, b)                                    \
    do {                                                                \
        REQUIRE((a).X == (b).X);                                        \
        REQUIRE((a).Y == (b).Y);                                        \
        REQUIRE((a).Z == (b).Z);                                        \
        REQUIRE((a).x == (b).x);                                        \
        REQUIRE((a).y == (b).y);                                        \
        REQUIRE((a).z == (b).z);                                        \
        REQUIRE((a).gps_time == (b).gps_time);                          \
        REQUIRE((a).intensity == (b).intensity);                        \
        REQUIRE((a).return_number == (b).return_number);                \
        REQUIRE((a).number_of_returns == (b).number_of_returns);        \
        REQUIRE((a).classification == (b).classification);              \
        REQUIRE((a).classification_flags == (b).classification_flags);  \
        REQUIRE((a).scanner_channel == (b).scanner_channel);            \
        REQUIRE((a).scan_direction_flag == (b).scan_direction_flag);    \
        REQUIRE((a).edge_of_flight_line == (b).edge_of_flight_line);    \
        REQUIRE((a).scan_angle == (b).scan_angle);                      \
        REQUIRE((a).scan_angle_raw == (b).scan_angle_raw);              \
        REQUIRE((a).user_data == (b).user_data);                        \
        REQUIRE((a).point_source_id == (b).point_source_id);            \
        REQUIRE((a).red == (b).red);                                    \
        REQUIRE((a).green == (b).green);                                \
        REQUIRE((a).blue == (b).blue);                                  \
        REQUIRE((a).nir == (b).nir);                                    \
        REQUIRE((a).fields == (b).fields);                              \
    } while (0)

}  // namespace las_test
