// scan.cuh's single-pass exclusive scan with a fused epilogue (scan_apply) against
// std::exclusive_scan in int64: sizes around the tile and up to ~300 tiles, 0/1 and small
// integer inputs, many launches on one ScanBuffer (its epochs), a captured graph replayed on new
// inputs, the argument errors. The look-back's hard paths are forced rather than left to the
// schedule: a stalled tile makes the others walk back past 32 predecessors and read the last
// launch's (stale-epoch) words, a state seeded just before 2^30 launches makes the epoch wrap,
// and a grid of 4096 tiles exceeds what the GPU holds at once. Inputs come from
// SCATTERCONV_TEST_SEED, else a random seed (printed; one stream for all the test cases, so a
// seed replays a failure when the same test cases run). Also: back-to-back launches with
// programmatic dependent launch. Exits 77 (skipped) where no GPU is present.
#define CATCH_CONFIG_RUNNER
#include <catch2/catch.hpp>

#include <cuda_runtime.h>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <numeric>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include <scatterconv/cuda/buffer.cuh>
#include <scatterconv/cuda/scan.cuh>

#include "cuda_test_main.hpp"

namespace scu = scatterconv::cuda;
namespace scd = scatterconv::cuda::detail;

namespace {

constexpr int64_t kTile = scd::kScanTile;

std::mt19937_64& rng() {
  static std::mt19937_64 r([] {
    const char* env = std::getenv("SCATTERCONV_TEST_SEED");
    const uint32_t v = env ? uint32_t(std::strtoul(env, nullptr, 10)) : std::random_device{}();
    std::printf("scan tests seed: %u (replay: SCATTERCONV_TEST_SEED=%u, all test cases)\n", v,
                v);
    return v;
  }());
  return r;
}

enum class Kind { binary, small, signed_small };

std::vector<int32_t> draw(int64_t n, Kind kind) {
  std::vector<int32_t> v(static_cast<size_t>(n));
  const double density = std::vector<double>{0.02, 0.5, 0.97}[size_t(rng()() % 3)];
  std::bernoulli_distribution bit(density);
  std::uniform_int_distribution<int32_t> small(0, 9), signed_small(-4, 9);
  for (auto& x : v)
    x = kind == Kind::binary  ? int32_t(bit(rng()))
        : kind == Kind::small ? small(rng())
                              : signed_small(rng());
  return v;
}

// The epilogue under test records what it is handed: per item the exclusive prefix, the value
// and the number of apply calls; for 0/1 inputs the compaction (item i at its prefix); the
// total, the number of finish calls and of calls for items past n.
struct RecordOp {
  const int32_t* in;
  int64_t n;
  int32_t* exclusive;
  int32_t* seen;
  int32_t* calls;
  int32_t* compact;  // null unless the inputs are 0/1
  int32_t* totals;   // total, finish calls, out-of-range calls
  __device__ int32_t value(int64_t i) const {
    if (i < 0 || i >= n) {
      atomicAdd(totals + 2, 1);
      return 0;
    }
    return in[i];
  }
  __device__ void apply(int64_t i, int32_t e, int32_t v) const {
    if (i < 0 || i >= n) {
      atomicAdd(totals + 2, 1);
      return;
    }
    exclusive[i] = e;
    seen[i] = v;
    atomicAdd(calls + i, 1);
    if (compact && v) compact[e] = int32_t(i);
  }
  __device__ void finish(int32_t total) const {
    totals[0] = total;
    atomicAdd(totals + 1, 1);
  }
};

// Spins for `cycles` clocks of the SM (clock64: about 1.8 GHz on an H100).
__device__ void spin(long long cycles) {
  const long long t0 = clock64();
  while (clock64() - t0 < cycles) {
  }
}

// RecordOp with stalled tiles, which force the look-back's hard paths whatever the schedule.
// Each stall is in the thread of the tile's first item, before the tile publishes anything:
// * tile 0 (~10 ms): every other tile publishes its sum and waits; tiles 1 .. 32 meanwhile read
//   tile 0's word of the last launch (an inclusive prefix of other inputs, a stale epoch: taken,
//   it gives wrong prefixes), and tiles 33 on find only sums among their 32 nearest
//   predecessors and walk back window by window (pred -= 32) to tile 0;
// * tile kLateTile (~20 ms, past tile 0's): its successors wait on its stale word while the
//   tiles before it are already inclusive, and those from kLateTile + 33 on walk back over the
//   waiting ones to it and then add its sum to the inclusive prefix behind it.
// Trivially copyable like RecordOp: SlowTilesOp{{run.op()}}.
constexpr int64_t kLateTile = 40;
struct SlowTilesOp : RecordOp {
  __device__ int32_t value(int64_t i) const {
    if (i == 0) spin(20000000);
    if (i == kLateTile * kTile) spin(40000000);
    return RecordOp::value(i);
  }
};

constexpr int32_t kPoison = int32_t(0xABABABAB);

// Device buffers of one scan of n items and its inputs.
struct Run {
  int64_t n = 0;
  Kind kind = Kind::small;
  std::vector<int32_t> host;
  scu::DeviceBuffer<int32_t> in, exclusive, seen, calls, compact, totals;

  Run(int64_t items, Kind k) : n(items), kind(k) {
    const size_t m = size_t(std::max<int64_t>(n, 1));
    for (auto* b : {&in, &exclusive, &seen, &calls, &compact}) b->reserve(m);
    totals.reserve(3);
  }
  RecordOp op() {
    return {in.data(),        n,
            exclusive.data(), seen.data(),
            calls.data(),     kind == Kind::binary ? compact.data() : nullptr,
            totals.data()};
  }
  // New inputs (drawn here) into the same device buffers and poisoned outputs, on `stream`,
  // which is synchronised at the end (the uploads read pageable host memory).
  void prepare(cudaStream_t stream) {
    host = draw(n, kind);
    const size_t m = size_t(std::max<int64_t>(n, 1));
    if (n > 0)
      SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(in.data(), host.data(), sizeof(int32_t) * size_t(n),
                                             cudaMemcpyHostToDevice, stream));
    for (auto* b : {&exclusive, &seen, &compact})
      SCATTERCONV_CUDA_CHECK(cudaMemsetAsync(b->data(), 0xAB, sizeof(int32_t) * m, stream));
    SCATTERCONV_CUDA_CHECK(cudaMemsetAsync(calls.data(), 0, sizeof(int32_t) * m, stream));
    const int32_t t[3] = {kPoison, 0, 0};
    SCATTERCONV_CUDA_CHECK(
        cudaMemcpyAsync(totals.data(), t, sizeof t, cudaMemcpyHostToDevice, stream));
    SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(stream));  // t and host are the caller's now
  }

  std::vector<int32_t> download(scu::DeviceBuffer<int32_t>& b, size_t count) {
    std::vector<int32_t> h(count);
    if (count)
      SCATTERCONV_CUDA_CHECK(
          cudaMemcpy(h.data(), b.data(), sizeof(int32_t) * count, cudaMemcpyDeviceToHost));
    return h;
  }

  // After the scan ran (the stream synchronised): everything against the CPU.
  void check(const std::string& what) {
    INFO(what << ": n = " << n << " (" << (n + kTile - 1) / kTile << " tiles), "
              << (kind == Kind::binary  ? "0/1"
                  : kind == Kind::small ? "0..9"
                                        : "-4..9")
              << " inputs");
    std::vector<int64_t> wide(host.begin(), host.end()), want(host.size());
    std::exclusive_scan(wide.begin(), wide.end(), want.begin(), int64_t(0));
    const int64_t total = n > 0 ? want.back() + wide.back() : 0;
    const auto ex = download(exclusive, size_t(n)), seen_h = download(seen, size_t(n)),
               calls_h = download(calls, size_t(n)), tot = download(totals, 3);
    int64_t bad_prefix = 0, bad_value = 0, bad_calls = 0, first_bad = -1;
    for (int64_t i = 0; i < n; ++i) {
      const bool p = ex[size_t(i)] != want[size_t(i)], v = seen_h[size_t(i)] != host[size_t(i)],
                 c = calls_h[size_t(i)] != 1;
      bad_prefix += p;
      bad_value += v;
      bad_calls += c;
      if ((p || v || c) && first_bad < 0) first_bad = i;
    }
    INFO("first bad item " << first_bad);
    CHECK(bad_prefix == 0);
    CHECK(bad_value == 0);
    CHECK(bad_calls == 0);
    CHECK(tot[0] == total);
    CHECK(tot[1] == 1);  // finish exactly once
    CHECK(tot[2] == 0);  // value / apply only for items < n
    if (kind == Kind::binary) {
      const auto got = download(compact, size_t(total));
      std::vector<int32_t> idx;
      for (int64_t i = 0; i < n; ++i)
        if (host[size_t(i)]) idx.push_back(int32_t(i));
      CHECK(got == idx);
    }
  }
};

unsigned long long read_word(scd::ScanBuffer& buf, int word) {
  unsigned long long w = 0;
  SCATTERCONV_CUDA_CHECK(cudaMemcpy(&w, buf.state() + word, sizeof w, cudaMemcpyDeviceToHost));
  return w;
}

// The whole state: the ticket, then the tiles' status words.
std::vector<unsigned long long> read_state(scd::ScanBuffer& buf) {
  std::vector<unsigned long long> w(1 + size_t(buf.tiles()));
  SCATTERCONV_CUDA_CHECK(cudaMemcpy(w.data(), buf.state(), sizeof(unsigned long long) * w.size(),
                                    cudaMemcpyDeviceToHost));
  return w;
}

// After `launches` launches on a state whose ticket stood at first_epoch x tiles (0: a fresh
// state): the ticket, and every tile's word published in the last launch's epoch (mod 2^30).
void check_epochs(scd::ScanBuffer& buf, int64_t launches, unsigned long long first_epoch = 0) {
  const auto w = read_state(buf);
  const unsigned long long tiles = unsigned(buf.tiles()), done = first_epoch + uint64_t(launches);
  CHECK(w[0] == done * tiles);
  int stale = 0;
  for (size_t t = 1; t < w.size(); ++t) stale += (w[t] >> 34) != ((done - 1) & scd::kScanEpochMask);
  CHECK(stale == 0);
}

// A launch of SlowTilesOp on `stream`, timed: the stall is the premise of the cases that use it.
void scan_slow(scd::ScanBuffer& buf, Run& r, cudaStream_t stream) {
  cudaEvent_t start = nullptr, stop = nullptr;
  SCATTERCONV_CUDA_CHECK(cudaEventCreate(&start));
  SCATTERCONV_CUDA_CHECK(cudaEventCreate(&stop));
  SCATTERCONV_CUDA_CHECK(cudaEventRecord(start, stream));
  scd::scan_apply(buf, r.n, SlowTilesOp{{r.op()}}, stream);
  SCATTERCONV_CUDA_CHECK(cudaEventRecord(stop, stream));
  SCATTERCONV_CUDA_CHECK(cudaEventSynchronize(stop));
  float ms = 0;
  SCATTERCONV_CUDA_CHECK(cudaEventElapsedTime(&ms, start, stop));
  cudaEventDestroy(start);
  cudaEventDestroy(stop);
  INFO("the slow scan of " << r.n << " items took " << ms << " ms");
  CHECK((r.n == 0 || ms >= 5.f));  // tile 0's stall, at any clock up to 4 GHz
}

std::vector<int64_t> sizes() {
  // Around one and two tiles, and grids past 32 tiles (whose look-back walks back past 32
  // predecessors only if the schedule has it so: the slow-tile cases force that).
  std::vector<int64_t> s = {0, 1, 2, kTile - 1, kTile, kTile + 1, 2 * kTile - 1, 2 * kTile,
                            2 * kTile + 1, 32 * kTile, 33 * kTile + 5, 65 * kTile - 3};
  std::uniform_int_distribution<int64_t> any(1, 300 * kTile);
  for (int i = 0; i < 3; ++i) s.push_back(any(rng()));
  s.push_back(300 * kTile);
  return s;
}

const Kind kKinds[] = {Kind::binary, Kind::small, Kind::signed_small};

}  // namespace

TEST_CASE("scan_apply equals std::exclusive_scan at sizes around the tile", "[scan]") {
  scd::ScanBuffer shared(300 * kTile);  // most launches on it leave tiles past n
  REQUIRE(shared.tiles() == 300);
  int64_t launches = 0;
  for (int64_t n : sizes())
    for (Kind kind : kKinds) {
      Run r(n, kind);
      scd::ScanBuffer own(n);  // exactly the tiles n needs (one for n = 0)
      CHECK(own.tiles() == std::max<int64_t>(1, (n + kTile - 1) / kTile));
      r.prepare(nullptr);
      scd::scan_apply(own, n, r.op(), nullptr);
      SCATTERCONV_CUDA_CHECK(cudaDeviceSynchronize());
      r.check("own buffer");
      r.prepare(nullptr);
      scd::scan_apply(shared, n, r.op(), nullptr);
      ++launches;
      SCATTERCONV_CUDA_CHECK(cudaDeviceSynchronize());
      r.check("shared 300-tile buffer");
    }
  check_epochs(shared, launches);
}

static bool pdl_here() {
  int device = 0;
  SCATTERCONV_CUDA_CHECK(cudaGetDevice(&device));
  cudaDeviceProp prop;
  SCATTERCONV_CUDA_CHECK(cudaGetDeviceProperties(&prop, device));
  return scd::programmatic_launch_supported(prop.major * 10 + prop.minor);
}

// Three rounds of `per_round` scans queued on one ScanBuffer without a synchronisation between
// them, each on its own outputs (with PDL when `pdl`); nothing allocated while queueing.
static void back_to_back_rounds(int per_round, bool pdl, const std::string& label) {
  cudaStream_t stream = nullptr;
  SCATTERCONV_CUDA_CHECK(cudaStreamCreateWithFlags(&stream, cudaStreamNonBlocking));
  scd::ScanBuffer buf(40 * kTile);
  std::uniform_int_distribution<int64_t> any(0, 40 * kTile);
  int64_t launches = 0;
  for (int round = 0; round < 3; ++round) {
    std::vector<std::unique_ptr<Run>> runs;
    for (int i = 0; i < per_round; ++i) {
      const int64_t n = i == 0 ? 0 : i == 1 ? 40 * kTile : i == 2 ? 1 : any(rng());
      runs.push_back(std::make_unique<Run>(n, kKinds[size_t(i) % 3]));
      runs.back()->prepare(stream);
    }
    const int64_t allocations = scu::allocation_count();
    for (auto& r : runs) {
      scd::scan_apply(buf, r->n, r->op(), stream, pdl);
      ++launches;
    }
    CHECK(scu::allocation_count() == allocations);
    SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(stream));
    for (auto& r : runs) r->check(label + " round " + std::to_string(round));
    check_epochs(buf, launches);
  }
  cudaStreamDestroy(stream);
}

TEST_CASE("launches back to back on one ScanBuffer: epochs keep them apart", "[scan][epoch]") {
  back_to_back_rounds(8, false, "plain");
}

TEST_CASE("a captured graph of scans replays on new inputs", "[scan][graph]") {
  cudaStream_t stream = nullptr;
  SCATTERCONV_CUDA_CHECK(cudaStreamCreateWithFlags(&stream, cudaStreamNonBlocking));
  std::uniform_int_distribution<int64_t> any(kTile, 120 * kTile);
  const int64_t capacity = 120 * kTile;
  scd::ScanBuffer buf(capacity);
  // Two scans on the same buffer in one graph (two epochs a replay), and eager ones between
  // the replays.
  Run a(any(rng()), Kind::binary), b(capacity, Kind::small), eager(any(rng()), Kind::signed_small);
  const int64_t allocations = scu::allocation_count();
  cudaGraph_t graph = nullptr;
  cudaGraphExec_t exec = nullptr;
  SCATTERCONV_CUDA_CHECK(cudaStreamBeginCapture(stream, cudaStreamCaptureModeThreadLocal));
  scd::scan_apply(buf, a.n, a.op(), stream);
  scd::scan_apply(buf, b.n, b.op(), stream);
  SCATTERCONV_CUDA_CHECK(cudaStreamEndCapture(stream, &graph));
  SCATTERCONV_CUDA_CHECK(cudaGraphInstantiateWithFlags(&exec, graph, 0));
  CHECK(scu::allocation_count() == allocations);
  int64_t launches = 0;
  for (int replay = 0; replay < 6; ++replay) {
    a.prepare(stream);  // new inputs into the same device buffers
    b.prepare(stream);
    SCATTERCONV_CUDA_CHECK(cudaGraphLaunch(exec, stream));
    launches += 2;
    SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(stream));
    a.check("graph replay " + std::to_string(replay) + ", first scan");
    b.check("graph replay " + std::to_string(replay) + ", second scan");
    if (replay % 2) {
      eager.prepare(stream);
      scd::scan_apply(buf, eager.n, eager.op(), stream);
      ++launches;
      SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(stream));
      eager.check("eager between replays");
    }
  }
  check_epochs(buf, launches);
  CHECK(scu::allocation_count() == allocations);
  cudaGraphExecDestroy(exec);
  cudaGraphDestroy(graph);
  cudaStreamDestroy(stream);
}

TEST_CASE("stalled tiles force the walk past 32 predecessors and stale-epoch words",
          "[scan][lookback]") {
  // 200 tiles: on an H100 (792 resident blocks of this kernel) all run together, so every tile
  // is running while the stalled ones hold it up.
  scd::ScanBuffer buf(200 * kTile);
  std::uniform_int_distribution<int64_t> any((kLateTile + 40) * kTile, 200 * kTile);
  int64_t launches = 0;
  for (Kind kind : kKinds) {
    // A quick launch first: every tile's word is an inclusive prefix of other inputs, which the
    // slow launch must read as stale.
    Run quick(200 * kTile, kind);
    quick.prepare(nullptr);
    scd::scan_apply(buf, quick.n, quick.op(), nullptr);
    ++launches;
    SCATTERCONV_CUDA_CHECK(cudaDeviceSynchronize());
    quick.check("before the slow launch");
    for (int64_t n : {200 * kTile, any(rng())}) {
      Run slow(n, kind);
      slow.prepare(nullptr);
      scan_slow(buf, slow, nullptr);
      ++launches;
      slow.check("slow tiles 0 and " + std::to_string(kLateTile));
    }
  }
  check_epochs(buf, launches);
}

TEST_CASE("the epoch wraps at 2^30: launches across it stay apart", "[scan][epoch][wrap]") {
  cudaStream_t stream = nullptr;
  SCATTERCONV_CUDA_CHECK(cudaStreamCreateWithFlags(&stream, cudaStreamNonBlocking));
  constexpr int64_t kTiles = 2 * kLateTile;
  scd::ScanBuffer buf(kTiles * kTile);
  REQUIRE(buf.tiles() == kTiles);
  // The state as if launch e0 - 1 had just run: the ticket at e0 x tiles, every word an
  // inclusive prefix of epoch e0 - 1 with a garbage value. Launches e0 .. e0 + 5 then run the
  // epochs 2^30 - 3, 2^30 - 2, 2^30 - 1, 0, 1, 2.
  const unsigned long long tiles = unsigned(kTiles), e0 = (1ull << scd::kScanEpochBits) - 3;
  std::vector<unsigned long long> w(1 + size_t(tiles));
  w[0] = e0 * tiles;
  for (size_t t = 1; t < w.size(); ++t)
    w[t] = ((e0 - 1) << 34) | (static_cast<unsigned long long>(scd::kScanInclusive) << 32) |
           uint32_t(rng()());
  SCATTERCONV_CUDA_CHECK(cudaMemcpy(buf.state(), w.data(), sizeof(unsigned long long) * w.size(),
                                    cudaMemcpyHostToDevice));
  std::uniform_int_distribution<int64_t> any(1, kTiles * kTile);
  constexpr int kLaunches = 6;
  for (int l = 0; l < kLaunches; ++l) {
    const int64_t n = l == 0 ? kTiles * kTile : l == 3 ? kTiles * kTile - 1 : any(rng());
    Run r(n, kKinds[size_t(l) % 3]);
    r.prepare(stream);
    // Slow launches read the last launch's words (the seeded ones first, the wrap at l = 3).
    if (l % 3 != 1) {
      scan_slow(buf, r, stream);
    } else {
      scd::scan_apply(buf, r.n, r.op(), stream);
      SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(stream));
    }
    r.check("launch " + std::to_string(l) + " from the seeded state, epoch " +
            std::to_string((e0 + unsigned(l)) & scd::kScanEpochMask));
  }
  // The ticket at (e0 + 6) x tiles, every word of epoch (e0 + 5) mod 2^30 = 2.
  check_epochs(buf, kLaunches, e0);
  cudaStreamDestroy(stream);
}

TEST_CASE("more tiles than the GPU holds at once: the tickets order them", "[scan][resident]") {
  // Blocks past the resident ones start only as others end: a tile must never wait on one that
  // has not started (the ticket, not blockIdx, makes it so).
  constexpr int64_t kTiles = 4096;
  int device = 0, sms = 0, per_sm = 0, per_sm_slow = 0;
  SCATTERCONV_CUDA_CHECK(cudaGetDevice(&device));
  SCATTERCONV_CUDA_CHECK(cudaDeviceGetAttribute(&sms, cudaDevAttrMultiProcessorCount, device));
  SCATTERCONV_CUDA_CHECK(cudaOccupancyMaxActiveBlocksPerMultiprocessor(
      &per_sm, scd::scan_apply_kernel<RecordOp>, scd::kScanThreads, 0));
  SCATTERCONV_CUDA_CHECK(cudaOccupancyMaxActiveBlocksPerMultiprocessor(
      &per_sm_slow, scd::scan_apply_kernel<SlowTilesOp>, scd::kScanThreads, 0));
  const int64_t resident = int64_t(sms) * std::max(per_sm, per_sm_slow);
  std::printf("resident scan blocks: %lld (%d SMs x %d); the case runs %lld tiles\n",
              static_cast<long long>(resident), sms, std::max(per_sm, per_sm_slow),
              static_cast<long long>(kTiles));
  INFO(resident << " blocks resident at once (" << sms << " SMs)");
  REQUIRE(kTiles > resident);  // else every block runs at once and this case tests nothing new
  scd::ScanBuffer buf(kTiles * kTile);
  REQUIRE(buf.tiles() == kTiles);
  Run quick(kTiles * kTile - 777, Kind::binary);
  quick.prepare(nullptr);
  scd::scan_apply(buf, quick.n, quick.op(), nullptr);
  SCATTERCONV_CUDA_CHECK(cudaDeviceSynchronize());
  quick.check("4096 tiles");
  // Tile 0 stalled: the resident tiles all wait on it while the rest cannot start.
  Run slow(kTiles * kTile, Kind::small);
  slow.prepare(nullptr);
  scan_slow(buf, slow, nullptr);
  slow.check("4096 tiles, slow tiles 0 and " + std::to_string(kLateTile));
  check_epochs(buf, 2);
}

// PDL (launch.cuh) where the device has it: a block takes its ticket only after the kernel
// before it completed, so epochs still keep back-to-back launches apart.
TEST_CASE("launches back to back with programmatic dependent launch: epochs still keep them apart",
          "[scan][epoch][pdl]") {
  const bool pdl = pdl_here();
  std::printf("programmatic dependent launch: %s\n",
              pdl ? "supported here: the launches below use it" : "not supported here: plain launches");
  back_to_back_rounds(12, pdl, "PDL");
}

TEST_CASE("scan_apply and ScanBuffer refuse bad arguments", "[scan][bad]") {
  Run r(kTile + 1, Kind::small);
  r.prepare(nullptr);
  scd::ScanBuffer none;
  CHECK(none.tiles() == 0);
  CHECK_THROWS_AS(scd::scan_apply(none, 0, r.op(), nullptr), std::invalid_argument);
  CHECK_THROWS_WITH(scd::scan_apply(none, 1, r.op(), nullptr), Catch::Contains("no tiles"));
  CHECK_THROWS_AS(none.reserve(-1), std::invalid_argument);
  CHECK_THROWS_WITH(scd::ScanBuffer(-5), Catch::Contains("max_items = -5 must be >= 0"));
  scd::ScanBuffer one(kTile);
  REQUIRE(one.tiles() == 1);
  CHECK(one.max_items() == kTile);
  CHECK_THROWS_AS(scd::scan_apply(one, kTile + 1, r.op(), nullptr), std::invalid_argument);
  CHECK_THROWS_WITH(scd::scan_apply(one, kTile + 1, r.op(), nullptr),
                    Catch::Contains("n = " + std::to_string(kTile + 1) + " items") &&
                        Catch::Contains("(1 tiles)"));
  CHECK_THROWS_WITH(scd::scan_apply(one, -1, r.op(), nullptr), Catch::Contains("n = -1 items"));
  // launch_scan_apply (a caller-managed state) refuses more items than its tiles hold.
  CHECK_THROWS_WITH(scd::launch_scan_apply(one.state(), 1, kTile + 1, r.op(), nullptr),
                    Catch::Contains("on 1 tiles of " + std::to_string(kTile)));
  CHECK_THROWS_AS(scd::launch_scan_apply(one.state(), 0, 0, r.op(), nullptr),
                  std::invalid_argument);
  // Nothing was launched by the refused calls: the ticket is still 0.
  CHECK(read_word(one, 0) == 0ull);
  {
    // More items than the int32 prefix sums hold (0/1 values would overflow them), on a buffer
    // that has the tiles (2^20 of them, an 8 MiB state): refused, nothing launched.
    const int64_t n = int64_t(INT32_MAX) + 1;
    scd::ScanBuffer big(n);
    REQUIRE(big.max_items() >= n);
    CHECK_THROWS_AS(scd::scan_apply(big, n, r.op(), nullptr), std::invalid_argument);
    CHECK_THROWS_WITH(scd::scan_apply(big, n, r.op(), nullptr),
                      Catch::Contains("n = 2147483648 items") &&
                          Catch::Contains("INT32_MAX = 2147483647"));
    CHECK(read_word(big, 0) == 0ull);
  }
  // A smaller reserve keeps the tiles and allocates nothing; a larger one grows them (a fresh
  // state: epochs start again) and the scans stay right.
  Run small(kTile / 2, Kind::binary);
  small.prepare(nullptr);
  scd::scan_apply(one, small.n, small.op(), nullptr);
  SCATTERCONV_CUDA_CHECK(cudaDeviceSynchronize());
  small.check("one tile");
  const int64_t allocations = scu::allocation_count();
  one.reserve(10);
  CHECK(one.tiles() == 1);
  CHECK(scu::allocation_count() == allocations);
  one.reserve(kTile + 1);
  CHECK(one.tiles() == 2);
  CHECK(read_word(one, 0) == 0ull);
  for (int i = 0; i < 3; ++i) {
    r.prepare(nullptr);
    scd::scan_apply(one, r.n, r.op(), nullptr);
    SCATTERCONV_CUDA_CHECK(cudaDeviceSynchronize());
    r.check("after the buffer grew, launch " + std::to_string(i));
  }
  check_epochs(one, 3);
}

int main(int argc, char** argv) { return scatterconv::cuda::testing::run_on_gpu(argc, argv); }
