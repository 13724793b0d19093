#include "pointpillars_drone/las/summary.hpp"

namespace scatterconv::las {

namespace {

template <class T>
void widen(Range<T>& r, T v, bool first) {
    if (first || v < r.min) r.min = v;
    if (first || v > r.max) r.max = v;
}

}  // namespace

void Summary::add(const Point& p) {
    const bool first = count == 0;
    widen(X, p.X, first);
    widen(Y, p.Y, first);
    widen(Z, p.Z, first);
    widen(x, p.x, first);
    widen(y, p.y, first);
    widen(z, p.z, first);
    widen(gps_time, p.gps_time, first);
    widen(intensity, p.intensity, first);
    widen(point_source_id, p.point_source_id, first);
    widen(red, p.red, first);
    widen(green, p.green, first);
    widen(blue, p.blue, first);
    widen(nir, p.nir, first);
    widen(return_number, p.return_number, first);
    widen(number_of_returns, p.number_of_returns, first);
    widen(classification, p.classification, first);
    widen(user_data, p.user_data, first);
    widen(scanner_channel, p.scanner_channel, first);
    widen(scan_direction_flag, p.scan_direction_flag, first);
    widen(edge_of_flight_line, p.edge_of_flight_line, first);
    widen(scan_angle_raw, p.scan_angle_raw, first);
    widen(scan_angle, p.scan_angle, first);
    ++class_counts[p.classification];
    ++return_counts[p.return_number & 15];
    synthetic += (p.classification_flags & kSynthetic) != 0;
    key_point += (p.classification_flags & kKeyPoint) != 0;
    withheld += (p.classification_flags & kWithheld) != 0;
    overlap += (p.classification_flags & kOverlap) != 0;
    ++count;
}

Summary summarize(Reader& reader) {
    Summary s;
    reader.for_each([&](const Point& p) { s.add(p); });
    return s;
}

}  // namespace scatterconv::las
