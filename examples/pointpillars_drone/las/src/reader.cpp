#include "pointpillars_drone/las/reader.hpp"

#include "format.hpp"

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <limits>
#include <system_error>
#include <utility>

namespace scatterconv::las {

using namespace detail;

// Where the bytes come from. Not virtual: a file is read with fread into the caller's chunk
// buffer; memory is handed out in place. Either way it is one call per chunk, never per point.
struct Reader::Source {
    std::string name;
    std::uint64_t size = 0;
    std::FILE* file = nullptr;
    const std::uint8_t* memory = nullptr;
    std::uint64_t file_pos = 0;  // where the FILE stands, to skip a seek on sequential reads

    ~Source() {
        if (file) std::fclose(file);
    }

    // n bytes at `offset`: a pointer into memory, or into buf (which must hold n bytes) for a
    // file. Callers have checked the range against `size`; this checks again so that a file
    // that shrinks while it is read is an error, not a short buffer.
    const std::uint8_t* fetch(std::uint64_t offset, std::size_t n, std::uint8_t* buf) {
        if (offset > size || n > size - offset)
            throw Error(name, std::min(offset, size),
                        "truncated at byte " + std::to_string(size) + ": needed " +
                            std::to_string(n) + " bytes from byte " + std::to_string(offset));
        if (memory) return memory + offset;
        if (n == 0) return buf;
        if (file_pos != offset) {
#if defined(_WIN32)
            const int rc = _fseeki64(file, static_cast<long long>(offset), SEEK_SET);
#else
            const int rc = fseeko(file, static_cast<off_t>(offset), SEEK_SET);
#endif
            if (rc != 0)
                throw Error(name, offset,
                            "cannot seek to byte " + std::to_string(offset) + ": " +
                                std::strerror(errno));
            file_pos = offset;
        }
        const std::size_t got = std::fread(buf, 1, n, file);
        file_pos += got;
        if (got != n)
            throw Error(name, offset + got,
                        "read failed at byte " + std::to_string(offset + got) + " (" +
                            (std::ferror(file) ? std::string(std::strerror(errno))
                                               : std::string("the file ended early")) +
                            ")");
        return buf;
    }
};

namespace {

[[noreturn]] void fail(const std::string& file, std::uint64_t at, const std::string& detail) {
    throw Error(file, at, detail);
}

std::string num(std::uint64_t v) { return std::to_string(v); }

// Real files carry a handful of VLRs; a count beyond this is refused rather than listed.
constexpr std::uint32_t kMaxRecordsListed = 65536;

// The signature bytes, printable, for "not a LAS file" messages.
std::string show_bytes(const std::uint8_t* p, std::size_t n) {
    std::string s;
    for (std::size_t i = 0; i < n; ++i) {
        if (p[i] >= 0x20 && p[i] < 0x7f && p[i] != '"' && p[i] != '\\') {
            s += char(p[i]);
        } else {
            char b[5];
            std::snprintf(b, sizeof b, "\\x%02x", p[i]);
            s += b;
        }
    }
    return s;
}

// Decodes n records of point format F, `stride` bytes apart. One instantiation per format so
// that the layout is known at compile time and the loop is straight-line loads and stores.
template <unsigned F>
void decode_records(const std::uint8_t* p, std::size_t n, std::size_t stride, const double* scale,
                    const double* offset, Point* out) {
    constexpr bool extended = F >= 6;
    constexpr bool gps = F == 1 || F >= 3;
    constexpr bool rgb = F == 2 || F == 3 || F == 5 || F == 7 || F == 8 || F == 10;
    constexpr bool nir = F == 8 || F == 10;
    constexpr std::uint8_t fields = std::uint8_t((gps ? kHasGpsTime : 0) | (rgb ? kHasRgb : 0) |
                                                 (nir ? kHasNir : 0) |
                                                 ((F == 4 || F == 5 || F == 9 || F == 10) ? kHasWavePacket : 0) |
                                                 (extended ? kExtended : 0));
    constexpr std::size_t rgb_at = extended ? rec::kRgbExt : (gps ? 28 : 20);

    const double sx = scale[0], sy = scale[1], sz = scale[2];
    const double ox = offset[0], oy = offset[1], oz = offset[2];
    for (std::size_t i = 0; i < n; ++i, p += stride) {
        Point& q = out[i];
        q.X = load<std::int32_t>(p + rec::kX);
        q.Y = load<std::int32_t>(p + rec::kY);
        q.Z = load<std::int32_t>(p + rec::kZ);
        // double(X) * scale + offset, the formula laspy and PDAL use; the build turns off
        // floating-point contraction so no FMA changes the last bit.
        q.x = double(q.X) * sx + ox;
        q.y = double(q.Y) * sy + oy;
        q.z = double(q.Z) * sz + oz;
        q.intensity = load<std::uint16_t>(p + rec::kIntensity);
        const std::uint8_t b14 = p[rec::kReturnByte];
        const std::uint8_t b15 = p[rec::kClassByte];
        if constexpr (!extended) {
            q.return_number = b14 & 0x07;
            q.number_of_returns = (b14 >> 3) & 0x07;
            q.scan_direction_flag = (b14 >> 6) & 1;
            q.edge_of_flight_line = b14 >> 7;
            q.classification = b15 & 0x1f;
            q.classification_flags = b15 >> 5;  // synthetic, key-point, withheld
            q.scanner_channel = 0;
            const std::int8_t rank = load<std::int8_t>(p + rec::kScanAngleRank);
            q.scan_angle_raw = rank;
            q.scan_angle = float(rank);
            q.user_data = p[rec::kUserData];
            q.point_source_id = load<std::uint16_t>(p + rec::kPointSourceId);
            q.gps_time = gps ? load<double>(p + rec::kGpsLegacy) : 0.0;
        } else {
            q.return_number = b14 & 0x0f;
            q.number_of_returns = b14 >> 4;
            q.classification_flags = b15 & 0x0f;  // synthetic, key-point, withheld, overlap
            q.scanner_channel = (b15 >> 4) & 0x03;
            q.scan_direction_flag = (b15 >> 6) & 1;
            q.edge_of_flight_line = b15 >> 7;
            q.classification = p[rec::kClassification];
            q.user_data = p[rec::kUserDataExt];
            const std::int16_t angle = load<std::int16_t>(p + rec::kScanAngle);
            q.scan_angle_raw = angle;
            q.scan_angle = float(angle * kScanAngleStep);
            q.point_source_id = load<std::uint16_t>(p + rec::kPointSourceIdExt);
            q.gps_time = load<double>(p + rec::kGpsExt);
        }
        if constexpr (rgb) {
            q.red = load<std::uint16_t>(p + rgb_at);
            q.green = load<std::uint16_t>(p + rgb_at + 2);
            q.blue = load<std::uint16_t>(p + rgb_at + 4);
        } else {
            q.red = q.green = q.blue = 0;
        }
        q.nir = nir ? load<std::uint16_t>(p + rec::kNirExt) : std::uint16_t(0);
        q.fields = fields;
    }
}

Reader::DecodeFn decoder_for(unsigned format) {
    static constexpr Reader::DecodeFn table[] = {
        decode_records<0>, decode_records<1>, decode_records<2>, decode_records<3>,
        decode_records<4>, decode_records<5>, decode_records<6>, decode_records<7>,
        decode_records<8>, decode_records<9>, decode_records<10>,
    };
    return table[format];
}

}  // namespace

Reader::Reader(const std::string& path, std::size_t chunk_bytes)
    : Reader(
          [&] {
              auto s = std::make_unique<Source>();
              s->name = path;
              s->file = std::fopen(path.c_str(), "rb");
              if (!s->file)
                  fail(path, 0, std::string("cannot be opened (byte 0): ") + std::strerror(errno));
              // fopen accepts a directory on POSIX; the size of anything but a file is junk.
              std::error_code ec;
              if (!std::filesystem::is_regular_file(path, ec))
                  fail(path, 0, "is not a regular file (byte 0)");
              s->size = std::filesystem::file_size(path, ec);
              if (ec) fail(path, 0, "cannot get its size (byte 0): " + ec.message());
              // Our chunks are the buffering; stdio's own buffer would only add a copy.
              std::setvbuf(s->file, nullptr, _IONBF, 0);
              return s;
          }(),
          path, chunk_bytes) {}

Reader Reader::from_memory(const void* data, std::size_t size, std::string name) {
    auto s = std::make_unique<Source>();
    s->name = name;
    s->size = size;
    // A null pointer with size 0 (an empty fuzz input) still needs a non-null base.
    static const std::uint8_t empty = 0;
    s->memory = data ? static_cast<const std::uint8_t*>(data) : &empty;
    if (!data) s->size = 0;
    return Reader(std::move(s), std::move(name), kDefaultChunkBytes);
}

Reader::Reader(std::unique_ptr<Source> source, std::string name, std::size_t chunk_bytes)
    : source_(std::move(source)), name_(std::move(name)) {
    open();
    const std::size_t rl = header_.point_record_length;
    if (source_->memory) {
        // In memory every record is already addressable: one "chunk" covers the file.
        chunk_records_ = std::size_t(std::min<std::uint64_t>(header_.point_count,
                                                             std::numeric_limits<std::size_t>::max()));
    } else {
        chunk_records_ = std::max<std::size_t>(1, chunk_bytes / rl);
    }
    if (chunk_records_ == 0) chunk_records_ = 1;
}

Reader::Reader(Reader&&) noexcept = default;
Reader& Reader::operator=(Reader&&) noexcept = default;
Reader::~Reader() = default;

std::uint64_t Reader::file_size() const { return source_->size; }

void Reader::open() {
    const std::string& f = name_;
    const std::uint64_t size = source_->size;
    Header& h = header_;

    // The header is at most 375 bytes of fields we know; user bytes past that are not read.
    std::uint8_t b[hdr::kSize14] = {};
    const std::size_t have = std::size_t(std::min<std::uint64_t>(size, sizeof b));
    if (have) {
        const std::uint8_t* got = source_->fetch(0, have, b);
        if (got != b) std::memcpy(b, got, have);  // memory source: copy; file: already in b
    }

    if (size < 4)
        fail(f, size, "truncated at byte " + num(size) +
                          ": too short for the signature \"LASF\": not a LAS file");
    if (std::memcmp(b, "LASF", 4) != 0)
        fail(f, 0, "signature \"" + show_bytes(b, 4) +
                       "\" at byte 0 is not \"LASF\": not a LAS file");
    if (size < hdr::kSize12)
        fail(f, size, "truncated at byte " + num(size) + ": a LAS header needs at least " +
                          num(hdr::kSize12) + " bytes");

    h.version_major = b[hdr::kVersionMajor];
    h.version_minor = b[hdr::kVersionMinor];
    if (h.version_major != 1 || h.version_minor > 4)
        fail(f, hdr::kVersionMajor,
             "LAS version " + num(h.version_major) + "." + num(h.version_minor) +
                 " at byte 24 is not supported (1.0 to 1.4)");

    h.header_size = load<std::uint16_t>(b + hdr::kHeaderSize);
    const std::uint16_t need = minimum_header_size(h.version_minor);
    if (h.header_size < need)
        fail(f, hdr::kHeaderSize,
             "header size " + num(h.header_size) + " at byte 94 is smaller than the " +
                 num(need) + " bytes of a LAS 1." + num(h.version_minor) + " header");
    if (h.header_size > size)
        fail(f, size, "truncated at byte " + num(size) + ": the header size at byte 94 is " +
                          num(h.header_size) + " bytes");

    const std::uint8_t format_byte = b[hdr::kPointFormat];
    if (format_byte & 0xC0)
        fail(f, hdr::kPointFormat,
             "point format " + num(format_byte & 0x3F) +
                 " has the LAZ compression bit set at byte 104: LAZ is not supported");
    const auto info = point_format_info(format_byte);
    if (!info)
        fail(f, hdr::kPointFormat,
             "point format " + num(format_byte) + " at byte 104 is not supported (0 to 10)");
    h.point_format = format_byte;

    h.point_record_length = load<std::uint16_t>(b + hdr::kRecordLength);
    if (h.point_record_length < info->min_record_length)
        fail(f, hdr::kRecordLength,
             "point record length " + num(h.point_record_length) +
                 " at byte 105 is shorter than the " + num(info->min_record_length) +
                 " bytes of point format " + num(h.point_format));

    h.offset_to_point_data = load<std::uint32_t>(b + hdr::kOffsetToPoints);
    if (h.offset_to_point_data < h.header_size)
        fail(f, hdr::kOffsetToPoints,
             "offset to point data " + num(h.offset_to_point_data) +
                 " at byte 96 is inside the " + num(h.header_size) + "-byte header");
    if (h.offset_to_point_data > size)
        fail(f, hdr::kOffsetToPoints,
             "offset to point data " + num(h.offset_to_point_data) +
                 " at byte 96 is beyond the end of the file (" + num(size) + " bytes)");

    h.file_source_id = load<std::uint16_t>(b + hdr::kFileSourceId);
    h.global_encoding = load<std::uint16_t>(b + hdr::kGlobalEncoding);
    std::memcpy(h.guid.data(), b + hdr::kGuid, 16);
    h.system_identifier = load_text(b + hdr::kSystemId, 32);
    h.generating_software = load_text(b + hdr::kSoftware, 32);
    h.creation_day = load<std::uint16_t>(b + hdr::kCreationDay);
    h.creation_year = load<std::uint16_t>(b + hdr::kCreationYear);
    h.number_of_vlrs = load<std::uint32_t>(b + hdr::kNumberOfVlrs);
    h.legacy_point_count = load<std::uint32_t>(b + hdr::kLegacyPointCount);
    for (int i = 0; i < 5; ++i) {
        h.legacy_points_by_return[i] = load<std::uint32_t>(b + hdr::kLegacyByReturn + 4 * i);
        h.points_by_return[i] = h.legacy_points_by_return[i];
    }
    for (int i = 0; i < 3; ++i) {
        h.scale[i] = load<double>(b + hdr::kScale + 8 * i);
        h.offset[i] = load<double>(b + hdr::kOffset + 8 * i);
        h.max[i] = load<double>(b + hdr::kMaxX + 16 * i);
        h.min[i] = load<double>(b + hdr::kMaxX + 16 * i + 8);
    }
    h.point_count = h.legacy_point_count;
    if (h.version_minor >= 3) h.start_of_waveform_data = load<std::uint64_t>(b + hdr::kStartOfWaveform);
    if (h.version_minor >= 4) {
        h.start_of_first_evlr = load<std::uint64_t>(b + hdr::kStartOfFirstEvlr);
        h.number_of_evlrs = load<std::uint32_t>(b + hdr::kNumberOfEvlrs);
        const std::uint64_t count64 = load<std::uint64_t>(b + hdr::kPointCount);
        // 1.4 writers must fill the 64-bit count; a few leave it 0 and fill only the legacy
        // one, which we then take rather than reading an empty file.
        if (count64 != 0 || h.legacy_point_count == 0) {
            h.point_count = count64;
            for (int i = 0; i < 15; ++i)
                h.points_by_return[i] = load<std::uint64_t>(b + hdr::kByReturn + 8 * i);
        }
    }

    // VLRs: between the header and the point data. Their count is untrusted, so nothing is
    // reserved up front; each must fit before the point data, which bounds the loop, and the
    // list is capped so that a crafted file cannot make it take gigabytes.
    if (h.number_of_vlrs > kMaxRecordsListed)
        fail(f, hdr::kNumberOfVlrs,
             "number of VLRs " + num(h.number_of_vlrs) + " at byte 100 is over the " +
                 num(kMaxRecordsListed) + " this reader lists");
    std::uint64_t pos = h.header_size;
    for (std::uint32_t i = 0; i < h.number_of_vlrs; ++i) {
        const std::string which = "VLR " + num(i) + " of " + num(h.number_of_vlrs);
        if (h.offset_to_point_data < pos || h.offset_to_point_data - pos < kVlrHeaderSize)
            fail(f, pos, which + " at byte " + num(pos) +
                             ": its 54-byte header runs past the offset to point data (" +
                             num(h.offset_to_point_data) + ")");
        std::uint8_t v[kVlrHeaderSize];
        const std::uint8_t* p = source_->fetch(pos, kVlrHeaderSize, v);
        Vlr r;
        r.reserved = load<std::uint16_t>(p);
        r.user_id = load_text(p + 2, 16);
        r.record_id = load<std::uint16_t>(p + 18);
        r.record_length = load<std::uint16_t>(p + 20);
        r.description = load_text(p + 22, 32);
        r.header_offset = pos;
        r.data_offset = pos + kVlrHeaderSize;
        if (r.record_length > h.offset_to_point_data - r.data_offset)
            fail(f, pos, which + " at byte " + num(pos) + " has " + num(r.record_length) +
                             " bytes of data, which run past the offset to point data (" +
                             num(h.offset_to_point_data) + ")");
        pos = r.data_offset + r.record_length;
        h.vlrs.push_back(std::move(r));
    }
    // Bytes between the last VLR and the points are allowed (1.0's 0xCCDD start signature).

    // The point records must fit in the file. Compared by division so that no product of
    // untrusted numbers can overflow.
    const std::uint64_t rl = h.point_record_length;
    const std::uint64_t room = size - h.offset_to_point_data;
    if (h.point_count > room / rl) {
        const bool overflows = h.point_count > (std::numeric_limits<std::uint64_t>::max() -
                                                h.offset_to_point_data) / rl;
        const std::string end = overflows ? std::string("beyond 2^64")
                                          : num(h.offset_to_point_data + h.point_count * rl);
        fail(f, size, "truncated or wrong point count: " + num(h.point_count) + " points of " +
                          num(rl) + " bytes from byte " + num(h.offset_to_point_data) +
                          " end at byte " + end + ", but the file ends at byte " + num(size));
    }
    const std::uint64_t points_end = h.offset_to_point_data + h.point_count * rl;

    // What may follow the points: EVLRs (1.4), waveform data (1.3), or under one record of
    // padding. `explained` is the end of what we could account for.
    auto parse_evlrs = [&](std::uint64_t start, std::uint32_t count) {
        std::uint64_t at = start;
        for (std::uint32_t i = 0; i < count; ++i) {
            const std::string which = "EVLR " + num(i) + " of " + num(count);
            if (at > size || size - at < kEvlrHeaderSize)
                fail(f, std::min(at, size), which + " at byte " + num(at) +
                                                ": its 60-byte header runs past the end of the file (" +
                                                num(size) + " bytes)");
            std::uint8_t v[kEvlrHeaderSize];
            const std::uint8_t* p = source_->fetch(at, kEvlrHeaderSize, v);
            Vlr r;
            r.extended = true;
            r.reserved = load<std::uint16_t>(p);
            r.user_id = load_text(p + 2, 16);
            r.record_id = load<std::uint16_t>(p + 18);
            r.record_length = load<std::uint64_t>(p + 20);
            r.description = load_text(p + 28, 32);
            r.header_offset = at;
            r.data_offset = at + kEvlrHeaderSize;
            if (r.record_length > size - r.data_offset)
                fail(f, at, which + " at byte " + num(at) + " has " + num(r.record_length) +
                                " bytes of data, which run past the end of the file (" +
                                num(size) + " bytes)");
            at = r.data_offset + r.record_length;
            h.evlrs.push_back(std::move(r));
        }
        return at;
    };
    auto too_much = [&](std::uint64_t from, std::uint64_t bytes, const std::string& where) {
        fail(f, from, num(bytes) + " unexplained bytes " + where + " byte " + num(from) +
                          ", room for more points than the header's count of " +
                          num(h.point_count) + ": the point count does not match the file size");
    };

    std::uint64_t explained = points_end;
    if (h.version_minor >= 4 && h.number_of_evlrs > kMaxRecordsListed)
        fail(f, hdr::kNumberOfEvlrs,
             "number of EVLRs " + num(h.number_of_evlrs) + " at byte 243 is over the " +
                 num(kMaxRecordsListed) + " this reader lists");
    if (h.version_minor >= 4 && h.number_of_evlrs > 0) {
        const std::uint64_t e = h.start_of_first_evlr;
        if (e < points_end)
            fail(f, hdr::kStartOfFirstEvlr,
                 "the first EVLR (start at byte 235 says byte " + num(e) +
                     ") overlaps the point records, which end at byte " + num(points_end));
        if (e - points_end >= rl) too_much(points_end, e - points_end, "between the points and the first EVLR, from");
        trailing_bytes_ += e - points_end;
        explained = parse_evlrs(e, h.number_of_evlrs);
    } else if (h.version_minor == 3 && h.start_of_waveform_data >= points_end &&
               h.start_of_waveform_data < size) {
        // 1.3 keeps its waveform data packets in one EVLR that this field points to.
        const std::uint64_t e = h.start_of_waveform_data;
        if (e - points_end >= rl) too_much(points_end, e - points_end, "between the points and the waveform data, from");
        trailing_bytes_ += e - points_end;
        explained = parse_evlrs(e, 1);
    }
    if (size - explained >= rl) too_much(explained, size - explained, "after the last record, from");
    trailing_bytes_ += size - explained;

    decode_ = decoder_for(h.point_format);
}

std::size_t Reader::fill() {
    if (buffered_ == 0 && fetched_ < header_.point_count) {
        const std::size_t rl = header_.point_record_length;
        const std::size_t k =
            std::size_t(std::min<std::uint64_t>(chunk_records_, header_.point_count - fetched_));
        const std::uint64_t at = header_.offset_to_point_data + fetched_ * rl;
        if (!source_->memory && chunk_.size() < k * rl) chunk_.resize(k * rl);
        cursor_ = source_->fetch(at, k * rl, chunk_.data());
        buffered_ = k;
        fetched_ += k;
    }
    return buffered_;
}

std::size_t Reader::read(Point* out, std::size_t max_points) {
    const std::size_t want = std::size_t(std::min<std::uint64_t>(max_points, points_remaining()));
    const std::size_t rl = header_.point_record_length;
    std::size_t done = 0;
    while (done < want) {
        const std::size_t k = std::min(fill(), want - done);
        decode_(cursor_, k, rl, header_.scale.data(), header_.offset.data(), out + done);
        cursor_ += k * rl;
        buffered_ -= k;
        done += k;
    }
    next_point_ += done;
    return done;
}

std::size_t Reader::read(std::vector<Point>& out, std::size_t max_points) {
    // Resizing to the same size is free, so a loop with a fixed batch allocates once.
    out.resize(std::size_t(std::min<std::uint64_t>(max_points, points_remaining())));
    const std::size_t n = read(out.data(), out.size());
    out.resize(n);
    return n;
}

std::size_t Reader::read_raw(std::vector<std::uint8_t>& out, std::size_t max_points) {
    const std::size_t want = std::size_t(std::min<std::uint64_t>(max_points, points_remaining()));
    const std::size_t rl = header_.point_record_length;
    out.resize(want * rl);
    std::size_t done = 0;
    while (done < want) {
        const std::size_t k = std::min(fill(), want - done);
        std::memcpy(out.data() + done * rl, cursor_, k * rl);
        cursor_ += k * rl;
        buffered_ -= k;
        done += k;
    }
    next_point_ += done;
    return done;
}

void Reader::rewind() {
    next_point_ = 0;
    fetched_ = 0;
    buffered_ = 0;
    cursor_ = nullptr;
}

}  // namespace scatterconv::las
