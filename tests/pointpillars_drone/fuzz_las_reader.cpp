// libFuzzer target for the LAS reader: any byte string is opened from memory and every point
// is decoded (and summarized). The only acceptable failure is a las::Error; a crash, a leak, a
// hang, an out-of-bounds read or undefined behaviour is a finding. Each input is also turned
// into a well-formed file (see well_formed), which the reader must accept.
//
// Build and run: tests/pointpillars_drone/run_fuzz.sh SECONDS BUILD_DIR
#include "pointpillars_drone/las/las.hpp"

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <vector>

namespace las = scatterconv::las;

namespace {

// Opens and reads everything; returns the points' summary.
las::Summary read_everything(las::Reader& r) {
    const las::Header& h = r.header();
    // Touch what a user of the header would: the VLR list and the derived values.
    std::uint64_t sink = h.extra_bytes_per_record() + h.point_data_end();
    for (const las::Vlr& v : h.vlrs) sink += v.record_length + v.user_id.size();
    for (const las::Vlr& v : h.evlrs) sink += v.record_length + v.description.size();
    // Odd batch sizes cross record boundaries in every way.
    std::vector<las::Point> pts;
    while (std::size_t n = r.read(pts, 333)) sink += std::uint64_t(pts[n - 1].X);
    r.rewind();
    std::vector<std::uint8_t> raw;
    while (r.read_raw(raw, 1000)) sink += raw.back();
    r.rewind();
    const las::Summary s = las::summarize(r);
    if (s.count != h.point_count) __builtin_trap();  // the reader must deliver every point
    if (r.position() != h.point_data_end()) __builtin_trap();
    volatile std::uint64_t keep = sink;
    (void)keep;
    return s;
}

template <class T>
void put(std::vector<std::uint8_t>& b, std::size_t at, T v) {
    std::memcpy(b.data() + at, &v, sizeof v);
}

// A well-formed LAS file made from the fuzz bytes: version, format, extra bytes, VLRs and
// EVLRs chosen by the first bytes, the records taken from the rest, the header consistent
// with all of it and the buffer exactly as long as the file. Random bytes rarely get a header
// this consistent, and here every record boundary sits at a buffer end where AddressSanitizer
// watches. The reader must accept every such file.
std::vector<std::uint8_t> well_formed(const std::uint8_t* data, std::size_t size) {
    if (size < 8) return {};
    const unsigned minor = data[0] % 5, format = data[1] % 11, extra = data[2] % 9;
    const unsigned vlrs = data[3] % 3, evlrs = minor >= 4 ? data[4] % 3 : 0;
    const std::uint16_t hsize = las::minimum_header_size(minor);
    const std::size_t rl = las::point_format_info(format)->min_record_length + extra;
    const std::uint8_t* body = data + 8;
    const std::size_t body_size = size - 8;
    const std::size_t vlr_data = data[5] % 16;
    const std::size_t count = body_size / rl;
    const std::size_t offset = hsize + vlrs * (54 + vlr_data);
    const std::size_t end = offset + count * rl;
    std::vector<std::uint8_t> b(end + evlrs * 60, 0);
    std::memcpy(b.data(), "LASF", 4);
    b[24] = 1;
    b[25] = std::uint8_t(minor);
    put<std::uint16_t>(b, 94, hsize);
    put<std::uint32_t>(b, 96, std::uint32_t(offset));
    put<std::uint32_t>(b, 100, vlrs);
    b[104] = std::uint8_t(format);
    put<std::uint16_t>(b, 105, std::uint16_t(rl));
    put<std::uint32_t>(b, 107, std::uint32_t(count));
    for (int a = 0; a < 3; ++a) put<double>(b, 131 + 8 * a, 0.001 * (data[6] % 7 + 1));
    for (unsigned v = 0; v < vlrs; ++v)
        put<std::uint16_t>(b, hsize + v * (54 + vlr_data) + 20, std::uint16_t(vlr_data));
    std::memcpy(b.data() + offset, body, count * rl);
    if (minor >= 4) {
        put<std::uint64_t>(b, 235, evlrs ? end : 0);
        put<std::uint32_t>(b, 243, evlrs);
        put<std::uint64_t>(b, 247, count);
    }
    return b;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    // 1. The input as a file.
    try {
        las::Reader r = las::Reader::from_memory(data, size, "fuzz-input");
        const las::Summary s = read_everything(r);
        // The tolerated padding can hide a record read past the end of the points: read the
        // same file again without it, from an exactly sized buffer, so that AddressSanitizer
        // sees any such read. It must give the same points.
        if (r.trailing_bytes() > 0 && r.header().evlrs.empty()) {
            const std::vector<std::uint8_t> cut(data, data + (size - r.trailing_bytes()));
            las::Reader c = las::Reader::from_memory(cut.data(), cut.size(), "fuzz-input-cut");
            const las::Summary t = read_everything(c);
            if (t.count != s.count || t.X.max != s.X.max || t.Z.min != s.Z.min)
                __builtin_trap();
        }
    } catch (const las::Error&) {
        // Rejected cleanly: fine.
    }
    // 2. The input as the records of a well-formed file, which must read without error.
    const std::vector<std::uint8_t> file = well_formed(data, size);
    if (!file.empty()) {
        las::Reader r = las::Reader::from_memory(file.data(), file.size(), "fuzz-well-formed");
        read_everything(r);
    }
    return 0;
}
