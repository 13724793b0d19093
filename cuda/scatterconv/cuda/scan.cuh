// A single-pass exclusive scan over n int32 values with a fused epilogue, on the GPU.
//
// The caller's Op (a small trivially copyable functor, passed to the kernel by value) gives
//   __device__ int32_t value(int64_t i) const;   // item i, called only for i < n
//   __device__ void apply(int64_t i, int32_t exclusive, int32_t value) const;  // per item i < n
//   __device__ void finish(int32_t total) const;  // once, with the sum of all n values
// apply(i, ...) runs in the thread that read value(i), after it; finish runs in the thread of
// the last item (item 0's when n == 0, with total 0). value must not read what apply writes
// for other items (the tiles run concurrently). Every prefix sum must fit in int32 (the status
// word's value field is 32 bits). The launch refuses n > INT32_MAX, which is enough for values
// in -1 .. 1 (their sums lie within -n .. n); for larger values the caller's bound is the
// contract: the host never sees the values.
//
// One launch, one block a tile of kScanTile items: a block scans its tile (BlockScan over
// kScanItems items a thread), publishes the tile's sum, learns the sum of all tiles before it
// from their published sums (decoupled look-back), and applies the epilogue at once. A frame of
// small passes pays launches, not bandwidth: this is one kernel where a CUB scan and the
// kernels around it were three or four.
//
// State (ScanBuffer, or any 8-byte-aligned words the caller zeroes): word 0 a ticket counter,
// word 1 + t the status word of tile t. A block takes its tile from the ticket (atomicAdd), not
// from blockIdx: tiles are handed out in the order blocks start, so a tile only ever waits on
// tiles whose blocks are already running (no deadlock, whatever order the GPU starts blocks in).
//
// No memset between launches (a launch is one graph node, not a memset and a kernel): the
// ticket is never reset, and with the same tile count T in every launch on one state (fixed by
// the state's allocation, not by n: tiles past n still run, publish and exit), launch e hands
// out tickets e T .. e T + T - 1 (launches on one state are stream-ordered, so the previous one
// has taken all its tickets), i.e. tile = ticket % T and epoch = ticket / T. A status word
// packs (epoch mod 2^30 : 30 | flag : 2 | value : 32) and a word of another epoch reads as not
// published. Wrap: every launch writes every tile's word (tiles past n too), so while launch e
// runs, a word holds epoch e (published in this launch), e - 1 (the last launch's), or is still
// zero (a fresh state, flag 0: not published); e - 1 and e differ mod 2^30, so comparing the
// epoch for equality is exact. (The 64-bit ticket does not wrap.) All of this needs a launch to
// take its first ticket only once the previous launch on the state has taken all its tickets,
// which stream order gives. With programmatic dependent launch (launch.cuh) a launch's blocks
// start while the kernel before it still runs, so the ticket is taken only after
// enter_dependent_grid(): by then every earlier grid in the stream has completed (each waited
// on its own predecessor before releasing the next), the previous launch on the state included.
// (Uses of changing tile counts take a state per count: sites.cuh's site passes. A one-shot
// state that its last block cleared for a launch of any count cost about 1 us a launch more
// inside a graph, docs/cuda.md run 10, and was removed.)
#pragma once

#include <cub/block/block_scan.cuh>

#include <climits>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>

#include "scatterconv/cuda/buffer.cuh"
#include "scatterconv/cuda/error.cuh"
#include "scatterconv/cuda/launch.cuh"

namespace scatterconv::cuda::detail {

constexpr int kScanThreads = 256, kScanItems = 8, kScanTile = kScanThreads * kScanItems;

inline int64_t scan_tiles(int64_t n) { return (n + kScanTile - 1) / kScanTile; }

// Status word: epoch << 34 | flag << 32 | value. Flag 1: value is the tile's sum; 2: the sum of
// tiles 0..t (an inclusive prefix); 0: not published (what a zeroed word reads as).
constexpr int kScanEpochBits = 30;
constexpr unsigned kScanEpochMask = (1u << kScanEpochBits) - 1;
constexpr unsigned kScanUnpublished = 0, kScanAggregate = 1, kScanInclusive = 2;

__device__ inline unsigned long long scan_status_word(unsigned epoch, unsigned flag,
                                                      int32_t value) {
  return (static_cast<unsigned long long>(epoch) << 34) |
         (static_cast<unsigned long long>(flag) << 32) | static_cast<uint32_t>(value);
}

// Warp 0 of tile `tile`: publishes the tile's sum, adds up the predecessors' published sums to
// the nearest inclusive prefix (32 predecessors a step, waiting while any of them is not yet
// published in this epoch), publishes its own inclusive prefix and returns the exclusive one.
__device__ inline int32_t scan_look_back(unsigned long long* status, int tile, unsigned epoch,
                                         int32_t aggregate) {
  const unsigned lane = threadIdx.x & 31u, all = 0xffffffffu;
  int32_t prefix = 0;
  if (tile > 0) {
    if (lane == 0) atomicExch(status + tile, scan_status_word(epoch, kScanAggregate, aggregate));
    int pred = tile - 1 - int(lane);  // lane 0: the nearest predecessor
    while (true) {
      unsigned flag = kScanInclusive;  // off the start counts as an inclusive prefix of 0
      uint32_t value = 0;
      if (pred >= 0) {
        const unsigned long long word = atomicOr(status + pred, 0ull);
        flag = unsigned(word >> 34) == epoch ? unsigned(word >> 32) & 3u : kScanUnpublished;
        value = uint32_t(word);
      }
      if (__any_sync(all, flag == kScanUnpublished)) continue;
      const unsigned inclusive = __ballot_sync(all, flag == kScanInclusive);
      const unsigned stop = inclusive ? unsigned(__ffs(int(inclusive)) - 1) : 32u;
      int32_t v = lane <= stop ? int32_t(value) : 0;
#pragma unroll
      for (int o = 16; o > 0; o /= 2) v += __shfl_down_sync(all, v, o);
      prefix += __shfl_sync(all, v, 0);
      if (inclusive) break;
      pred -= 32;
    }
  }
  if (lane == 0)
    atomicExch(status + tile, scan_status_word(epoch, kScanInclusive, prefix + aggregate));
  return prefix;
}

// One tile of scan_apply_kernel: scan, look back, epilogue.
template <class Op, class Storage>
__device__ inline void scan_tile(const Op& op, int64_t n, unsigned long long* status, int tile,
                                 unsigned epoch, int64_t last, int last_tile, Storage& scan_storage,
                                 int32_t& s_prefix) {
  using BlockScan = cub::BlockScan<int32_t, kScanThreads>;
  const int64_t first = int64_t(tile) * kScanTile + int64_t(threadIdx.x) * kScanItems;
  int32_t v[kScanItems];
  int32_t sum = 0;
#pragma unroll
  for (int i = 0; i < kScanItems; ++i) {
    v[i] = first + i < n ? op.value(first + i) : 0;
    sum += v[i];
  }
  int32_t before = 0, aggregate = 0;
  BlockScan(scan_storage).ExclusiveSum(sum, before, aggregate);
  if (threadIdx.x < 32) {
    const int32_t prefix = scan_look_back(status, tile, epoch, aggregate);
    if (threadIdx.x == 0) s_prefix = prefix;
  }
  __syncthreads();
  int32_t x = s_prefix + before;
#pragma unroll
  for (int i = 0; i < kScanItems; ++i) {
    if (first + i >= n) break;
    op.apply(first + i, x, v[i]);
    x += v[i];
  }
  // The last item's thread: x is the sum of every item up to and including it, i.e. of all.
  if (tile == last_tile && int(threadIdx.x) == int((last % kScanTile) / kScanItems)) op.finish(x);
}

// Launch with exactly `tiles` blocks of kScanThreads threads, tiles x kScanTile >= n, and the
// same `tiles` in every launch on `state` (see the top of the file).
template <class Op>
__global__ void __launch_bounds__(kScanThreads)
    scan_apply_kernel(Op op, int64_t n, unsigned long long* state, int tiles) {
  using BlockScan = cub::BlockScan<int32_t, kScanThreads>;
  __shared__ typename BlockScan::TempStorage scan_storage;
  __shared__ unsigned long long s_ticket;
  __shared__ int32_t s_prefix;
  enter_dependent_grid();
  if (threadIdx.x == 0) s_ticket = atomicAdd(state, 1ull);  // every block, even past n
  __syncthreads();
  const unsigned long long ticket = s_ticket;
  const int tile = int(ticket % unsigned(tiles));
  const unsigned epoch = unsigned(ticket / unsigned(tiles)) & kScanEpochMask;
  unsigned long long* const status = state + 1;
  const int64_t last = n > 0 ? n - 1 : 0;  // the item whose thread calls finish
  const int last_tile = int(last / kScanTile);
  // A tile past the items: its word gets this epoch (the wrap argument); no tile reads it.
  if (tile > last_tile) {
    if (threadIdx.x == 0) atomicExch(status + tile, scan_status_word(epoch, kScanAggregate, 0));
  } else {
    scan_tile(op, n, status, tile, epoch, last, last_tile, scan_storage, s_prefix);
  }
}

// One launch on a caller-managed state (1 + tiles words, zeroed before its first launch, every
// launch with the same tiles). No allocation, no synchronisation: graph-capturable.
// Throws std::invalid_argument, launching nothing, when n is negative, more than the tiles hold,
// or more than the int32 prefix sums hold.
// programmatic: launched with PDL (launch.cuh; where the device and runtime have it).
template <class Op>
void launch_scan_apply(unsigned long long* state, int tiles, int64_t n, const Op& op,
                       cudaStream_t stream, bool programmatic = false) {
  static_assert(std::is_trivially_copyable<Op>::value,
                "scan_apply: Op is copied to the kernel by value");
  // The sums of 0/1 values reach n: beyond INT32_MAX they would wrap (BlockScan, prefix +
  // aggregate, the 32-bit value field) and nothing would say so.
  if (n > INT32_MAX)
    throw std::invalid_argument("scatterconv::cuda::scan_apply: n = " + std::to_string(n) +
                                " items: the int32 prefix sums hold at most INT32_MAX = " +
                                std::to_string(INT32_MAX));
  if (tiles < 1 || n < 0 || n > int64_t(tiles) * kScanTile)
    throw std::invalid_argument("scatterconv::cuda::scan_apply: n = " + std::to_string(n) +
                                " items on " + std::to_string(tiles) + " tiles of " +
                                std::to_string(kScanTile));
  launch_kernel(programmatic, scan_apply_kernel<Op>, unsigned(tiles), kScanThreads, 0, stream,
                "scan_apply_kernel", op, n, state, tiles);
}

// The state of scan_apply launches: the ticket and the status words of a fixed tile count,
// zeroed once when allocated. Launches on one ScanBuffer must be stream-ordered (one stream, or
// one chain of graph nodes) and each launches all its tiles; one buffer per use keeps apart
// uses that need different tile counts or run concurrently.
class ScanBuffer {
 public:
  ScanBuffer() = default;
  explicit ScanBuffer(int64_t max_items) { reserve(max_items); }
  ScanBuffer(ScanBuffer&& o) noexcept
      : state_(std::move(o.state_)), tiles_(std::exchange(o.tiles_, 0)) {}
  ScanBuffer& operator=(ScanBuffer&& o) noexcept {
    if (this != &o) {
      state_ = std::move(o.state_);
      tiles_ = std::exchange(o.tiles_, 0);
    }
    return *this;
  }

  // Room for scans of up to max_items items (at least one tile). Only a larger tile count
  // allocates: a new state, zeroed (epochs start again), and every launch runs the new count;
  // a graph that holds the old one must be captured again. Allocates and synchronises: never
  // inside a stream capture.
  void reserve(int64_t max_items) {
    if (max_items < 0)
      throw std::invalid_argument("scatterconv::cuda::ScanBuffer: max_items = " +
                                  std::to_string(max_items) + " must be >= 0");
    const int64_t t = scan_tiles(max_items) > 0 ? scan_tiles(max_items) : 1;
    if (t <= tiles_) return;
    if (t > INT_MAX)
      throw std::invalid_argument("scatterconv::cuda::ScanBuffer: " + std::to_string(max_items) +
                                  " items need more tiles than a grid holds");
    tiles_ = 0;  // should the allocation throw, the buffer is empty, not inconsistent
    state_.release();
    state_.reserve(size_t(t) + 1);
    // The default stream, then a wait for it: the first launch (on any stream) finds the zeros.
    SCATTERCONV_CUDA_CHECK(
        cudaMemset(state_.data(), 0, sizeof(unsigned long long) * (size_t(t) + 1)));
    SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(nullptr));
    tiles_ = int(t);
  }

  int tiles() const { return tiles_; }
  int64_t max_items() const { return int64_t(tiles_) * kScanTile; }
  unsigned long long* state() { return state_.data(); }

 private:
  DeviceBuffer<unsigned long long> state_;
  int tiles_ = 0;
};

// The exclusive scan of op.value(0 .. n-1) with op's epilogue: one kernel of buf.tiles() blocks
// on `stream`. No allocation, no synchronisation: graph-capturable. Throws
// std::invalid_argument when n is negative, more than the buffer holds (reserve first: the
// tile count is the buffer's, the same in every launch) or more than INT32_MAX (see the top).
template <class Op>
void scan_apply(ScanBuffer& buf, int64_t n, const Op& op, cudaStream_t stream,
                bool programmatic = false) {
  if (buf.tiles() == 0)
    throw std::invalid_argument(
        "scatterconv::cuda::scan_apply: the ScanBuffer has no tiles (reserve it first)");
  if (n < 0 || n > buf.max_items())
    throw std::invalid_argument("scatterconv::cuda::scan_apply: n = " + std::to_string(n) +
                                " items, the ScanBuffer holds 0 .. " +
                                std::to_string(buf.max_items()) + " (" +
                                std::to_string(buf.tiles()) + " tiles)");
  launch_scan_apply(buf.state(), buf.tiles(), n, op, stream, programmatic);
}

}  // namespace scatterconv::cuda::detail
