// LAS read throughput, single-threaded, on a large generated format-3 file.
//
//   bench_las_read [google-benchmark flags]
//   env LAS_BENCH_POINTS  points in the generated file (default 20000000)
//   env LAS_BENCH_FILE    where to put it (default: scatterconv_bench_<N>.las in the temp
//                         folder, $TMPDIR or /tmp); an existing file with the right count is
//                         reused, so a second run reads from page cache without rewriting.
//
// BM_ReadPoints is the measure the target (>= 50 M points/s) refers to: Reader::read
// into las::Point, from a file in page cache. The others show where the time goes.
#include "pointpillars_drone/las/las.hpp"

#include <benchmark/benchmark.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

namespace las = scatterconv::las;

namespace {

std::uint64_t bench_points() {
    const char* e = std::getenv("LAS_BENCH_POINTS");
    return e ? std::strtoull(e, nullptr, 10) : 20000000ull;
}

// Makes (once) a format-3 file of drone-scene-like points: a deterministic LCG, so every run
// measures the same bytes.
const std::string& bench_file() {
    static const std::string path = [] {
        const std::uint64_t n = bench_points();
        const char* e = std::getenv("LAS_BENCH_FILE");
        std::string p = e ? std::string(e)
                          : (std::filesystem::temp_directory_path() /
                             ("scatterconv_bench_" + std::to_string(n) + ".las"))
                                .string();
        try {
            las::Reader r(p);
            if (r.header().point_count == n && r.header().point_format == 3) return p;
        } catch (const las::Error&) {
        }
        las::WriterOptions o;
        o.format = las::WriteFormat::Las12Format3;
        o.scale = std::array<double, 3>{0.001, 0.001, 0.001};
        o.offset = std::array<double, 3>{0, -50, -20};
        o.creation_day = 1;
        o.creation_year = 2024;
        las::Writer w(p, o);
        std::uint64_t s = 0x9E3779B97F4A7C15ull;
        auto next = [&] {
            s = s * 6364136223846793005ull + 1442695040888963407ull;
            return std::uint32_t(s >> 33);
        };
        std::vector<las::Point> batch(1 << 16);
        for (std::uint64_t done = 0; done < n;) {
            const std::size_t k = std::size_t(std::min<std::uint64_t>(batch.size(), n - done));
            for (std::size_t i = 0; i < k; ++i) {
                las::Point& q = batch[i];
                q.x = (next() % 100000) * 0.001 * 0.8;
                q.y = (next() % 100000) * 0.001 - 40;
                q.z = (next() % 20000) * 0.001 - 10;
                q.intensity = std::uint16_t(next());
                q.return_number = 1 + next() % 3;
                q.number_of_returns = 3;
                q.classification = std::uint8_t(next() % 8);
                q.scan_angle = float(int(next() % 61) - 30);
                q.point_source_id = 1;
                q.gps_time = 1000.0 + double(done + i) * 1e-5;
                q.red = q.green = q.blue = std::uint16_t(next());
            }
            w.write(batch.data(), k);
            done += k;
        }
        w.close();
        return p;
    }();
    return path;
}

void BM_ReadPoints(benchmark::State& state) {
    const std::string& path = bench_file();
    const std::size_t batch = std::size_t(state.range(0));
    std::vector<las::Point> pts;
    std::uint64_t total = 0;
    for (auto _ : state) {
        las::Reader r(path);
        while (std::size_t n = r.read(pts, batch)) {
            benchmark::DoNotOptimize(pts.data());
            benchmark::ClobberMemory();
            total += n;
        }
    }
    state.SetItemsProcessed(std::int64_t(total));
}
BENCHMARK(BM_ReadPoints)->Arg(4096)->Arg(65536)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_ForEach(benchmark::State& state) {
    const std::string& path = bench_file();
    std::uint64_t total = 0;
    for (auto _ : state) {
        las::Reader r(path);
        double sum = 0;
        total += r.for_each([&](const las::Point& p) { sum += p.z; });
        benchmark::DoNotOptimize(sum);
    }
    state.SetItemsProcessed(std::int64_t(total));
}
BENCHMARK(BM_ForEach)->Unit(benchmark::kMillisecond)->UseRealTime();

// The raw records, no decoding: the cost of getting the bytes from page cache.
void BM_ReadRaw(benchmark::State& state) {
    const std::string& path = bench_file();
    std::vector<std::uint8_t> raw;
    std::uint64_t total = 0;
    for (auto _ : state) {
        las::Reader r(path);
        while (std::size_t n = r.read_raw(raw, 30840)) {
            benchmark::DoNotOptimize(raw.data());
            total += n;
        }
    }
    state.SetItemsProcessed(std::int64_t(total));
}
BENCHMARK(BM_ReadRaw)->Unit(benchmark::kMillisecond)->UseRealTime();

// Decoding alone: the file already in memory.
void BM_DecodeFromMemory(benchmark::State& state) {
    static const std::vector<char> bytes = [] {
        std::ifstream in(bench_file(), std::ios::binary);
        return std::vector<char>(std::istreambuf_iterator<char>(in), {});
    }();
    std::vector<las::Point> pts;
    std::uint64_t total = 0;
    for (auto _ : state) {
        las::Reader r = las::Reader::from_memory(bytes.data(), bytes.size(), "bench");
        while (std::size_t n = r.read(pts, 65536)) {
            benchmark::DoNotOptimize(pts.data());
            benchmark::ClobberMemory();
            total += n;
        }
    }
    state.SetItemsProcessed(std::int64_t(total));
}
BENCHMARK(BM_DecodeFromMemory)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
