// LAS data types shared by the reader, the writer and the summary.
//
// Example code of the PointPillars drone detector, not part of the scatterconv library:
// nothing under include/scatterconv may include it.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace scatterconv::las {

// Every problem with a LAS file (bad header, truncation, LAZ, I/O failure, a point the writer
// cannot encode) is reported as this type. what() names the file and the byte offset;
// file() and byte_offset() give them to code that wants to react.
class Error : public std::runtime_error {
public:
    // `detail` is the message after "file NAME: "; it must say "byte N" itself so that the
    // offset reads naturally in the sentence ("... at byte 104: ...").
    Error(const std::string& file, std::uint64_t byte_offset, const std::string& detail)
        : std::runtime_error("file " + file + ": " + detail), file_(file), byte_offset_(byte_offset) {}

    const std::string& file() const noexcept { return file_; }
    std::uint64_t byte_offset() const noexcept { return byte_offset_; }

private:
    std::string file_;
    std::uint64_t byte_offset_;
};

// Which optional fields a point data record format carries (Point::fields, PointFormat::fields).
enum FieldBits : std::uint8_t {
    kHasGpsTime = 1u << 0,
    kHasRgb = 1u << 1,
    kHasNir = 1u << 2,
    kHasWavePacket = 1u << 3,  // present in the record but not decoded (see Reader::read_raw)
    kExtended = 1u << 4,       // formats 6..10: 4-bit returns, 8-bit class, 16-bit scan angle
};

// Bits of Point::classification_flags, the same in every format.
enum ClassificationFlagBits : std::uint8_t {
    kSynthetic = 1u << 0,
    kKeyPoint = 1u << 1,
    kWithheld = 1u << 2,
    kOverlap = 1u << 3,  // formats 6..10 only
};

struct PointFormat {
    std::uint8_t id = 0;
    std::uint16_t min_record_length = 0;  // bytes; a record may be longer (extra bytes)
    std::uint8_t fields = 0;              // FieldBits
};

// The layout of point data record formats 0..10; std::nullopt for any other id.
std::optional<PointFormat> point_format_info(unsigned id);

// Size of the public header block each minor version defines (1.0-1.2: 227, 1.3: 235, 1.4: 375).
std::uint16_t minimum_header_size(unsigned version_minor);

// One decoded point. Every field is written by the reader for every format; fields the format
// lacks are 0 (and the matching bit of `fields` is clear).
struct Point {
    double x = 0, y = 0, z = 0;  // X * scale + offset, computed in double (no fused multiply-add)
    double gps_time = 0;         // 0 where the format has none (0, 2)
    std::int32_t X = 0, Y = 0, Z = 0;  // the raw integers as stored
    // Scan angle in degrees. Formats 0..5 store a signed whole-degree "scan angle rank", so this
    // is that rank; formats 6..10 store a signed 16-bit count of 0.006 degree, so this is
    // float(raw * 0.006). The stored value itself is scan_angle_raw. The writer uses this field.
    float scan_angle = 0;
    std::uint16_t intensity = 0;
    std::uint16_t point_source_id = 0;
    std::uint16_t red = 0, green = 0, blue = 0;  // 0 where the format has no RGB
    std::uint16_t nir = 0;                       // formats 8 and 10 only
    std::int16_t scan_angle_raw = 0;             // rank (0..5) or 0.006-degree steps (6..10)
    std::uint8_t return_number = 0;              // 3 bits in 0..5, 4 bits in 6..10
    std::uint8_t number_of_returns = 0;
    // Formats 0..5: the low 5 bits of the classification byte (its top 3 bits are the flags
    // below, as laspy and PDAL split them). Formats 6..10: the full byte.
    std::uint8_t classification = 0;
    std::uint8_t classification_flags = 0;  // ClassificationFlagBits
    std::uint8_t scanner_channel = 0;       // formats 6..10 only, 0..3
    std::uint8_t user_data = 0;
    std::uint8_t scan_direction_flag = 0;  // 0 or 1
    std::uint8_t edge_of_flight_line = 0;  // 0 or 1
    std::uint8_t fields = 0;               // FieldBits of the format the point was read from
};

// A variable length record (or, with extended = true, a 1.4 / 1.3 extended one) as listed by the
// reader: its payload is not read, data_offset says where it is.
struct Vlr {
    std::uint16_t reserved = 0;
    std::string user_id;        // up to 16 characters
    std::uint16_t record_id = 0;
    std::uint64_t record_length = 0;  // payload bytes after the header (16-bit for plain VLRs)
    std::string description;          // up to 32 characters
    std::uint64_t header_offset = 0;  // byte where the record's header starts
    std::uint64_t data_offset = 0;    // byte where its payload starts
    bool extended = false;
};

// The public header block. Text fields are cut at their first NUL.
struct Header {
    std::uint16_t file_source_id = 0;  // "reserved" in 1.0
    std::uint16_t global_encoding = 0; // "reserved" in 1.0 and 1.1
    std::array<std::uint8_t, 16> guid{};  // project ID, the 16 bytes as stored
    std::uint8_t version_major = 1;
    std::uint8_t version_minor = 2;
    std::string system_identifier;
    std::string generating_software;
    std::uint16_t creation_day = 0;   // day of year
    std::uint16_t creation_year = 0;
    std::uint16_t header_size = 0;
    std::uint32_t offset_to_point_data = 0;
    std::uint32_t number_of_vlrs = 0;
    std::uint8_t point_format = 0;
    std::uint16_t point_record_length = 0;
    std::uint32_t legacy_point_count = 0;
    std::array<std::uint32_t, 5> legacy_points_by_return{};
    // The number of points: the 1.4 64-bit field where the version has it (falling back to the
    // legacy field when the 64-bit one is 0), else the legacy 32-bit field.
    std::uint64_t point_count = 0;
    // Per-return counts, 15 entries: from the 1.4 64-bit fields, else the 5 legacy ones.
    std::array<std::uint64_t, 15> points_by_return{};
    std::array<double, 3> scale{};
    std::array<double, 3> offset{};
    std::array<double, 3> min{};
    std::array<double, 3> max{};
    std::uint64_t start_of_waveform_data = 0;  // 1.3+
    std::uint64_t start_of_first_evlr = 0;     // 1.4
    std::uint32_t number_of_evlrs = 0;         // 1.4
    std::vector<Vlr> vlrs;
    std::vector<Vlr> evlrs;

    std::uint16_t extra_bytes_per_record() const;
    // One past the last byte of the point records.
    std::uint64_t point_data_end() const {
        return std::uint64_t(offset_to_point_data) + point_count * point_record_length;
    }
};

// The GUID as text, the way laspy's uuid and PDAL print it (first three groups little-endian).
std::string guid_string(const std::array<std::uint8_t, 16>& guid);

}  // namespace scatterconv::las
