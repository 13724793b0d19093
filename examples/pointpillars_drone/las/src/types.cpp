#include "pointpillars_drone/las/types.hpp"

#include <cstdio>

namespace scatterconv::las {

std::optional<PointFormat> point_format_info(unsigned id) {
    // Sizes from the ASPRS LAS 1.4 R15 specification, table of point data record formats.
    constexpr std::uint8_t G = kHasGpsTime, C = kHasRgb, N = kHasNir, W = kHasWavePacket,
                           E = kExtended;
    static const PointFormat table[] = {
        {0, 20, 0},
        {1, 28, G},
        {2, 26, C},
        {3, 34, G | C},
        {4, 57, G | W},
        {5, 63, G | C | W},
        {6, 30, E | G},
        {7, 36, E | G | C},
        {8, 38, E | G | C | N},
        {9, 59, E | G | W},
        {10, 67, E | G | C | N | W},
    };
    if (id > 10) return std::nullopt;
    return table[id];
}

std::uint16_t minimum_header_size(unsigned version_minor) {
    if (version_minor >= 4) return 375;
    if (version_minor == 3) return 235;
    return 227;
}

std::uint16_t Header::extra_bytes_per_record() const {
    auto f = point_format_info(point_format);
    if (!f || point_record_length < f->min_record_length) return 0;
    return std::uint16_t(point_record_length - f->min_record_length);
}

std::string guid_string(const std::array<std::uint8_t, 16>& g) {
    // Groups 1-3 are a uint32 and two uint16 stored little-endian; group 4-5 are plain bytes.
    char s[37];
    std::snprintf(s, sizeof s,
                  "%02x%02x%02x%02x-%02x%02x-%02x%02x-%02x%02x-%02x%02x%02x%02x%02x%02x", g[3],
                  g[2], g[1], g[0], g[5], g[4], g[7], g[6], g[8], g[9], g[10], g[11], g[12], g[13],
                  g[14], g[15]);
    return s;
}

}  // namespace scatterconv::las
