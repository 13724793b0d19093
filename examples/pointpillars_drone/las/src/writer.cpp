#include "pointpillars_drone/las/writer.hpp"

#include "format.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <ctime>
#include <limits>

namespace scatterconv::las {

using namespace detail;

namespace {

std::string num(std::uint64_t v) { return std::to_string(v); }

std::string fmt(double v) {
    char b[32];
    std::snprintf(b, sizeof b, "%.17g", v);
    return b;
}

constexpr std::size_t kBufferBytes = std::size_t(1) << 20;

// Today's UTC day of year (1-based) and year, from the clock alone: std::gmtime is not
// thread-safe, and datasets are written from several threads.
void today_utc(std::uint16_t& day, std::uint16_t& year) {
    const std::time_t now = std::time(nullptr);
    std::int64_t days = std::int64_t(now) / 86400;  // since 1970-01-01
    int y = 1970;
    auto leap = [](int v) { return (v % 4 == 0 && v % 100 != 0) || v % 400 == 0; };
    while (days >= (leap(y) ? 366 : 365)) days -= leap(y++) ? 366 : 365;
    day = std::uint16_t(days + 1);
    year = std::uint16_t(y);
}

}  // namespace

void choose_scale_offset(const Point* points, std::size_t n, double resolution,
                         std::array<double, 3>& scale, std::array<double, 3>& offset,
                         const std::string& file) {
    if (!(resolution > 0) || !std::isfinite(resolution))
        throw Error(file, 0, "resolution " + fmt(resolution) + " must be positive (byte 0)");
    for (int a = 0; a < 3; ++a) {
        double lo = 0, hi = 0;
        for (std::size_t i = 0; i < n; ++i) {
            const double v = a == 0 ? points[i].x : a == 1 ? points[i].y : points[i].z;
            if (!std::isfinite(v))
                throw Error(file, 0, "point " + num(i) + " has a non-finite coordinate (" +
                                         fmt(v) + "), which LAS cannot store (byte 0)");
            if (i == 0 || v < lo) lo = v;
            if (i == 0 || v > hi) hi = v;
        }
        // A whole-metre offset keeps X * scale + offset readable and exact in the offset part.
        offset[a] = std::floor(lo);
        double s = resolution;
        // Leave a margin of one step below INT32_MAX so that rounding cannot overflow.
        while ((hi - offset[a]) / s > 2147483646.0) s *= 10;
        scale[a] = s;
    }
}

Writer::Writer(const std::string& path, WriterOptions options)
    : path_(path), opt_(std::move(options)) {
    if (opt_.scale.has_value() != opt_.offset.has_value())
        fail(0, "give both scale and offset or neither (byte 0)");
    if (opt_.scale) {
        for (int a = 0; a < 3; ++a) {
            if (!std::isfinite((*opt_.scale)[a]) || (*opt_.scale)[a] == 0 ||
                !std::isfinite((*opt_.offset)[a]))
                fail(0, "scale must be finite and non-zero and offset finite (byte 0)");
        }
        scale_ = *opt_.scale;
        offset_ = *opt_.offset;
        have_scale_ = true;
    } else if (opt_.use_raw_xyz) {
        fail(0, "use_raw_xyz needs an explicit scale and offset (byte 0)");
    }
    const bool v14 = opt_.format == WriteFormat::Las14Format6;
    header_size_ = v14 ? hdr::kSize14 : hdr::kSize12;
    record_length_ = v14 ? 30 : 34;
    std::uint64_t off = header_size_;
    for (const VlrData& v : opt_.vlrs) {
        if (v.data.size() > 0xFFFF)
            fail(0, "VLR " + v.user_id + "/" + num(v.record_id) + " has " + num(v.data.size()) +
                        " bytes; a VLR holds at most 65535 (byte 0)");
        off += kVlrHeaderSize + v.data.size();
    }
    if (off > std::numeric_limits<std::uint32_t>::max())
        fail(0, "the VLRs do not fit before a 32-bit offset to point data (byte 0)");
    offset_to_points_ = std::uint32_t(off);

    if (opt_.creation_day == 0 && opt_.creation_year == 0)
        today_utc(opt_.creation_day, opt_.creation_year);
    if (!opt_.global_encoding) opt_.global_encoding = std::uint16_t(v14 ? 0x10 : 0);

    file_ = std::fopen(path.c_str(), "wb");
    if (!file_) fail(0, std::string("cannot be created (byte 0): ") + std::strerror(errno));
    buffer_.resize(kBufferBytes / record_length_ * record_length_);
    // A placeholder header now, so that the points land at their offset; close() rewrites it.
    try {
        write_header();
    } catch (...) {
        // No destructor runs for a constructor that throws: close the file here.
        std::fclose(file_);
        file_ = nullptr;
        throw;
    }
}

Writer::~Writer() {
    try {
        close();
    } catch (...) {
        // A destructor must not throw; close() explicitly to see the error.
    }
}

void Writer::fail(std::uint64_t at, const std::string& detail) const {
    throw Error(path_, at, detail);
}

void Writer::write(const Point* points, std::size_t n) {
    if (!file_) fail(0, "write after close (byte 0)");
    if (n == 0) return;
    if (!have_scale_) {
        std::array<double, 3> s, o;
        choose_scale_offset(points, n, opt_.resolution, s, o, path_);
        scale_ = s;
        offset_ = o;
        have_scale_ = true;
    }
    for (std::size_t i = 0; i < n; ++i) {
        if (buffered_ + record_length_ > buffer_.size()) flush();
        encode(points[i], buffer_.data() + buffered_, count_);
        buffered_ += record_length_;
        ++count_;
    }
}

void Writer::encode(const Point& p, std::uint8_t* r, std::uint64_t index) {
    const std::uint64_t at = offset_to_points_ + index * record_length_;
    auto bad = [&](const std::string& what) {
        fail(at, "point " + num(index) + " (record at byte " + num(at) + "): " + what);
    };
    std::int32_t xyz[3];
    const double coord[3] = {p.x, p.y, p.z};
    const std::int32_t raw[3] = {p.X, p.Y, p.Z};
    for (int a = 0; a < 3; ++a) {
        if (opt_.use_raw_xyz) {
            xyz[a] = raw[a];
        } else {
            const double q = std::nearbyint((coord[a] - offset_[a]) / scale_[a]);
            // The negated test also rejects NaN.
            if (!(q >= -2147483648.0 && q <= 2147483647.0))
                bad("coordinate " + fmt(coord[a]) + " does not fit int32 at scale " +
                    fmt(scale_[a]) + " and offset " + fmt(offset_[a]));
            xyz[a] = std::int32_t(q);
        }
    }
    const bool v14 = opt_.format == WriteFormat::Las14Format6;
    const unsigned max_return = v14 ? 15 : 7;
    if (p.return_number > max_return || p.number_of_returns > max_return)
        bad("return " + num(p.return_number) + " of " + num(p.number_of_returns) +
            " does not fit point format " + (v14 ? "6 (0..15)" : "3 (0..7)"));
    if (!v14 && p.classification > 31)
        bad("classification " + num(p.classification) + " does not fit point format 3 (0..31)");
    if (p.scanner_channel > 3) bad("scanner channel " + num(p.scanner_channel) + " is over 3");
    const double angle = v14 ? std::nearbyint(double(p.scan_angle) / kScanAngleStep)
                             : std::nearbyint(double(p.scan_angle));
    const double angle_lo = v14 ? -32768.0 : -128.0, angle_hi = v14 ? 32767.0 : 127.0;
    if (!(angle >= angle_lo && angle <= angle_hi))
        bad("scan angle " + fmt(p.scan_angle) + " degrees does not fit point format " +
            (v14 ? "6" : "3"));

    store<std::int32_t>(r + rec::kX, xyz[0]);
    store<std::int32_t>(r + rec::kY, xyz[1]);
    store<std::int32_t>(r + rec::kZ, xyz[2]);
    store<std::uint16_t>(r + rec::kIntensity, p.intensity);
    const std::uint8_t sdf = p.scan_direction_flag & 1, edge = p.edge_of_flight_line & 1;
    if (!v14) {
        r[rec::kReturnByte] =
            std::uint8_t(p.return_number | (p.number_of_returns << 3) | (sdf << 6) | (edge << 7));
        // The overlap flag has no bit in format 3 and is dropped.
        r[rec::kClassByte] = std::uint8_t(p.classification | ((p.classification_flags & 7) << 5));
        store<std::int8_t>(r + rec::kScanAngleRank, std::int8_t(angle));
        r[rec::kUserData] = p.user_data;
        store<std::uint16_t>(r + rec::kPointSourceId, p.point_source_id);
        store<double>(r + rec::kGpsLegacy, p.gps_time);
        store<std::uint16_t>(r + 28, p.red);
        store<std::uint16_t>(r + 30, p.green);
        store<std::uint16_t>(r + 32, p.blue);
    } else {
        r[rec::kReturnByte] = std::uint8_t(p.return_number | (p.number_of_returns << 4));
        r[rec::kClassByte] = std::uint8_t((p.classification_flags & 15) | (p.scanner_channel << 4) |
                                          (sdf << 6) | (edge << 7));
        r[rec::kClassification] = p.classification;
        r[rec::kUserDataExt] = p.user_data;
        store<std::int16_t>(r + rec::kScanAngle, std::int16_t(angle));
        store<std::uint16_t>(r + rec::kPointSourceIdExt, p.point_source_id);
        store<double>(r + rec::kGpsExt, p.gps_time);
    }

    for (int a = 0; a < 3; ++a) {
        if (count_ == 0 || xyz[a] < min_raw_[a]) min_raw_[a] = xyz[a];
        if (count_ == 0 || xyz[a] > max_raw_[a]) max_raw_[a] = xyz[a];
    }
    // Format 3 counts returns 1..5 (the 1.2 header's slots); format 6 counts 1..15.
    const unsigned slots = v14 ? 15 : 5;
    if (p.return_number >= 1 && p.return_number <= slots) ++by_return_[p.return_number - 1];
}

void Writer::flush() {
    if (buffered_ == 0) return;
    if (std::fwrite(buffer_.data(), 1, buffered_, file_) != buffered_)
        fail(offset_to_points_ + count_ * record_length_ - buffered_,
             std::string("write failed near byte ") +
                 num(offset_to_points_ + count_ * record_length_ - buffered_) + ": " +
                 std::strerror(errno));
    buffered_ = 0;
}

Header Writer::header() const {
    Header h;
    const bool v14 = opt_.format == WriteFormat::Las14Format6;
    h.file_source_id = opt_.file_source_id;
    h.global_encoding = *opt_.global_encoding;
    h.guid = opt_.guid;
    h.version_major = 1;
    h.version_minor = v14 ? 4 : 2;
    h.system_identifier = opt_.system_identifier.substr(0, 32);
    h.generating_software = opt_.generating_software.substr(0, 32);
    h.creation_day = opt_.creation_day;
    h.creation_year = opt_.creation_year;
    h.header_size = header_size_;
    h.offset_to_point_data = offset_to_points_;
    h.number_of_vlrs = std::uint32_t(opt_.vlrs.size());
    h.point_format = v14 ? 6 : 3;
    h.point_record_length = record_length_;
    h.point_count = count_;
    h.points_by_return = by_return_;
    if (!v14) {
        // The caller (close) refuses counts over 32 bits for 1.2.
        h.legacy_point_count = std::uint32_t(count_);
        for (int i = 0; i < 5; ++i) h.legacy_points_by_return[i] = std::uint32_t(by_return_[i]);
    }
    // 1.4 with format 6..10: the legacy counts must be 0 (LAS 1.4 R15, 2.4).
    h.scale = scale_;
    h.offset = offset_;
    for (int a = 0; a < 3; ++a) {
        if (count_ == 0) {
            h.min[a] = h.max[a] = 0;
            continue;
        }
        // The same expression as the reader's, so the bounds equal the decoded extremes.
        const double lo = double(min_raw_[a]) * scale_[a] + offset_[a];
        const double hi = double(max_raw_[a]) * scale_[a] + offset_[a];
        h.min[a] = std::min(lo, hi);
        h.max[a] = std::max(lo, hi);
    }
    std::uint64_t at = header_size_;
    for (const VlrData& v : opt_.vlrs) {
        Vlr r;
        r.user_id = v.user_id.substr(0, 16);
        r.record_id = v.record_id;
        r.record_length = v.data.size();
        r.description = v.description.substr(0, 32);
        r.header_offset = at;
        r.data_offset = at + kVlrHeaderSize;
        at = r.data_offset + r.record_length;
        h.vlrs.push_back(std::move(r));
    }
    return h;
}

void Writer::write_header() {
    const Header h = header();
    std::vector<std::uint8_t> b(offset_to_points_, 0);
    std::memcpy(b.data(), "LASF", 4);
    store<std::uint16_t>(&b[hdr::kFileSourceId], h.file_source_id);
    store<std::uint16_t>(&b[hdr::kGlobalEncoding], h.global_encoding);
    std::memcpy(&b[hdr::kGuid], h.guid.data(), 16);
    b[hdr::kVersionMajor] = h.version_major;
    b[hdr::kVersionMinor] = h.version_minor;
    store_text(&b[hdr::kSystemId], 32, h.system_identifier);
    store_text(&b[hdr::kSoftware], 32, h.generating_software);
    store<std::uint16_t>(&b[hdr::kCreationDay], h.creation_day);
    store<std::uint16_t>(&b[hdr::kCreationYear], h.creation_year);
    store<std::uint16_t>(&b[hdr::kHeaderSize], h.header_size);
    store<std::uint32_t>(&b[hdr::kOffsetToPoints], h.offset_to_point_data);
    store<std::uint32_t>(&b[hdr::kNumberOfVlrs], h.number_of_vlrs);
    b[hdr::kPointFormat] = h.point_format;
    store<std::uint16_t>(&b[hdr::kRecordLength], h.point_record_length);
    store<std::uint32_t>(&b[hdr::kLegacyPointCount], h.legacy_point_count);
    for (int i = 0; i < 5; ++i)
        store<std::uint32_t>(&b[hdr::kLegacyByReturn + 4 * i], h.legacy_points_by_return[i]);
    for (int a = 0; a < 3; ++a) {
        store<double>(&b[hdr::kScale + 8 * a], h.scale[a]);
        store<double>(&b[hdr::kOffset + 8 * a], h.offset[a]);
        store<double>(&b[hdr::kMaxX + 16 * a], h.max[a]);
        store<double>(&b[hdr::kMaxX + 16 * a + 8], h.min[a]);
    }
    if (h.version_minor >= 4) {
        // No waveform data and no EVLRs: those three fields stay 0.
        store<std::uint64_t>(&b[hdr::kPointCount], h.point_count);
        for (int i = 0; i < 15; ++i)
            store<std::uint64_t>(&b[hdr::kByReturn + 8 * i], h.points_by_return[i]);
    }
    std::size_t at = header_size_;
    for (const VlrData& v : opt_.vlrs) {
        store_text(&b[at + 2], 16, v.user_id);
        store<std::uint16_t>(&b[at + 18], v.record_id);
        store<std::uint16_t>(&b[at + 20], std::uint16_t(v.data.size()));
        store_text(&b[at + 22], 32, v.description);
        if (!v.data.empty()) std::memcpy(&b[at + kVlrHeaderSize], v.data.data(), v.data.size());
        at += kVlrHeaderSize + v.data.size();
    }
    if (std::fseek(file_, 0, SEEK_SET) != 0 || std::fwrite(b.data(), 1, b.size(), file_) != b.size())
        fail(0, std::string("writing the header failed at byte 0: ") + std::strerror(errno));
}

void Writer::close() {
    if (!file_) return;
    std::FILE* f = file_;
    try {
        if (opt_.format == WriteFormat::Las12Format3 && count_ > std::numeric_limits<std::uint32_t>::max())
            fail(hdr::kLegacyPointCount, num(count_) +
                                             " points do not fit the 32-bit count of LAS 1.2 at byte 107; write LAS 1.4");
        flush();
        if (!have_scale_) {
            // No point was written: record the automatic choice for an empty set.
            scale_ = {opt_.resolution, opt_.resolution, opt_.resolution};
            offset_ = {0, 0, 0};
        }
        write_header();
    } catch (...) {
        std::fclose(f);
        file_ = nullptr;
        throw;
    }
    file_ = nullptr;
    if (std::fclose(f) != 0)
        fail(0, std::string("closing failed (byte 0): ") + std::strerror(errno));
}

void write_file(const std::string& path, const std::vector<Point>& points, WriterOptions options) {
    if (!options.scale && !options.offset) {
        std::array<double, 3> s, o;
        choose_scale_offset(points.data(), points.size(), options.resolution, s, o, path);
        options.scale = s;
        options.offset = o;
    }
    Writer w(path, std::move(options));
    w.write(points);
    w.close();
}

}  // namespace scatterconv::las
