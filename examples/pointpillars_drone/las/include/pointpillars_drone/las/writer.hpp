// LAS writer for the simulator's datasets: LAS 1.2 point format 3 or LAS 1.4 point format 6.
//
// Points stream through a fixed buffer to the file; the header is written with placeholder
// counts first and rewritten by close() with the point count, per-return counts and bounds.
// Bounds are those of the stored integers (X * scale + offset), so they equal what a reader
// computes. A written file reads back with the same raw integers and the same doubles.
#pragma once

#include "pointpillars_drone/las/types.hpp"

#include <array>
#include <cstdint>
#include <cstdio>
#include <optional>
#include <string>
#include <vector>

namespace scatterconv::las {

enum class WriteFormat {
    Las12Format3,  // LAS 1.2, point format 3: GPS time and RGB, 34-byte records
    Las14Format6,  // LAS 1.4, point format 6: GPS time, 4-bit returns, 30-byte records
};

// A VLR to write: its payload travels with it.
struct VlrData {
    std::string user_id;      // up to 16 characters
    std::uint16_t record_id = 0;
    std::string description;  // up to 32 characters
    std::vector<std::uint8_t> data;  // at most 65535 bytes
};

struct WriterOptions {
    WriteFormat format = WriteFormat::Las14Format6;
    // Quantization. Give both, or neither: then the writer picks them from the first batch
    // handed to write() (see choose_scale_offset); later points must fit the same range.
    // write_file() picks them from all the points.
    std::optional<std::array<double, 3>> scale;
    std::optional<std::array<double, 3>> offset;
    double resolution = 0.001;  // metres, for the automatic choice
    // Take Point::X/Y/Z as they are instead of quantizing x/y/z (the caller guarantees they are
    // in this file's scale and offset, e.g. points read from a file with the same ones).
    bool use_raw_xyz = false;
    std::string system_identifier = "scatterconv";
    std::string generating_software = "scatterconv las writer";
    // Creation date; 0/0 stamps today's UTC date. Set both for reproducible files.
    std::uint16_t creation_day = 0;
    std::uint16_t creation_year = 0;
    std::uint16_t file_source_id = 0;
    // Defaults: 0 for 1.2; for 1.4 bit 4 (WKT), which the 1.4 specification requires for
    // point formats 6..10. Bit 0 set means the GPS times are adjusted standard GPS time.
    std::optional<std::uint16_t> global_encoding;
    std::array<std::uint8_t, 16> guid{};
    std::vector<VlrData> vlrs;
};

// A scale of `resolution` (made 10x coarser until the range fits in int32) and an offset at the
// whole metre below the minimum, per axis, for the given points. Non-finite coordinates are an
// error (reported against `file`).
void choose_scale_offset(const Point* points, std::size_t n, double resolution,
                         std::array<double, 3>& scale, std::array<double, 3>& offset,
                         const std::string& file = "<points>");

class Writer {
public:
    Writer(const std::string& path, WriterOptions options);
    // Closes the file if close() was not called; errors are then lost, so call close().
    ~Writer();
    Writer(const Writer&) = delete;
    Writer& operator=(const Writer&) = delete;

    void write(const Point& p) { write(&p, 1); }
    void write(const std::vector<Point>& points) { write(points.data(), points.size()); }
    // Encodes and buffers the points. A value that does not fit the format (a return number
    // over 7 in format 3, a classification over 31 in format 3, a coordinate outside int32 at
    // this scale, a NaN) is a las::Error naming the point and the byte it would go to.
    void write(const Point* points, std::size_t n);
    // Flushes the points and rewrites the header. Safe to call twice.
    void close();

    std::uint64_t points_written() const { return count_; }
    const std::array<double, 3>& scale() const { return scale_; }
    const std::array<double, 3>& offset() const { return offset_; }
    // The header as close() writes it (counts and bounds so far).
    Header header() const;

private:
    void encode(const Point& p, std::uint8_t* rec, std::uint64_t index);
    void flush();
    void write_header();
    [[noreturn]] void fail(std::uint64_t at, const std::string& detail) const;

    std::string path_;
    WriterOptions opt_;
    std::FILE* file_ = nullptr;
    bool have_scale_ = false;
    std::array<double, 3> scale_{1, 1, 1};
    std::array<double, 3> offset_{0, 0, 0};
    std::uint16_t header_size_ = 0;
    std::uint32_t offset_to_points_ = 0;
    std::uint16_t record_length_ = 0;
    std::uint64_t count_ = 0;
    std::array<std::uint64_t, 15> by_return_{};
    std::array<std::int32_t, 3> min_raw_{}, max_raw_{};
    std::vector<std::uint8_t> buffer_;
    std::size_t buffered_ = 0;  // bytes in buffer_
};

// Writes all points to a file in one go, picking scale and offset from all of them when the
// options have none.
void write_file(const std::string& path, const std::vector<Point>& points, WriterOptions options);

}  // namespace scatterconv::las
