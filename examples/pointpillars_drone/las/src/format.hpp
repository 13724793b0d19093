// Byte layout of the LAS public header block, VLRs and point records (ASPRS LAS 1.0-1.4), and
// little-endian load/store helpers. Internal to the LAS reader and writer.
#pragma once

#include <cstdint>
#include <cstring>
#include <string>

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "the LAS reader decodes with memcpy and assumes a little-endian host"
#endif

namespace scatterconv::las::detail {

// LAS is little-endian and so is every host we build for; memcpy keeps unaligned loads legal
// and compiles to a single move.
template <class T>
inline T load(const std::uint8_t* p) {
    T v;
    std::memcpy(&v, p, sizeof v);
    return v;
}

template <class T>
inline void store(std::uint8_t* p, T v) {
    std::memcpy(p, &v, sizeof v);
}

// A fixed-width text field: the characters before the first NUL.
inline std::string load_text(const std::uint8_t* p, std::size_t width) {
    std::size_t n = 0;
    while (n < width && p[n] != 0) ++n;
    return std::string(reinterpret_cast<const char*>(p), n);
}

// Writes s into a NUL-padded field of `width` bytes (cut if longer).
inline void store_text(std::uint8_t* p, std::size_t width, const std::string& s) {
    std::memset(p, 0, width);
    std::memcpy(p, s.data(), s.size() < width ? s.size() : width);
}

// Public header block offsets.
namespace hdr {
constexpr std::size_t kSignature = 0;
constexpr std::size_t kFileSourceId = 4;
constexpr std::size_t kGlobalEncoding = 6;
constexpr std::size_t kGuid = 8;
constexpr std::size_t kVersionMajor = 24;
constexpr std::size_t kVersionMinor = 25;
constexpr std::size_t kSystemId = 26;
constexpr std::size_t kSoftware = 58;
constexpr std::size_t kCreationDay = 90;
constexpr std::size_t kCreationYear = 92;
constexpr std::size_t kHeaderSize = 94;
constexpr std::size_t kOffsetToPoints = 96;
constexpr std::size_t kNumberOfVlrs = 100;
constexpr std::size_t kPointFormat = 104;
constexpr std::size_t kRecordLength = 105;
constexpr std::size_t kLegacyPointCount = 107;
constexpr std::size_t kLegacyByReturn = 111;  // 5 x uint32
constexpr std::size_t kScale = 131;           // 3 x double
constexpr std::size_t kOffset = 155;          // 3 x double
constexpr std::size_t kMaxX = 179;            // max x, min x, max y, min y, max z, min z
constexpr std::size_t kSize12 = 227;          // end of the 1.0-1.2 header
constexpr std::size_t kStartOfWaveform = 227; // 1.3
constexpr std::size_t kSize13 = 235;
constexpr std::size_t kStartOfFirstEvlr = 235;  // 1.4
constexpr std::size_t kNumberOfEvlrs = 243;
constexpr std::size_t kPointCount = 247;
constexpr std::size_t kByReturn = 255;  // 15 x uint64
constexpr std::size_t kSize14 = 375;
}  // namespace hdr

constexpr std::size_t kVlrHeaderSize = 54;   // reserved 2, user id 16, record id 2, length 2, description 32
constexpr std::size_t kEvlrHeaderSize = 60;  // same with an 8-byte length

// Point record offsets. Formats 0..5 share the first 20 bytes; 6..10 the first 30.
namespace rec {
constexpr std::size_t kX = 0, kY = 4, kZ = 8, kIntensity = 12, kReturnByte = 14, kClassByte = 15;
// formats 0..5
constexpr std::size_t kScanAngleRank = 16, kUserData = 17, kPointSourceId = 18, kGpsLegacy = 20;
// formats 6..10
constexpr std::size_t kClassification = 16, kUserDataExt = 17, kScanAngle = 18,
                      kPointSourceIdExt = 20, kGpsExt = 22, kRgbExt = 30, kNirExt = 36;
}  // namespace rec

// Scan angle unit of formats 6..10.
constexpr double kScanAngleStep = 0.006;

}  // namespace scatterconv::las::detail
