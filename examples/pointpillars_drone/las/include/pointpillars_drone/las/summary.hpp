// Per-field statistics of a LAS file, what `las-info` prints (like `pdal info --summary`).
#pragma once

#include "pointpillars_drone/las/reader.hpp"

#include <array>
#include <cstdint>
#include <string>

namespace scatterconv::las {

template <class T>
struct Range {
    T min{};
    T max{};
};

struct Summary {
    std::uint64_t count = 0;  // points seen; the ranges are meaningful only when count > 0
    Range<std::int32_t> X, Y, Z;
    Range<double> x, y, z;
    Range<double> gps_time;
    Range<std::uint16_t> intensity, point_source_id, red, green, blue, nir;
    Range<std::uint8_t> return_number, number_of_returns, classification, user_data,
        scanner_channel, scan_direction_flag, edge_of_flight_line;
    Range<std::int16_t> scan_angle_raw;
    Range<float> scan_angle;
    std::array<std::uint64_t, 256> class_counts{};   // by Point::classification
    std::array<std::uint64_t, 16> return_counts{};   // by Point::return_number (0..15)
    std::uint64_t synthetic = 0, key_point = 0, withheld = 0, overlap = 0;

    void add(const Point& p);
};

// Reads every remaining point of `reader` into a Summary.
Summary summarize(Reader& reader);

}  // namespace scatterconv::las
