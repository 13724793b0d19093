// Streaming LAS reader: versions 1.0..1.4, point data record formats 0..10, uncompressed.
//
// The constructor reads and validates the whole header, the VLR list and (1.4) the EVLR list,
// and checks that the point records fit the file, so that a bad file fails before any point
// is decoded. Points are then decoded a chunk at a time through one fixed buffer (1 MiB by
// default), so a file of any size reads in bounded memory.
//
// What is accepted (and why):
//  - Signature "LASF", version 1.0..1.4, header size at least what the version defines.
//  - At most 65536 VLRs and 65536 EVLRs, each inside its region (VLRs before the point data,
//    EVLRs inside the file); any gap between the last VLR and the points is allowed (1.0 has
//    a 2-byte start signature there).
//  - Point format 0..10; the LAZ bits (0x80, 0x40) of the format byte are an error: LAZ is not
//    supported. Any format is accepted in any version (the record layout is defined by the
//    format alone), as laspy does.
//  - Record length at least the format's size; the rest of each record ("extra bytes") is
//    skipped, and is available through read_raw().
//  - The points must end inside the file: a file too short for its point count is always an
//    error. Bytes after the points are accepted when they are 1.4 EVLRs (each one must fit), or
//    1.3+ waveform data (start_of_waveform_data at or after the last point), or fewer than one
//    record length of padding. Anything longer means the header's point count does not match
//    the file, and is an error. trailing_bytes() says how much padding was accepted.
// Every error is a las::Error naming the file and the byte offset. No input makes the reader
// crash, read out of bounds or allocate more than the file's size (fuzzed with libFuzzer).
#pragma once

#include "pointpillars_drone/las/types.hpp"

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace scatterconv::las {

class Reader {
public:
    static constexpr std::size_t kDefaultChunkBytes = std::size_t(1) << 20;

    // Opens and validates a file.
    explicit Reader(const std::string& path, std::size_t chunk_bytes = kDefaultChunkBytes);

    // Reads a LAS file held in memory (the fuzz target uses this). The bytes are not copied:
    // they must outlive the reader. `name` stands for the file name in error messages.
    static Reader from_memory(const void* data, std::size_t size, std::string name = "<memory>");

    Reader(Reader&&) noexcept;
    Reader& operator=(Reader&&) noexcept;
    Reader(const Reader&) = delete;
    Reader& operator=(const Reader&) = delete;
    ~Reader();

    const Header& header() const { return header_; }
    const std::string& name() const { return name_; }
    std::uint64_t file_size() const;
    std::uint64_t points_read() const { return next_point_; }
    std::uint64_t points_remaining() const { return header_.point_count - next_point_; }
    // The byte after the last record decoded so far (header().point_data_end() at the end).
    std::uint64_t position() const {
        return header_.offset_to_point_data + next_point_ * header_.point_record_length;
    }
    // Padding bytes after the point records (and EVLRs) that were tolerated.
    std::uint64_t trailing_bytes() const { return trailing_bytes_; }

    // Decodes up to max_points points into out[0..n) and returns n (0 at the end).
    std::size_t read(Point* out, std::size_t max_points);
    // Same, into a vector that is resized to the number read (its capacity is reused);
    // max_points is what bounds the memory this takes.
    std::size_t read(std::vector<Point>& out, std::size_t max_points);
    // The raw records, record_length bytes each, extra bytes included; out is resized to
    // n * point_record_length. For fields the Point does not decode (waveform packets, extra
    // bytes).
    std::size_t read_raw(std::vector<std::uint8_t>& out, std::size_t max_points);

    // Calls f(const Point&) for every remaining point; returns how many it visited.
    template <class F>
    std::uint64_t for_each(F&& f, std::size_t batch = 8192) {
        std::vector<Point> pts;
        std::uint64_t total = 0;
        while (std::size_t n = read(pts, batch)) {
            for (std::size_t i = 0; i < n; ++i) f(pts[i]);
            total += n;
        }
        return total;
    }

    // Goes back to the first point.
    void rewind();

    struct Source;  // where the bytes come from: a file or memory (defined in reader.cpp)
    using DecodeFn = void (*)(const std::uint8_t* records, std::size_t n, std::size_t stride,
                              const double* scale, const double* offset, Point* out);

private:
    Reader(std::unique_ptr<Source> source, std::string name, std::size_t chunk_bytes);
    void open();
    // Makes at least one undecoded record available in the chunk; returns how many are.
    std::size_t fill();

    std::unique_ptr<Source> source_;
    std::string name_;
    Header header_;
    DecodeFn decode_ = nullptr;
    std::uint64_t trailing_bytes_ = 0;
    std::size_t chunk_records_ = 0;        // records per chunk
    std::vector<std::uint8_t> chunk_;      // the fixed chunk buffer (unused for memory)
    const std::uint8_t* cursor_ = nullptr; // next undecoded record in the current chunk
    std::size_t buffered_ = 0;             // undecoded records left in the current chunk
    std::uint64_t next_point_ = 0;         // index of the next point to hand out
    std::uint64_t fetched_ = 0;            // points fetched into chunks so far
};

}  // namespace scatterconv::las
