// Every bad input the issue names, made from simple.las in a temp dir: each one is a las::Error
// whose message names the file and the byte offset.
#include "las_test_util.hpp"

#include <catch2/catch.hpp>

using namespace las_test;
using Catch::Contains;

namespace {

// Writes `bytes` to a temp file, opens it, and returns the error (failing if there is none).
// The same bytes are also read from memory, which must fail the same way.
las::Error open_error(const TempDir& tmp, const std::vector<std::uint8_t>& bytes,
                      const std::string& name) {
    const std::string path = tmp.file(name);
    spit(path, bytes);
    std::string mem_msg;
    try {
        las::Reader m = las::Reader::from_memory(bytes.data(), bytes.size(), path);
    } catch (const las::Error& e) {
        mem_msg = e.what();
    }
    try {
        las::Reader r(path);
    } catch (const las::Error& e) {
        CHECK(std::string(e.what()) == mem_msg);
        CHECK(std::string(e.what()).rfind("file " + path + ": ", 0) == 0);
        CHECK(std::string(e.what()).find("byte " + std::to_string(e.byte_offset())) !=
              std::string::npos);
        CHECK(e.file() == path);
        return e;
    }
    FAIL("no error for " << name);
    throw std::logic_error("unreachable");
}

std::vector<std::uint8_t> simple() { return slurp(data("simple.las")); }

}  // namespace

TEST_CASE("a truncated file names the expected end and the real size", "[bad]") {
    TempDir tmp;
    auto b = simple();
    b.resize(30000);
    const las::Error e = open_error(tmp, b, "truncated.las");
    CHECK(e.byte_offset() == 30000);
    CHECK_THAT(e.what(), Contains("1065 points of 34 bytes from byte 227 end at byte 36437") &&
                             Contains("the file ends at byte 30000"));
    // Cut inside the header, and inside the signature.
    b.resize(100);
    CHECK_THAT(open_error(tmp, b, "header.las").what(),
               Contains("truncated at byte 100: a LAS header needs at least 227 bytes"));
    b.resize(2);
    CHECK_THAT(open_error(tmp, b, "tiny.las").what(), Contains("truncated at byte 2"));
    b.clear();
    CHECK_THAT(open_error(tmp, b, "empty.las").what(), Contains("truncated at byte 0"));
}

TEST_CASE("a wrong signature is not a LAS file", "[bad]") {
    TempDir tmp;
    auto b = simple();
    b[3] = 'X';
    const las::Error e = open_error(tmp, b, "sig.las");
    CHECK(e.byte_offset() == 0);
    CHECK_THAT(e.what(), Contains("signature \"LASX\" at byte 0 is not \"LASF\": not a LAS file"));
    b[0] = 0;
    CHECK_THAT(open_error(tmp, b, "sig0.las").what(), Contains("\"\\x00ASX\""));
}

TEST_CASE("a LAZ file is refused at byte 104", "[bad]") {
    TempDir tmp;
    for (std::uint8_t bit : {std::uint8_t(0x80), std::uint8_t(0x40)}) {
        auto b = simple();
        b[104] = std::uint8_t(3 | bit);
        const std::string path = tmp.file("compressed.laz");
        const las::Error e = open_error(tmp, b, "compressed.laz");
        CHECK(std::string(e.what()) == "file " + path +
                                           ": point format 3 has the LAZ compression bit set at "
                                           "byte 104: LAZ is not supported");
        CHECK(e.byte_offset() == 104);
    }
}

TEST_CASE("a point count that does not match the file size", "[bad]") {
    TempDir tmp;
    SECTION("more points than the file holds") {
        auto b = simple();
        poke<std::uint32_t>(b, 107, 2000);
        const las::Error e = open_error(tmp, b, "count_big.las");
        CHECK_THAT(e.what(), Contains("2000 points of 34 bytes from byte 227 end at byte 68227, "
                                      "but the file ends at byte 36437"));
        CHECK(e.byte_offset() == 36437);
    }
    SECTION("fewer points than the file holds") {
        auto b = simple();
        poke<std::uint32_t>(b, 107, 1000);
        const las::Error e = open_error(tmp, b, "count_small.las");
        CHECK_THAT(e.what(), Contains("2210 unexplained bytes after the last record, from byte 34227") &&
                                 Contains("the point count does not match the file size"));
        CHECK(e.byte_offset() == 34227);
    }
    SECTION("a count so large that count x length overflows 64 bits") {
        LasSpec s;
        s.minor = 4;
        s.format = 6;
        s.count = ~std::uint64_t(0);
        const auto b = build_las(s);
        CHECK_THAT(open_error(tmp, b, "count_huge.las").what(), Contains("end at byte beyond 2^64"));
    }
    SECTION("padding shorter than a record is tolerated") {
        auto b = simple();
        b.resize(b.size() + 33, 0);
        spit(tmp.file("padded.las"), b);
        las::Reader r(tmp.file("padded.las"));
        CHECK(r.trailing_bytes() == 33);
        CHECK(read_all(r).size() == 1065);
        b.resize(b.size() + 1, 0);  // 34 bytes: room for one more point
        CHECK_THAT(open_error(tmp, b, "padded34.las").what(),
                   Contains("34 unexplained bytes after the last record, from byte 36437"));
    }
}

TEST_CASE("an offset to point data beyond the file or inside the header", "[bad]") {
    TempDir tmp;
    auto b = simple();
    poke<std::uint32_t>(b, 96, 40000);
    las::Error e = open_error(tmp, b, "offset.las");
    CHECK(e.byte_offset() == 96);
    CHECK_THAT(e.what(), Contains("offset to point data 40000 at byte 96 is beyond the end of the file (36437 bytes)"));
    poke<std::uint32_t>(b, 96, 100);
    CHECK_THAT(open_error(tmp, b, "offset_in_header.las").what(),
               Contains("offset to point data 100 at byte 96 is inside the 227-byte header"));
}

TEST_CASE("an unsupported version", "[bad]") {
    TempDir tmp;
    auto b = simple();
    b[25] = 5;
    las::Error e = open_error(tmp, b, "v15.las");
    CHECK(e.byte_offset() == 24);
    CHECK_THAT(e.what(), Contains("LAS version 1.5 at byte 24 is not supported (1.0 to 1.4)"));
    b[24] = 2;
    b[25] = 0;
    CHECK_THAT(open_error(tmp, b, "v20.las").what(), Contains("LAS version 2.0"));
}

TEST_CASE("an unsupported point format", "[bad]") {
    TempDir tmp;
    auto b = simple();
    b[104] = 11;
    las::Error e = open_error(tmp, b, "format11.las");
    CHECK(e.byte_offset() == 104);
    CHECK_THAT(e.what(), Contains("point format 11 at byte 104 is not supported (0 to 10)"));
}

TEST_CASE("a record length shorter than the format", "[bad]") {
    TempDir tmp;
    auto b = simple();
    poke<std::uint16_t>(b, 105, 30);
    las::Error e = open_error(tmp, b, "short_record.las");
    CHECK(e.byte_offset() == 105);
    CHECK_THAT(e.what(), Contains("point record length 30 at byte 105 is shorter than the 34 bytes of point format 3"));
}

TEST_CASE("a header size too small for its version", "[bad]") {
    TempDir tmp;
    auto b = simple();
    poke<std::uint16_t>(b, 94, 200);
    las::Error e = open_error(tmp, b, "header_size.las");
    CHECK(e.byte_offset() == 94);
    CHECK_THAT(e.what(), Contains("header size 200 at byte 94 is smaller than the 227 bytes of a LAS 1.2 header"));
    b = simple();
    b[25] = 4;  // a 1.4 file needs a 375-byte header
    CHECK_THAT(open_error(tmp, b, "header_size14.las").what(), Contains("375 bytes of a LAS 1.4 header"));
}

TEST_CASE("VLRs that run past the point data", "[bad]") {
    TempDir tmp;
    auto b = simple();
    poke<std::uint32_t>(b, 100, 1);  // one VLR, but the points start right after the header
    las::Error e = open_error(tmp, b, "vlr.las");
    CHECK(e.byte_offset() == 227);
    CHECK_THAT(e.what(), Contains("VLR 0 of 1 at byte 227: its 54-byte header runs past the offset to point data (227)"));
    poke<std::uint32_t>(b, 100, 65536);  // many VLRs: the first that does not fit fails
    CHECK_THAT(open_error(tmp, b, "vlr_many.las").what(), Contains("VLR 0 of 65536 at byte 227"));
    poke<std::uint32_t>(b, 100, 0xFFFFFFFFu);  // more than any real file: refused up front
    e = open_error(tmp, b, "vlr_huge.las");
    CHECK(e.byte_offset() == 100);
    CHECK_THAT(e.what(), Contains("number of VLRs 4294967295 at byte 100 is over the 65536 this reader lists"));

    const auto perm = slurp(data("permutations/1.2_0.las"));
    auto p = perm;
    poke<std::uint16_t>(p, 227 + 20, 60000);  // first VLR claims 60000 bytes of data
    CHECK_THAT(open_error(tmp, p, "vlr_len.las").what(),
               Contains("VLR 0 of 3 at byte 227 has 60000 bytes of data, which run past the offset to point data (1005)"));
}

TEST_CASE("EVLRs that do not fit", "[bad]") {
    TempDir tmp;
    LasSpec s;
    s.minor = 4;
    s.format = 6;
    s.count = 1;
    s.records.assign(30, 0);
    s.evlrs.push_back({"x", 1, std::vector<std::uint8_t>(100, 0)});
    const auto good = build_las(s);
    auto b = good;
    poke<std::uint64_t>(b, 375 + 30 + 20, 1000);  // the EVLR's length runs past the end
    CHECK_THAT(open_error(tmp, b, "evlr_len.las").what(),
               Contains("EVLR 0 of 1 at byte 405 has 1000 bytes of data, which run past the end of the file"));
    b = good;
    poke<std::uint32_t>(b, 243, 2);  // two EVLRs announced, one there
    CHECK_THAT(open_error(tmp, b, "evlr_count.las").what(), Contains("EVLR 1 of 2 at byte 565"));
    b = good;
    poke<std::uint32_t>(b, 243, 0x80000000u);
    CHECK_THAT(open_error(tmp, b, "evlr_huge.las").what(), Contains("number of EVLRs 2147483648 at byte 243"));
    b = good;
    poke<std::uint64_t>(b, 235, 380);  // starts inside the points
    CHECK_THAT(open_error(tmp, b, "evlr_start.las").what(), Contains("overlaps the point records, which end at byte 405"));
    b = good;
    poke<std::uint64_t>(b, 235, 1u << 20);
    CHECK_THAT(open_error(tmp, b, "evlr_far.las").what(), Contains("unexplained bytes between the points and the first EVLR"));
}

TEST_CASE("paths that are not readable files", "[bad]") {
    TempDir tmp;
    CHECK_THROWS_WITH(las::Reader(tmp.file("missing.las")),
                      Contains("missing.las: cannot be opened (byte 0)"));
    CHECK_THROWS_WITH(las::Reader(tmp.file("")), Contains("is not a regular file"));
    CHECK_THROWS_AS(las::Reader::from_memory(nullptr, 0, "null"), las::Error);
}
