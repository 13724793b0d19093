// Every file of the fuzz corpus (seeds and the inputs that once crashed the reader) is read
// without the fuzzer: each must either read to the end or fail with a las::Error, from a file
// and from memory alike. Run under -fsanitize=address,undefined this replays the fuzz findings.
#include "las_test_util.hpp"

#include <catch2/catch.hpp>

#ifndef LAS_FUZZ_CORPUS_DIR
#error "LAS_FUZZ_CORPUS_DIR must name tests/pointpillars_drone/fuzz_corpus"
#endif

using namespace las_test;

namespace {

// "ok" or the error message; the file and memory readers must agree.
std::string outcome(las::Reader r) {
    const las::Summary s = las::summarize(r);
    return s.count == r.header().point_count ? "ok" : "short read";
}

}  // namespace

TEST_CASE("the fuzz corpus reads or fails cleanly", "[fuzz_corpus]") {
    std::size_t files = 0;
    for (const auto& entry : fs::recursive_directory_iterator(LAS_FUZZ_CORPUS_DIR)) {
        const std::string ext = entry.path().extension().string();
        // The folder's notes, seed script and dictionary are not inputs.
        if (!entry.is_regular_file() || ext == ".md" || ext == ".py" || ext == ".dict") continue;
        const std::string path = entry.path().string();
        INFO(path);
        ++files;
        std::string from_file, from_memory;
        try {
            from_file = outcome(las::Reader(path, 4096));
        } catch (const las::Error& e) {
            from_file = e.what();
        }
        const auto bytes = slurp(path);
        try {
            from_memory = outcome(las::Reader::from_memory(bytes.data(), bytes.size(), path));
        } catch (const las::Error& e) {
            from_memory = e.what();
        }
        CHECK(from_file == from_memory);
        CHECK(from_file != "short read");
    }
    CHECK(files > 0);
}
