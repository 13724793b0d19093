// The CUDA backend against the CPU backend: every operator, float and __half, both algorithms,
// both site-count modes, on randomized configurations; poisoned outputs, empty input, the
// paper's 504 x 504 grid at 5,124 active sites, argument checks, CUDA errors, steady-state
// allocations and CUDA-graph capture, capped output capacities (max_output_sites, the overflow
// flag). Exits 77 (skipped) where no GPU is present.
#define CATCH_CONFIG_RUNNER
#include <catch2/catch.hpp>

#include <cuda_fp16.h>
#include <cuda_runtime.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iterator>
#include <memory>
#include <random>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include <scatterconv/cuda/scatterconv_cuda.cuh>
#include <scatterconv/scatterconv.hpp>

#include "cuda_test_main.hpp"

// No `using namespace scatterconv;` at file scope: it would make `cuda` ambiguous with
// libcu++'s ::cuda in the code nvcc generates for CUB's kernels.
namespace sc = scatterconv;
namespace scu = scatterconv::cuda;
using sc::Conv2dParams;
using sc::SparseTensor;

namespace {

// SCATTERCONV_TEST_SEED, else a random seed, printed before the first draw. One stream feeds
// the cases in file order, so a seed replays a failure when the same cases run (the capacity
// cases reseed below, so that they replay alone).
std::mt19937& rng() {
  static std::mt19937 g([] {
    const char* env = std::getenv("SCATTERCONV_TEST_SEED");
    const uint32_t v = env ? uint32_t(std::strtoul(env, nullptr, 10)) : std::random_device{}();
    std::printf("cuda ops tests seed: %u (replay: SCATTERCONV_TEST_SEED=%u with the same test cases)\n", v, v);
    return v;
  }());
  return g;
}
int uniform_int(int lo, int hi) { return std::uniform_int_distribution<int>(lo, hi)(rng()); }
float uniform_real(float lo, float hi) { return std::uniform_real_distribution<float>(lo, hi)(rng()); }

// Random sites (raster order, no duplicates): a fraction `density` of the grid, half of them in
// clusters, so that taps both hit and miss neighbours.
SparseTensor<float> random_tensor(int batch, int height, int width, int channels, double density) {
  SparseTensor<float> t;
  t.batch = batch;
  t.height = height;
  t.width = width;
  t.channels = channels;
  const int64_t cells = int64_t(batch) * height * width;
  const int64_t want = std::max<int64_t>(1, int64_t(density * double(cells)));
  std::set<int64_t> keys;
  while (int64_t(keys.size()) < want) {
    const int b = uniform_int(0, batch - 1), y = uniform_int(0, height - 1), x = uniform_int(0, width - 1);
    keys.insert(sc::raster_key(b, y, x, height, width));
    if (uniform_int(0, 1)) {  // a neighbour or two
      for (int k = 0; k < 2 && int64_t(keys.size()) < want; ++k) {
        const int yy = std::clamp(y + uniform_int(-1, 1), 0, height - 1);
        const int xx = std::clamp(x + uniform_int(-1, 1), 0, width - 1);
        keys.insert(sc::raster_key(b, yy, xx, height, width));
      }
    }
  }
  for (int64_t k : keys) {
    const int64_t plane = int64_t(height) * width;
    t.coords.push_back(int32_t(k / plane));
    t.coords.push_back(int32_t(k % plane / width));
    t.coords.push_back(int32_t(k % width));
  }
  t.features.resize(size_t(t.num_sites()) * channels);
  for (auto& f : t.features) f = uniform_real(-1.f, 1.f);
  return t;
}

std::vector<float> random_vector(size_t n) {
  std::vector<float> v(n);
  for (auto& x : v) x = uniform_real(-1.f, 1.f);
  return v;
}

// Values exactly representable in half, so the CPU reference sees what the GPU sees.
void round_to_half(std::vector<float>& v) {
  for (auto& x : v) x = __half2float(__float2half_rn(x));
}
std::vector<__half> to_half(const std::vector<float>& v) {
  std::vector<__half> h(v.size());
  for (size_t i = 0; i < v.size(); ++i) h[i] = __float2half_rn(v[i]);
  return h;
}
template <class T>
std::vector<float> to_float(const std::vector<T>& v) {
  std::vector<float> f(v.size());
  for (size_t i = 0; i < v.size(); ++i) f[i] = scu::detail::Num<T>::to_float(v[i]);
  return f;
}
template <class T>
SparseTensor<T> convert(const SparseTensor<float>& t);
template <>
SparseTensor<float> convert<float>(const SparseTensor<float>& t) {
  return t;
}
// t's grid and sites with other features (another element type).
template <class A, class B>
SparseTensor<B> with_features(const SparseTensor<A>& t, std::vector<B> features) {
  SparseTensor<B> r;
  r.batch = t.batch;
  r.height = t.height;
  r.width = t.width;
  r.channels = t.channels;
  r.coords = t.coords;
  r.features = std::move(features);
  return r;
}
template <>
SparseTensor<__half> convert<__half>(const SparseTensor<float>& t) {
  return with_features(t, to_half(t.features));
}

template <class T>
struct DeviceArray {
  scu::DeviceBuffer<T> buf;
  DeviceArray() = default;
  explicit DeviceArray(const std::vector<float>& host) {
    buf.reserve(std::max<size_t>(host.size(), 1));
    std::vector<T> h(host.size());
    for (size_t i = 0; i < host.size(); ++i) h[i] = scu::detail::Num<T>::from_float(host[i]);
    SCATTERCONV_CUDA_CHECK(cudaMemcpy(buf.data(), h.data(), sizeof(T) * h.size(), cudaMemcpyHostToDevice));
  }
  const T* get() const { return buf.data(); }
};

template <class T>
constexpr double tolerance() {
  return std::is_same<T, float>::value ? 1e-5 : 1e-2;
}

// ||gpu - cpu|| / ||cpu||, NaN-aware (an unwritten poisoned element fails).
double relative_error(const std::vector<float>& gpu, const std::vector<float>& cpu) {
  REQUIRE(gpu.size() == cpu.size());
  double num = 0, den = 0;
  for (size_t i = 0; i < gpu.size(); ++i) {
    if (!std::isfinite(gpu[i])) return INFINITY;
    num += (double(gpu[i]) - cpu[i]) * (double(gpu[i]) - cpu[i]);
    den += double(cpu[i]) * cpu[i];
  }
  return den > 0 ? std::sqrt(num / den) : std::sqrt(num);
}

template <class T>
void check_same(const SparseTensor<T>& gpu, const SparseTensor<float>& cpu) {
  REQUIRE(gpu.batch == cpu.batch);
  REQUIRE(gpu.height == cpu.height);
  REQUIRE(gpu.width == cpu.width);
  REQUIRE(gpu.channels == cpu.channels);
  REQUIRE(gpu.num_sites() == cpu.num_sites());
  REQUIRE(gpu.coords == cpu.coords);
  const double err = relative_error(to_float(gpu.features), cpu.features);
  INFO("relative error " << err);
  REQUIRE(err <= tolerance<T>());
}

// Fills a device tensor's buffers with NaN (0xFF bytes) so that unwritten outputs show. Called
// on an output that a first call has sized: the second call reuses the buffers.
template <class T>
void poison(scu::DeviceSparseTensor<T>& t) {
  SCATTERCONV_CUDA_CHECK(cudaDeviceSynchronize());
  if (t.features.data())
    SCATTERCONV_CUDA_CHECK(cudaMemset(t.features.data(), 0xFF, sizeof(T) * t.features.capacity()));
  if (t.coords.data())
    SCATTERCONV_CUDA_CHECK(cudaMemset(t.coords.data(), 0xFF, sizeof(int32_t) * t.coords.capacity()));
  SCATTERCONV_CUDA_CHECK(cudaMemset(t.count.data(), 0xFF, sizeof(int32_t)));
  // The memsets ran on the legacy stream, which a non-blocking stream does not wait for.
  SCATTERCONV_CUDA_CHECK(cudaDeviceSynchronize());
}

enum class Op { sparse, submanifold, transposed };
const char* op_name(Op op) {
  return op == Op::sparse ? "sparse" : op == Op::submanifold ? "submanifold" : "transposed";
}

Conv2dParams random_params(Op op) {
  Conv2dParams p;
  for (int a = 0; a < 2; ++a) {
    if (op == Op::submanifold) {
      p.kernel[a] = 2 * uniform_int(0, 2) + 1;
      p.stride[a] = 1;
      p.dilation[a] = uniform_int(1, 2);
      p.padding[a] = p.dilation[a] * (p.kernel[a] - 1) / 2;
    } else {
      p.kernel[a] = uniform_int(1, 4);
      p.stride[a] = uniform_int(1, 3);
      p.dilation[a] = uniform_int(1, 2);
      p.padding[a] = uniform_int(0, 2);
    }
  }
  if (op == Op::transposed && uniform_int(0, 2) == 0) {  // PointPillars' kernel == stride
    p.kernel = p.stride;
    p.dilation = {1, 1};
    p.padding = {0, 0};
  }
  return p;
}

SparseTensor<float> cpu_op(Op op, const SparseTensor<float>& in, const std::vector<float>& w,
                           const std::vector<float>* bias, int cout, const Conv2dParams& p, bool relu) {
  const float* b = bias ? bias->data() : nullptr;
  switch (op) {
    case Op::sparse: return sc::cpu::sparse_conv2d(in, w.data(), b, cout, p, relu);
    case Op::submanifold: return sc::cpu::submanifold_conv2d(in, w.data(), b, cout, p, relu);
    default: return sc::cpu::sparse_conv_transpose2d(in, w.data(), b, cout, p, relu);
  }
}

template <class T>
void gpu_op(scu::Context& ctx, Op op, const scu::DeviceSparseTensor<T>& in, const T* w, const T* b,
            int cout, const Conv2dParams& p, bool relu, scu::DeviceSparseTensor<T>& out) {
  scu::ConvOptions o;
  o.relu = relu;
  switch (op) {
    case Op::sparse: scu::sparse_conv2d_into(ctx, in, w, b, cout, p, out, o); break;
    case Op::submanifold: {
      scu::DeviceSiteIndex index;
      scu::build_site_index(ctx, in, index);
      scu::submanifold_conv2d_into(ctx, in, index, w, b, cout, p, out, o);
      ctx.synchronize();  // index dies here
      break;
    }
    default: scu::sparse_conv_transpose2d_into(ctx, in, w, b, cout, p, out, o);
  }
}

// The variants compare_op runs: an algorithm and the options it sets, 0 for the host's choice
// (k: 64 input channels a step from 64 on; st: 3 stages where they fit; G: two tap groups on
// short grids where the loads are 16-byte, so on most of these small grids).
struct Variant {
  scu::Algo algo;
  bool half_only;  // options of the __half tile kernel only
  bool pipeline;   // Context::tiled_pipeline
  int k_chunk;     // Context::tiled_k_chunk
  int stages;      // Context::tiled_stages
  int tap_groups;  // Context::tiled_tap_groups
  bool fused;      // Context::fused_gemm_epilogue
  const char* what;
};
// Variants 5-9 pin one tap group, so that the one-group pipelined kernel with 16-byte loads,
// what production takes on every grid of 2 blocks per multiprocessor or more, stays covered for
// each step and stage choice; 10 and 12 force two. (Numbers as in earlier logs: 12 came last.)
constexpr Variant kVariants[] = {
    //        algo                     half   pipe   k   st  G  fused what
    /*  0 */ {scu::Algo::gemm_scatter, false, true,  0,  0, 0, true,  "gemm_scatter"},
    /*  1 */ {scu::Algo::tiled,        false, true,  0,  0, 0, true,  "tiled, the host's choices"},
    /*  2 */ {scu::Algo::tiled,        false, false, 0,  0, 0, true,  "tiled, single-stage"},
    /*  3 */ {scu::Algo::gather_gemm,  false, true,  0,  0, 0, true,  "gather_gemm, fused epilogue"},
    /*  4 */ {scu::Algo::automatic,    false, true,  0,  0, 0, true,  "automatic"},
    /*  5 */ {scu::Algo::tiled,        true,  true,  64, 0, 1, true,  "64 channels a step, one group"},
    /*  6 */ {scu::Algo::tiled,        true,  false, 64, 0, 1, true,  "single-stage, 64 channels a step"},
    /*  7 */ {scu::Algo::tiled,        true,  true,  32, 2, 1, true,  "2 stages, 32 channels a step, one group"},
    /*  8 */ {scu::Algo::tiled,        true,  true,  64, 2, 1, true,  "2 stages, 64 channels a step, one group"},
    /*  9 */ {scu::Algo::tiled,        true,  true,  0,  0, 1, true,  "one group, the host's step and stages"},
    /* 10 */ {scu::Algo::tiled,        true,  true,  64, 0, 2, true,  "two groups, 64 channels a step asked"},
    /* 11 */ {scu::Algo::gather_gemm,  false, true,  0,  0, 0, false, "gather_gemm, cuBLAS + epilogue kernel"},
    /* 12 */ {scu::Algo::tiled,        true,  true,  32, 2, 2, true,  "two groups, 2 stages, 32 channels a step"},
};

// Whether a __half layer with tiled_tap_groups = 2 must launch two tap groups: it takes the
// tiled kernel (not the one-to-one one), pipelined, with 16-byte loads (every buffer here comes
// from cudaMalloc) and the short tile over the rows launched. The conditions of docs/cuda.md,
// written out again, so that a host that stops choosing two groups fails here.
bool must_take_two_groups(const scu::Context& ctx, Op op, const Conv2dParams& p, int cin, int cout,
                          int64_t rows) {
  const auto dir = op == Op::transposed ? sc::ConvDirection::transposed : sc::ConvDirection::forward;
  const auto g = sc::TapGeometry::make(p, 1, 1, dir);  // the output grid plays no part in the path
  const bool tiled =
      scu::detail::choose_path<__half>(ctx, g, cin, cout, op == Op::submanifold) == scu::detail::Path::tiled;
  return tiled && ctx.tiled_pipeline && cin % 8 == 0 && cout % 8 == 0 && rows > 0 &&
         !scu::detail::tiled_f16_tall(ctx, rows, cout);
}

// Whether gather_gemm must take cuBLASLt's fused epilogue: sm_80 and up, every operand's rows
// 16-byte multiples (elsewhere the heuristic's answer is cuBLASLt's business, and the unfused
// fallback is checked for its result like any path).
bool must_fuse(const scu::Context& ctx, int cin, int cout, int64_t rows) {
  return ctx.compute_capability() >= 80 && cin % 8 == 0 && cout % 8 == 0 && rows > 0;
}

// One configuration: CPU reference vs GPU for every algorithm and site-count mode.
template <class T>
void compare_op(scu::Context& ctx, Op op, SparseTensor<float> in, int cout, const Conv2dParams& p,
                bool with_bias, bool relu) {
  auto w = random_vector(size_t(p.kernel_volume()) * in.channels * cout);
  auto bias = random_vector(size_t(cout));
  if (std::is_same<T, __half>::value) {
    round_to_half(in.features);
    round_to_half(w);
    round_to_half(bias);
  }
  const auto ref = cpu_op(op, in, w, with_bias ? &bias : nullptr, cout, p, relu);
  const DeviceArray<T> dw(w), db(bias);
  auto din = scu::to_device(ctx, convert<T>(in));
  const bool half = std::is_same<T, __half>::value;
  for (int variant = 0; variant < int(std::size(kVariants)); ++variant)
    for (auto count : {scu::SiteCount::host, scu::SiteCount::device}) {
      const Variant& v = kVariants[variant];
      if (!half && v.half_only) continue;
      ctx.algo = v.algo;
      ctx.site_count = count;
      ctx.tiled_pipeline = v.pipeline;
      ctx.tiled_k_chunk = v.k_chunk;
      ctx.tiled_stages = v.stages;
      ctx.tiled_tap_groups = v.tap_groups;
      ctx.fused_gemm_epilogue = v.fused;
      INFO(op_name(op) << " variant " << variant << " (" << v.what << ") count " << int(count) << " cin "
                       << in.channels << " cout " << cout << " k " << p.kernel[0] << "x" << p.kernel[1]
                       << " s " << p.stride[0] << "," << p.stride[1] << " p " << p.padding[0] << ","
                       << p.padding[1] << " d " << p.dilation[0] << "," << p.dilation[1] << " grid "
                       << in.batch << "x" << in.height << "x" << in.width << " sites "
                       << in.num_sites());
      scu::DeviceSparseTensor<T> out;
      gpu_op<T>(ctx, op, din, dw.get(), with_bias ? db.get() : nullptr, cout, p, relu, out);
      poison(out);
      const uint64_t two_groups_before = ctx.ws.tiled_two_group_launches;
      const uint64_t fused_before = ctx.ws.fused_gemm_calls;
      gpu_op<T>(ctx, op, din, dw.get(), with_bias ? db.get() : nullptr, cout, p, relu, out);
      check_same(scu::to_host(ctx, out), ref);
      // The device count too (to_host reads the host's count under SiteCount::host): every later
      // kernel reads it, whatever the mode.
      CHECK(scu::detail::read_count(ctx, out.count.data()) == ref.num_sites());
      // The paths a variant asks for ran (the host may decline them silently, right either way),
      // and none ran where the options rule it out.
      const bool two_groups = ctx.ws.tiled_two_group_launches > two_groups_before;
      const bool fused = ctx.ws.fused_gemm_calls > fused_before;
      INFO("rows " << out.rows() << ", two tap groups " << two_groups << ", fused epilogue " << fused);
      const bool may_split = half && v.pipeline && v.tap_groups != 1 &&
                             (v.algo == scu::Algo::tiled || v.algo == scu::Algo::automatic);
      if (!may_split) CHECK_FALSE(two_groups);
      if (half && v.algo == scu::Algo::tiled && v.tap_groups == 2 &&
          must_take_two_groups(ctx, op, p, in.channels, cout, out.rows()))
        CHECK(two_groups);
      const bool may_fuse = v.fused && (v.algo == scu::Algo::gather_gemm || v.algo == scu::Algo::automatic);
      if (!may_fuse) CHECK_FALSE(fused);
      if (v.algo == scu::Algo::gather_gemm && v.fused && must_fuse(ctx, in.channels, cout, out.rows()))
        CHECK(fused);
    }
  ctx.algo = scu::Algo::automatic;
  ctx.site_count = scu::SiteCount::host;
  ctx.tiled_pipeline = true;
  ctx.tiled_k_chunk = 0;
  ctx.tiled_stages = 0;
  ctx.tiled_tap_groups = 0;
  ctx.fused_gemm_epilogue = true;
}

// On a non-blocking stream of its own, with programmatic_launch on (off by default): where the
// device has it, the operators launch with PDL there (launch.cuh keeps plain launches on the
// legacy default stream), so the randomized cases cover the PDL path.
template <class T>
void randomized(Op op, int configs) {
  cudaStream_t stream = nullptr;
  SCATTERCONV_CUDA_CHECK(cudaStreamCreateWithFlags(&stream, cudaStreamNonBlocking));
  struct StreamGuard {
    cudaStream_t s;
    ~StreamGuard() { cudaStreamDestroy(s); }
  } guard{stream};
  scu::Context ctx(stream);
  ctx.programmatic_launch = true;
  for (int i = 0; i < configs; ++i) {
    const auto p = random_params(op);
    const int batch = uniform_int(1, 3), h = uniform_int(4, 40), w = uniform_int(4, 40);
    const int cin = uniform_int(1, 3) == 1 ? uniform_int(1, 20) : 8 * uniform_int(1, 6);
    const int cout = uniform_int(1, 3) == 1 ? uniform_int(1, 20) : 8 * uniform_int(1, 10);
    const auto in = random_tensor(batch, h, w, cin, uniform_real(0.02f, 0.5f));
    bool ok = true;
    try {
      if (op == Op::transposed) sc::conv_transpose_output_grid(h, w, p);
      else sc::conv_output_grid(h, w, p);
    } catch (const std::invalid_argument&) {
      ok = false;  // kernel does not fit: checked in the argument tests
    }
    if (!ok) continue;
    compare_op<T>(ctx, op, in, cout, p, uniform_int(0, 1) == 1, uniform_int(0, 1) == 1);
  }
}

}  // namespace

TEST_CASE("cuda operators match the CPU backend on random configurations (float)", "[cuda]") {
  randomized<float>(Op::sparse, 25);
  randomized<float>(Op::submanifold, 25);
  randomized<float>(Op::transposed, 25);
}

TEST_CASE("cuda operators match the CPU backend on random configurations (half)", "[cuda]") {
  randomized<__half>(Op::sparse, 20);
  randomized<__half>(Op::submanifold, 20);
  randomized<__half>(Op::transposed, 20);
}

TEMPLATE_TEST_CASE("cuda operators on the paper's 504 x 504 grid with 5,124 sites", "[cuda]",
                   float, __half) {
  scu::Context ctx;
  const auto in = random_tensor(1, 504, 504, 64, 5124.0 / (504.0 * 504.0));
  REQUIRE(in.num_sites() == 5124);
  Conv2dParams sub;  // 3x3, stride 1, padding 1
  sub.padding = {1, 1};
  Conv2dParams down = sub;  // 3x3, stride 2, padding 1
  down.stride = {2, 2};
  Conv2dParams up;  // 2x2, stride 2
  up.kernel = {2, 2};
  up.stride = {2, 2};
  compare_op<TestType>(ctx, Op::submanifold, in, 64, sub, true, true);
  compare_op<TestType>(ctx, Op::sparse, in, 128, down, true, true);
  compare_op<TestType>(ctx, Op::transposed, in, 64, up, true, false);
}

// The site pass is one scan + compaction kernel with a look-back over the tiles before each
// (sites.cuh): grids of one tile to several hundred (a warp reads 32 predecessors at a time),
// cell counts off the tile size, tiles empty, sparse and full. A 1x1 sparse conv's output sites
// are its input's, found by that pass; a 3x3 stride-2 one dilates them.
TEST_CASE("the site pass matches the CPU from one tile to hundreds", "[cuda]") {
  scu::Context ctx;
  Conv2dParams one;
  one.kernel = {1, 1};
  one.padding = {0, 0};
  Conv2dParams down;
  down.padding = {1, 1};
  down.stride = {2, 2};
  struct Grid { int batch, h, w; double density; };
  for (const Grid& g : {Grid{1, 7, 9, 0.5}, Grid{1, 64, 32, 1.0}, Grid{1, 64, 33, 1.0}, Grid{2, 300, 301, 0.01},
                        Grid{1, 700, 700, 0.002}, Grid{1, 257, 256, 0.9}, Grid{3, 200, 190, 0.0005}}) {
    INFO("grid " << g.batch << " x " << g.h << " x " << g.w << " density " << g.density << " ("
                 << (int64_t(g.batch) * g.h * g.w + 2047) / 2048 << " tiles of 2,048 cells)");
    const auto in = random_tensor(g.batch, g.h, g.w, 8, g.density);
    compare_op<float>(ctx, Op::sparse, in, 8, one, true, false);
    compare_op<float>(ctx, Op::sparse, in, 8, down, true, true);
  }
}

// One-to-one scatters (1x1 kernels, transposed kernel == stride): in __half the tiled and
// automatic variants take the one-to-one kernel (one_to_one.cuh), whose tile is 64, 32 or 16
// product columns (the widest dividing cout) and 32 or 64 input channels per step.
TEMPLATE_TEST_CASE("one-to-one scatters match the CPU", "[cuda]", float, __half) {
  scu::Context ctx;
  struct Case { int cin, cout, k, stride; bool transposed; };
  for (const Case& c : {Case{64, 128, 2, 2, true}, Case{128, 128, 4, 4, true}, Case{8, 16, 1, 1, true},
                        Case{24, 48, 3, 3, true}, Case{256, 96, 2, 2, true}, Case{72, 64, 1, 1, false},
                        Case{16, 32, 1, 2, false}}) {
    Conv2dParams p;
    p.kernel = {c.k, c.k};
    p.stride = {c.stride, c.stride};
    p.padding = {0, 0};
    INFO("cin " << c.cin << " cout " << c.cout << " kernel " << c.k << " stride " << c.stride
                << (c.transposed ? " transposed" : " sparse"));
    const auto in = random_tensor(2, 37, 45, c.cin, 0.2);
    compare_op<TestType>(ctx, c.transposed ? Op::transposed : Op::sparse, in, c.cout, p, true, true);
    if (c.k == 1 && c.stride == 1) compare_op<TestType>(ctx, Op::submanifold, in, c.cout, p, true, false);
  }
}

TEMPLATE_TEST_CASE("cuda operators on empty input", "[cuda]", float, __half) {
  scu::Context ctx;
  SparseTensor<float> empty;
  empty.height = 9;
  empty.width = 7;
  empty.channels = 5;
  Conv2dParams p;
  p.padding = {1, 1};
  for (auto algo : {scu::Algo::gemm_scatter, scu::Algo::tiled, scu::Algo::gather_gemm}) {
    ctx.algo = algo;
    for (Op op : {Op::sparse, Op::submanifold, Op::transposed})
      compare_op<TestType>(ctx, op, empty, 6, p, true, true);
  }
  // The one-to-one layers (1x1; transposed kernel == stride) with channels the one-to-one kernel
  // takes in half (cin % 8, cout % 16): its path's empty output, count included.
  empty.channels = 16;
  Conv2dParams one, up;
  one.kernel = {1, 1};
  up.kernel = up.stride = {2, 2};
  // (compare_op runs every algorithm variant)
  compare_op<TestType>(ctx, Op::submanifold, empty, 16, one, true, true);
  compare_op<TestType>(ctx, Op::sparse, empty, 16, one, true, true);
  compare_op<TestType>(ctx, Op::transposed, empty, 16, up, true, true);
}

TEMPLATE_TEST_CASE("submanifold reuses the output index of a sparse conv", "[cuda]", float, __half) {
  scu::Context ctx;
  auto in = random_tensor(2, 30, 26, 16, 0.1);
  auto w1 = random_vector(9 * 16 * 24), w2 = random_vector(9 * 24 * 24), b = random_vector(24);
  if (std::is_same<TestType, __half>::value) {
    round_to_half(in.features);
    round_to_half(w1);
    round_to_half(w2);
    round_to_half(b);
  }
  Conv2dParams down;
  down.stride = {2, 2};
  down.padding = {1, 1};
  Conv2dParams sub;
  sub.padding = {1, 1};
  auto mid = sc::cpu::sparse_conv2d(in, w1.data(), b.data(), 24, down, true);
  if (std::is_same<TestType, __half>::value) round_to_half(mid.features);
  const auto ref = sc::cpu::submanifold_conv2d(mid, w2.data(), b.data(), 24, sub, true);
  const DeviceArray<TestType> dw1(w1), dw2(w2), db(b);
  for (auto count : {scu::SiteCount::host, scu::SiteCount::device}) {
    ctx.site_count = count;
    auto din = scu::to_device(ctx, convert<TestType>(in));
    scu::DeviceSiteIndex index;
    auto dmid = scu::sparse_conv2d(ctx, din, dw1.get(), db.get(), 24, down, true, &index);
    auto dout = scu::submanifold_conv2d(ctx, dmid, index, dw2.get(), db.get(), 24, sub, true);
    check_same(scu::to_host(ctx, dout), ref);
  }
}

TEMPLATE_TEST_CASE("dense im2col + cuBLAS matches the CPU im2col", "[cuda]", float, __half) {
  scu::Context ctx;
  for (int i = 0; i < 6; ++i) {
    Conv2dParams p = random_params(Op::sparse);
    const int cin = uniform_int(1, 24), cout = uniform_int(1, 40), h = uniform_int(6, 30), w = uniform_int(6, 30);
    try {
      sc::conv_output_grid(h, w, p);
    } catch (const std::invalid_argument&) {
      continue;
    }
    sc::DenseTensor<float> in(uniform_int(1, 2), h, w, cin);
    for (auto& v : in.data) v = uniform_real(-1, 1);
    auto wt = random_vector(size_t(p.kernel_volume()) * cin * cout), b = random_vector(size_t(cout));
    if (std::is_same<TestType, __half>::value) {
      round_to_half(in.data);
      round_to_half(wt);
      round_to_half(b);
    }
    const auto ref = sc::dense::conv2d_im2col(in, wt.data(), b.data(), cout, p, true);
    sc::DenseTensor<TestType> hin(in.batch, h, w, cin);
    for (size_t k = 0; k < in.data.size(); ++k) hin.data[k] = scu::detail::Num<TestType>::from_float(in.data[k]);
    scu::DeviceDenseTensor<TestType> din;
    scu::to_device(ctx, hin, din);
    const DeviceArray<TestType> dw(wt), db(b);
    auto out = scu::to_host(ctx, scu::dense_conv2d_im2col(ctx, din, dw.get(), db.get(), cout, p, true));
    REQUIRE(out.height == ref.height);
    REQUIRE(out.width == ref.width);
    REQUIRE(relative_error(to_float(out.data), ref.data) <= tolerance<TestType>());
  }
}

namespace {

// The site grid a correct output index holds for the first n sites of t: row r at site r, -1
// elsewhere (in particular at the sites that did not fit).
std::vector<int32_t> expected_index(const SparseTensor<float>& t, int64_t n) {
  std::vector<int32_t> g(size_t(t.batch) * t.height * t.width, -1);
  for (int64_t r = 0; r < n; ++r)
    g[size_t(sc::raster_key(t.coords[3 * r], t.coords[3 * r + 1], t.coords[3 * r + 2], t.height,
                            t.width))] = int32_t(r);
  return g;
}

std::vector<int32_t> download_index(const scu::DeviceSiteIndex& ix) {
  std::vector<int32_t> g(size_t(ix.cells()));
  SCATTERCONV_CUDA_CHECK(cudaMemcpy(g.data(), ix.grid.data(), sizeof(int32_t) * g.size(),
                                    cudaMemcpyDeviceToHost));
  return g;
}

}  // namespace

TEMPLATE_TEST_CASE("sparse concat matches the CPU", "[cuda]", float, __half) {
  scu::Context ctx;
  // Channels 5 | 8 | 3: the element-wise gather; 8 | 16 | 24: 16-byte chunks for both types;
  // 4 | 8 | 12: chunks for float only (a half chunk is 8 channels).
  for (const auto& ch : std::vector<std::array<int, 3>>{{5, 8, 3}, {8, 16, 24}, {4, 8, 12}})
  for (auto count : {scu::SiteCount::host, scu::SiteCount::device}) {
    INFO("channels " << ch[0] << ", " << ch[1] << ", " << ch[2] << "; count " << int(count));
    const auto a = random_tensor(2, 20, 17, ch[0], 0.2), b = random_tensor(2, 20, 17, ch[1], 0.1),
               c = random_tensor(2, 20, 17, ch[2], 0.3);
    const auto ref = sc::sparse_concat<float>({&a, &b, &c});
    ctx.site_count = count;
    auto da = scu::to_device(ctx, convert<TestType>(a)), db = scu::to_device(ctx, convert<TestType>(b)),
         dc = scu::to_device(ctx, convert<TestType>(c));
    auto hf = ref;
    if (std::is_same<TestType, __half>::value) round_to_half(hf.features);
    // The union of sites: a mark kernel per input and the scan (no input indices given, or
    // concat_sites_from_indices off), or one kernel reading every input's index (all given).
    scu::DeviceSiteIndex ia, ib, ic;
    scu::build_site_index(ctx, da, ia);
    scu::build_site_index(ctx, db, ib);
    scu::build_site_index(ctx, dc, ic);
    const std::vector<const scu::DeviceSiteIndex*> indices{&ia, &ib, &ic}, none;
    struct Pass { const char* what; bool give, from_indices; };
    for (const Pass& pass : {Pass{"no indices given", false, true}, Pass{"indices given, one kernel", true, true},
                             Pass{"indices given, marked", true, false}}) {
      INFO("site pass: " << pass.what);
      ctx.concat_sites_from_indices = pass.from_indices;
      scu::DeviceSparseTensor<TestType> out;
      scu::DeviceSiteIndex index;
      scu::sparse_concat_into<TestType>(ctx, {&da, &db, &dc}, out, &index, pass.give ? indices : none);
      poison(out);
      SCATTERCONV_CUDA_CHECK(cudaMemset(index.grid.data(), 0x5A, sizeof(int32_t) * size_t(index.cells())));
      scu::sparse_concat_into<TestType>(ctx, {&da, &db, &dc}, out, &index, pass.give ? indices : none);
      check_same(scu::to_host(ctx, out), hf);
      CHECK(download_index(index) == expected_index(ref, ref.num_sites()));
    }
    ctx.concat_sites_from_indices = true;
    scu::DeviceSparseTensor<TestType> out;
    CHECK_THROWS_WITH(scu::sparse_concat_into<TestType>(ctx, {&da, &db, &dc}, out, &ib, indices),
                      Catch::Contains("input_indices[1] must not be the output index"));
  }
}

// Holds a stream for about `cycles` clock ticks: what runs behind it is late, so a missing wait
// on it shows.
__global__ void spin_kernel(long long cycles) {
  const long long t0 = clock64();
  while (clock64() - t0 < cycles) {
  }
}

TEMPLATE_TEST_CASE("site passes apart, on a second context's stream ahead of the products, give the CPU's outputs",
                   "[cuda]", float, __half) {
  // A chain as the detector's: a stride-2 sparse conv, a submanifold conv on its sites, a 2x2
  // s2 transposed conv back to the input grid, the concat of that with the input. Every site
  // pass on `sites` (its own stream), each products half on `ctx`, waiting on an event after its
  // own pass only: the sites stream runs the whole chain's passes before any product is made.
  cudaStream_t s_main = nullptr, s_sites = nullptr;
  SCATTERCONV_CUDA_CHECK(cudaStreamCreateWithFlags(&s_main, cudaStreamNonBlocking));
  SCATTERCONV_CUDA_CHECK(cudaStreamCreateWithFlags(&s_sites, cudaStreamNonBlocking));
  cudaEvent_t ev[3];
  for (auto& e : ev) SCATTERCONV_CUDA_CHECK(cudaEventCreateWithFlags(&e, cudaEventDisableTiming));
  {
    scu::Context ctx(s_main), sites(s_sites);
    constexpr bool half = std::is_same<TestType, __half>::value;
    auto in = random_tensor(2, 30, 26, 16, 0.15);
    auto w1 = random_vector(9 * 16 * 24), w2 = random_vector(9 * 24 * 24), w3 = random_vector(4 * 24 * 16),
         b = random_vector(24);
    if (half)
      for (auto* v : {&in.features, &w1, &w2, &w3, &b}) round_to_half(*v);
    Conv2dParams down, sub, up;
    down.stride = {2, 2};
    down.padding = {1, 1};
    sub.padding = {1, 1};
    up.kernel = up.stride = {2, 2};
    auto rmid = sc::cpu::sparse_conv2d(in, w1.data(), b.data(), 24, down, true);
    if (half) round_to_half(rmid.features);
    auto rsub = sc::cpu::submanifold_conv2d(rmid, w2.data(), b.data(), 24, sub, true);
    if (half) round_to_half(rsub.features);
    auto rup = sc::cpu::sparse_conv_transpose2d(rsub, w3.data(), b.data(), 16, up, false);
    if (half) round_to_half(rup.features);
    const auto rcat = sc::sparse_concat<float>({&rup, &in});
    const DeviceArray<TestType> dw1(w1), dw2(w2), dw3(w3), db(b);
    for (auto count : {scu::SiteCount::host, scu::SiteCount::device}) {
      INFO("count " << (count == scu::SiteCount::host ? "host" : "device"));
      ctx.site_count = sites.site_count = count;
      auto din = scu::to_device(ctx, convert<TestType>(in));
      scu::DeviceSiteIndex iin, imid, iup, icat;
      scu::build_site_index(ctx, din, iin);
      SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(s_main));
      scu::DeviceSparseTensor<TestType> mid, subt, upt, cat;
      scu::ConvOptions o1, o2;
      o1.relu = o2.relu = true;
      o1.input_index = &iin;
      o1.output_index = &imid;
      o2.input_index = &imid;
      o2.output_index = &iup;
      o2.relu = false;
      for (int run = 0; run < 2; ++run) {  // the second run on poisoned outputs and indices
        if (run == 1) {
          for (auto* t : {&mid, &subt, &upt, &cat}) poison(*t);
          for (auto* ix : {&imid, &iup, &icat})
            SCATTERCONV_CUDA_CHECK(cudaMemset(ix->grid.data(), 0x5A, sizeof(int32_t) * size_t(ix->cells())));
          SCATTERCONV_CUDA_CHECK(cudaDeviceSynchronize());  // the memsets are on the legacy stream
        }
        // With device counts nothing synchronises: the site passes start ~1 ms late, so a
        // products half that did not wait for its pass would read the poisoned sites.
        if (count == scu::SiteCount::device) {
          spin_kernel<<<1, 1, 0, s_sites>>>(2000000);
          SCATTERCONV_CUDA_CHECK(cudaGetLastError());
        }
        scu::sparse_conv2d_sites(sites, din, 24, down, mid, o1);
        SCATTERCONV_CUDA_CHECK(cudaEventRecord(ev[0], s_sites));
        scu::sparse_conv_transpose2d_sites(sites, mid, 16, up, upt, o2);
        SCATTERCONV_CUDA_CHECK(cudaEventRecord(ev[1], s_sites));
        scu::sparse_concat_sites<TestType>(sites, {&upt, &din}, cat, icat, {&iup, &iin});
        SCATTERCONV_CUDA_CHECK(cudaEventRecord(ev[2], s_sites));
        SCATTERCONV_CUDA_CHECK(cudaStreamWaitEvent(s_main, ev[0], 0));
        scu::sparse_conv2d_products(ctx, din, dw1.get(), db.get(), 24, down, mid, o1);
        scu::submanifold_conv2d_into(ctx, mid, imid, dw2.get(), db.get(), 24, sub, subt, o1);
        SCATTERCONV_CUDA_CHECK(cudaStreamWaitEvent(s_main, ev[1], 0));
        // The products' input is the submanifold conv's output: the sites the pass read (mid's).
        scu::sparse_conv_transpose2d_products(ctx, subt, dw3.get(), db.get(), 16, up, upt, o2);
        SCATTERCONV_CUDA_CHECK(cudaStreamWaitEvent(s_main, ev[2], 0));
        scu::sparse_concat_features<TestType>(ctx, {&upt, &din}, cat, icat, {&iup, &iin});
        SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(s_main));
        INFO("run " << run);
        check_same(scu::to_host(ctx, subt), rsub);
        check_same(scu::to_host(ctx, upt), rup);
        auto hcat = rcat;
        if (half) round_to_half(hcat.features);
        check_same(scu::to_host(ctx, cat), hcat);
        CHECK(download_index(icat) == expected_index(rcat, rcat.num_sites()));
      }
      // The products half refuses an output its site pass did not make, and a missing index.
      scu::DeviceSparseTensor<TestType> fresh;
      CHECK_THROWS_WITH(scu::sparse_conv2d_products(ctx, din, dw1.get(), db.get(), 24, down, fresh, o1),
                        Catch::Contains("run the site pass first"));
      scu::ConvOptions no_index = o1;
      no_index.output_index = nullptr;
      CHECK_THROWS_WITH(scu::sparse_conv2d_products(ctx, din, dw1.get(), db.get(), 24, down, mid, no_index),
                        Catch::Contains("output_index is null"));
      CHECK_THROWS_WITH(scu::sparse_concat_features<TestType>(ctx, {&upt, &din}, fresh, icat, {&iup, &iin}),
                        Catch::Contains("run sparse_concat_sites first"));
    }
  }
  for (auto& e : ev) cudaEventDestroy(e);
  cudaStreamDestroy(s_sites);
  cudaStreamDestroy(s_main);
}

TEST_CASE("cuda operators reject bad input like the CPU", "[cuda]") {
  scu::Context ctx;
  const auto in = random_tensor(1, 12, 12, 4, 0.2);
  auto din = scu::to_device(ctx, in);
  const DeviceArray<float> w(random_vector(25 * 4 * 4));
  Conv2dParams p;
  scu::DeviceSparseTensor<float> out;
  p.stride = {0, 1};
  CHECK_THROWS_AS(scu::sparse_conv2d_into(ctx, din, w.get(), nullptr, 4, p, out), std::invalid_argument);
  CHECK_THROWS_WITH(scu::sparse_conv2d_into(ctx, din, w.get(), nullptr, 4, p, out),
                    Catch::Contains("params.stride[0] (y) = 0 must be >= 1"));
  p = Conv2dParams{};
  CHECK_THROWS_AS(scu::sparse_conv2d_into(ctx, din, nullptr, nullptr, 4, p, out), std::invalid_argument);
  CHECK_THROWS_AS(scu::sparse_conv2d_into(ctx, din, w.get(), nullptr, 0, p, out), std::invalid_argument);
  CHECK_THROWS_AS(scu::sparse_conv2d_into(ctx, din, w.get(), nullptr, 4, p, din), std::invalid_argument);
  p.kernel = {20, 20};  // does not fit the 12 x 12 grid
  CHECK_THROWS_AS(scu::sparse_conv2d_into(ctx, din, w.get(), nullptr, 4, p, out), std::invalid_argument);
  Conv2dParams even;
  even.kernel = {2, 2};
  CHECK_THROWS_WITH(scu::submanifold_conv2d(ctx, din, w.get(), nullptr, 4, even),
                    Catch::Contains("must be odd for submanifold conv"));
  Conv2dParams nopad;  // 3x3 without padding 1
  CHECK_THROWS_WITH(scu::submanifold_conv2d(ctx, din, w.get(), nullptr, 4, nopad),
                    Catch::Contains("must be dilation * (kernel - 1) / 2"));
  scu::DeviceSiteIndex wrong;
  wrong.shape(1, 11, 12);
  Conv2dParams same;
  same.padding = {1, 1};
  CHECK_THROWS_WITH(scu::submanifold_conv2d(ctx, din, wrong, w.get(), nullptr, 4, same),
                    Catch::Contains("does not describe the sites of input"));
  // Host tensors are validated on the way to the device; device tensors on request.
  auto bad = in;
  std::swap(bad.coords[0], bad.coords[3]);
  std::swap(bad.coords[1], bad.coords[4]);
  std::swap(bad.coords[2], bad.coords[5]);
  CHECK_THROWS_WITH(scu::to_device(ctx, bad), Catch::Contains("raster order"));
  auto dbad = scu::to_device(ctx, bad, /*validate=*/false);
  ctx.validate_inputs = true;
  CHECK_THROWS_WITH(scu::sparse_conv2d_into(ctx, dbad, w.get(), nullptr, 4, same, out),
                    Catch::Contains("raster order"));
  CHECK_NOTHROW(scu::sparse_conv2d_into(ctx, din, w.get(), nullptr, 4, same, out));
}

TEST_CASE("CUDA failures raise cuda::Error naming the call, file and line", "[cuda]") {
  try {
    SCATTERCONV_CUDA_CHECK(cudaSetDevice(123456));
    FAIL("no throw");
  } catch (const scu::Error& e) {
    CHECK(e.call().find("cudaSetDevice") != std::string::npos);
    CHECK(e.file().find("test_cuda_ops.cu") != std::string::npos);
    CHECK(e.line() > 0);
    CHECK(std::string(e.what()).find("cudaSetDevice(123456)") != std::string::npos);
  }
  cudaGetLastError();
  try {
    SCATTERCONV_CUBLAS_CHECK(cublasSetStream(nullptr, nullptr));
    FAIL("no throw");
  } catch (const scu::Error& e) {
    CHECK(std::string(e.what()).find("CUBLAS_STATUS_NOT_INITIALIZED") != std::string::npos);
  }
}

// The layer shapes of the chains below: a 3x3 stride-2 sparse conv down, 3x3 submanifold convs,
// a 2x2 stride-2 transposed conv back up.
struct ChainShapes {
  Conv2dParams down, sub, up;
  ChainShapes() {
    down.stride = {2, 2};
    down.padding = {1, 1};
    sub.padding = {1, 1};
    up.kernel = {2, 2};
    up.stride = {2, 2};
  }
};

TEMPLATE_TEST_CASE("steady-state calls allocate nothing; a captured graph replays new frames",
                   "[cuda]", float, __half) {
  scu::Context ctx;
  cudaStream_t stream;
  SCATTERCONV_CUDA_CHECK(cudaStreamCreateWithFlags(&stream, cudaStreamNonBlocking));
  ctx.set_stream(stream);
  ctx.site_count = scu::SiteCount::device;
  const int cin = 16, cmid = 32;
  const ChainShapes shapes;
  const Conv2dParams &down = shapes.down, &sub = shapes.sub, &up = shapes.up;
  auto w1 = random_vector(9 * cin * cmid), w2 = random_vector(9 * cmid * cmid),
       w3 = random_vector(4 * cmid * cin), b = random_vector(cmid);
  if (std::is_same<TestType, __half>::value) {
    round_to_half(w1);
    round_to_half(w2);
    round_to_half(w3);
    round_to_half(b);
  }
  const DeviceArray<TestType> dw1(w1), dw2(w2), dw3(w3), db(b);
  const int64_t capacity = 600;
  scu::DeviceSparseTensor<TestType> in, mid, mid2, out;
  scu::DeviceSiteIndex index;
  auto frame = [&](const SparseTensor<float>& host) {
    scu::to_device(ctx, convert<TestType>(host), in, true, capacity);
    in.num_sites = -1;  // the graph must read the count from the device
  };
  auto network = [&]() {
    scu::ConvOptions o;
    o.relu = true;
    o.output_index = &index;
    scu::sparse_conv2d_into(ctx, in, dw1.get(), db.get(), cmid, down, mid, o);
    scu::submanifold_conv2d_into(ctx, mid, index, dw2.get(), db.get(), cmid, sub, mid2, o);
    scu::ConvOptions u;
    u.input_index = &index;
    scu::sparse_conv_transpose2d_into(ctx, mid2, dw3.get(), nullptr, cin, up, out, u);
  };
  auto reference = [&](SparseTensor<float> host) {
    if (std::is_same<TestType, __half>::value) round_to_half(host.features);
    auto m = sc::cpu::sparse_conv2d(host, w1.data(), b.data(), cmid, down, true);
    if (std::is_same<TestType, __half>::value) round_to_half(m.features);
    auto m2 = sc::cpu::submanifold_conv2d(m, w2.data(), b.data(), cmid, sub, true);
    if (std::is_same<TestType, __half>::value) round_to_half(m2.features);
    return sc::cpu::sparse_conv_transpose2d(m2, w3.data(), nullptr, cin, up, false);
  };
  const auto f0 = random_tensor(1, 48, 40, cin, 0.25);
  REQUIRE(f0.num_sites() <= capacity);
  frame(f0);
  network();  // sizes every buffer
  ctx.synchronize();
  check_same(scu::to_host(ctx, out), reference(f0));
  const int64_t before = scu::allocation_count();
  network();
  ctx.synchronize();
  CHECK(scu::allocation_count() == before);

  cudaGraph_t graph;
  cudaGraphExec_t exec;
  SCATTERCONV_CUDA_CHECK(cudaStreamBeginCapture(stream, cudaStreamCaptureModeGlobal));
  network();
  SCATTERCONV_CUDA_CHECK(cudaStreamEndCapture(stream, &graph));
  SCATTERCONV_CUDA_CHECK(cudaGraphInstantiateWithFlags(&exec, graph, 0));
  CHECK(scu::allocation_count() == before);
  // New frames, other sites and counts, same buffers: copy in, replay, compare.
  for (double density : {0.1, 0.3, 0.0, 0.02}) {
    auto f = random_tensor(1, 48, 40, cin, std::max(density, 0.01));
    if (density == 0.0) {  // an empty frame
      f.coords.clear();
      f.features.clear();
    }
    REQUIRE(f.num_sites() <= capacity);
    frame(f);
    SCATTERCONV_CUDA_CHECK(cudaGraphLaunch(exec, stream));
    SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(stream));
    check_same(scu::to_host(ctx, out), reference(f));
  }
  CHECK(scu::allocation_count() == before);
  cudaGraphExecDestroy(exec);
  cudaGraphDestroy(graph);
  ctx.set_stream(nullptr);
  cudaStreamDestroy(stream);
}

// Programmatic dependent launch (launch.cuh): each kernel launched while the one before it runs,
// waiting on the device for its inputs. A kernel that touched memory before its wait would race
// with its predecessor; the outputs would then differ from plain launches now and then. So: a
// chain of every operator kind, eager and replayed from a graph many times on new frames, with
// PDL against the same chain launched plainly (bitwise) and against the CPU.
TEMPLATE_TEST_CASE("programmatic launches give the outputs of plain launches, eager and replayed",
                   "[cuda][pdl]", float, __half) {
  const bool half = std::is_same<TestType, __half>::value;
  const int cin = 16, cmid = 64;
  const ChainShapes shapes;
  const Conv2dParams &down = shapes.down, &sub = shapes.sub, &up = shapes.up;
  auto w1 = random_vector(9 * cin * cmid), w2 = random_vector(9 * cmid * cmid),
       w3 = random_vector(9 * cmid * cmid), w4 = random_vector(4 * cmid * cin), b = random_vector(cmid);
  if (half)
    for (auto* v : {&w1, &w2, &w3, &w4, &b}) round_to_half(*v);
  const DeviceArray<TestType> dw1(w1), dw2(w2), dw3(w3), dw4(w4), db(b);
  const int64_t capacity = 900;
  struct Chain {
    scu::Context ctx;
    cudaStream_t stream = nullptr;
    scu::DeviceSparseTensor<TestType> in, a, b, c, d, cat;
    scu::DeviceSiteIndex index;
    cudaGraphExec_t exec = nullptr;
  };
  std::unique_ptr<Chain> runs[2];  // [0]: PDL, [1]: plain
  for (int k = 0; k < 2; ++k) {
    runs[k] = std::make_unique<Chain>();
    SCATTERCONV_CUDA_CHECK(cudaStreamCreateWithFlags(&runs[k]->stream, cudaStreamNonBlocking));
    runs[k]->ctx.set_stream(runs[k]->stream);
    runs[k]->ctx.site_count = scu::SiteCount::device;
    runs[k]->ctx.programmatic_launch = k == 0;
  }
  const bool supported = runs[0]->ctx.programmatic_launch_supported();
  std::printf("programmatic dependent launch: %s\n",
              supported ? "supported here: the PDL chain uses it"
                        : "not supported here (below sm_90 or CUDA 12.3): both chains launch plainly");
  CHECK(runs[0]->ctx.programmatic() == supported);
  CHECK_FALSE(runs[1]->ctx.programmatic());
  auto chain = [&](Chain& r) {
    scu::ConvOptions o;
    o.relu = true;
    o.output_index = &r.index;
    scu::sparse_conv2d_into(r.ctx, r.in, dw1.get(), db.get(), cmid, down, r.a, o);
    scu::submanifold_conv2d_into(r.ctx, r.a, r.index, dw2.get(), db.get(), cmid, sub, r.b, o);
    scu::submanifold_conv2d_into(r.ctx, r.b, r.index, dw3.get(), db.get(), cmid, sub, r.c, o);
    scu::ConvOptions u;
    u.input_index = &r.index;
    scu::sparse_conv_transpose2d_into(r.ctx, r.c, dw4.get(), nullptr, cin, up, r.d, u);
    scu::sparse_concat_into<TestType>(r.ctx, {&r.d, &r.in}, r.cat);
  };
  auto reference = [&](SparseTensor<float> host) {
    if (half) round_to_half(host.features);
    auto m = sc::cpu::sparse_conv2d(host, w1.data(), b.data(), cmid, down, true);
    if (half) round_to_half(m.features);
    auto m2 = sc::cpu::submanifold_conv2d(m, w2.data(), b.data(), cmid, sub, true);
    if (half) round_to_half(m2.features);
    auto m3 = sc::cpu::submanifold_conv2d(m2, w3.data(), b.data(), cmid, sub, true);
    if (half) round_to_half(m3.features);
    auto d = sc::cpu::sparse_conv_transpose2d(m3, w4.data(), nullptr, cin, up, false);
    if (half) round_to_half(d.features);
    return sc::sparse_concat<float>({&d, &host});
  };
  auto load = [&](Chain& r, const SparseTensor<float>& host) {
    scu::to_device(r.ctx, convert<TestType>(host), r.in, true, capacity);
    r.in.num_sites = -1;  // the graph reads the count from the device
  };
  auto compare = [&](const SparseTensor<float>& host) {
    const auto p = scu::to_host(runs[0]->ctx, runs[0]->cat), q = scu::to_host(runs[1]->ctx, runs[1]->cat);
    REQUIRE(p.coords == q.coords);
    REQUIRE(to_float(p.features) == to_float(q.features));  // bitwise (no NaN: check_same below)
    check_same(p, reference(host));
  };
  // Eager: the first calls size every buffer; then frames of other densities.
  for (double density : {0.3, 0.05, 0.2}) {
    const auto f = random_tensor(1, 48, 40, cin, density);
    REQUIRE(f.num_sites() <= capacity);
    for (auto& r : runs) {
      load(*r, f);
      chain(*r);
      if (r->cat.features.data()) poison(r->cat);
      load(*r, f);
      chain(*r);
      r->ctx.synchronize();
    }
    compare(f);
  }
  for (auto& r : runs) {
    cudaGraph_t graph;
    SCATTERCONV_CUDA_CHECK(cudaStreamBeginCapture(r->stream, cudaStreamCaptureModeGlobal));
    chain(*r);
    SCATTERCONV_CUDA_CHECK(cudaStreamEndCapture(r->stream, &graph));
    SCATTERCONV_CUDA_CHECK(cudaGraphInstantiateWithFlags(&r->exec, graph, 0));
    SCATTERCONV_CUDA_CHECK(cudaGraphDestroy(graph));
  }
  // Replays on new frames, each graph launched three times back to back before the check (a
  // replay racing with the one before it would show too).
  for (int frame = 0; frame < 24; ++frame) {
    const auto f = random_tensor(1, 48, 40, cin, 0.02 + 0.3 * uniform_real(0.f, 1.f));
    REQUIRE(f.num_sites() <= capacity);
    for (auto& r : runs) {
      load(*r, f);
      poison(r->cat);
      for (int rep = 0; rep < 3; ++rep) SCATTERCONV_CUDA_CHECK(cudaGraphLaunch(r->exec, r->stream));
      SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(r->stream));
    }
    compare(f);
  }
  for (auto& r : runs) {
    cudaGraphExecDestroy(r->exec);
    r->ctx.set_stream(nullptr);
    cudaStreamDestroy(r->stream);
  }
}

// ---- capped capacities (ConvOptions / ConcatOptions::max_output_sites) --------------------
namespace {

// The capacity cases draw from rng() reseeded with this: SCATTERCONV_TEST_SEED, else random;
// printed. (They come last in the file and reseed, so they replay alone as well.)
void reseed_for_capacity_tests() {
  static const uint32_t seed = [] {
    const char* env = std::getenv("SCATTERCONV_TEST_SEED");
    const uint32_t v = env ? uint32_t(std::strtoul(env, nullptr, 10)) : std::random_device{}();
    std::printf("capacity tests seed: %u (replay: SCATTERCONV_TEST_SEED=%u)\n", v, v);
    return v;
  }();
  rng().seed(seed);
}

int32_t read_int(const int32_t* p) {
  int32_t v = 0;
  SCATTERCONV_CUDA_CHECK(cudaMemcpy(&v, p, sizeof v, cudaMemcpyDeviceToHost));
  return v;
}
void write_int(int32_t* p, int32_t v) {
  SCATTERCONV_CUDA_CHECK(cudaMemcpy(p, &v, sizeof v, cudaMemcpyHostToDevice));
}

// The first n sites of t (raster order): what an output capped at n must hold.
SparseTensor<float> first_sites(const SparseTensor<float>& t, int64_t n) {
  SparseTensor<float> p = t;
  p.coords.resize(size_t(n) * 3);
  p.features.resize(size_t(n) * size_t(t.channels));
  return p;
}

template <class T>
SparseTensor<float> to_float_tensor(const SparseTensor<T>& t) {
  return with_features(t, to_float(t.features));
}

template <class T>
void capped_conv(scu::Context& ctx, Op op, const scu::DeviceSparseTensor<T>& in, const T* w,
                 const T* b, int cout, const Conv2dParams& p, bool relu, int64_t cap,
                 int32_t* overflow, int32_t* needed, scu::DeviceSparseTensor<T>& out,
                 scu::DeviceSiteIndex& index) {
  scu::ConvOptions o;
  o.relu = relu;
  o.output_index = &index;
  o.max_output_sites = cap;
  o.overflow = overflow;
  o.needed_sites = needed;
  if (op == Op::sparse) scu::sparse_conv2d_into(ctx, in, w, b, cout, p, out, o);
  else scu::sparse_conv_transpose2d_into(ctx, in, w, b, cout, p, out, o);
}

// One random sparse / transposed layer under every algorithm: caps that hold the output give
// the uncapped result; a cap below the count sets the flag, keeps the first cap sites (with
// their correct values), leaves no row >= cap in the index, and the layers after it (a
// submanifold conv through that index, a concat) compute on exactly those sites; with host
// counts a cap below the count throws unless a flag is given.
template <class T>
void capped_layer(scu::Context& ctx, Op op) {
  Conv2dParams p;
  int h = 0, wd = 0;
  for (;;) {  // a kernel that fits the grid
    p = random_params(op);
    h = uniform_int(5, 36);
    wd = uniform_int(5, 36);
    try {
      if (op == Op::transposed) sc::conv_transpose_output_grid(h, wd, p);
      else sc::conv_output_grid(h, wd, p);
      break;
    } catch (const std::invalid_argument&) {
    }
  }
  const int cin = 8 * uniform_int(1, 4), cout = 8 * uniform_int(1, 4);
  auto in = random_tensor(uniform_int(1, 2), h, wd, cin, uniform_real(0.05f, 0.4f));
  auto w = random_vector(size_t(p.kernel_volume()) * cin * cout), bias = random_vector(size_t(cout));
  auto wsub = random_vector(size_t(9) * cout * cout);
  if (std::is_same<T, __half>::value) {
    round_to_half(in.features);
    round_to_half(w);
    round_to_half(bias);
    round_to_half(wsub);
  }
  const auto ref = cpu_op(op, in, w, &bias, cout, p, true);
  const int64_t n = ref.num_sites();
  const DeviceArray<T> dw(w), db(bias), dwsub(wsub);
  const auto din = scu::to_device(ctx, convert<T>(in));
  scu::DeviceBuffer<int32_t> flags;  // [0] overflow, [1] needed sites
  flags.reserve(2);
  int32_t* const overflow = flags.data();
  int32_t* const needed = flags.data() + 1;
  Conv2dParams same;
  same.padding = {1, 1};
  for (auto algo : {scu::Algo::gemm_scatter, scu::Algo::tiled, scu::Algo::gather_gemm, scu::Algo::automatic}) {
    ctx.algo = algo;
    INFO(op_name(op) << " algo " << int(algo) << " cin " << cin << " cout " << cout << " k " << p.kernel[0] << "x"
                     << p.kernel[1] << " s " << p.stride[0] << "," << p.stride[1] << " p " << p.padding[0] << ","
                     << p.padding[1] << " d " << p.dilation[0] << "," << p.dilation[1] << " grid " << in.batch << "x"
                     << h << "x" << wd << ": " << in.num_sites() << " input sites, " << n << " output sites");
    ctx.site_count = scu::SiteCount::device;
    scu::DeviceSparseTensor<T> out, sub, cat;
    scu::DeviceSiteIndex index;
    capped_conv<T>(ctx, op, din, dw.get(), db.get(), cout, p, true, -1, nullptr, nullptr, out, index);
    const int64_t bound = out.capacity;
    REQUIRE(bound >= n);
    // Caps that hold every site: the uncapped result, the flag untouched, the needed count.
    for (int64_t cap : {n, n + uniform_int(1, 40), bound + 3}) {
      INFO("cap " << cap << " (bound " << bound << ")");
      poison(out);
      write_int(overflow, 0);
      write_int(needed, -5);
      capped_conv<T>(ctx, op, din, dw.get(), db.get(), cout, p, true, cap, overflow, needed, out, index);
      CHECK(out.capacity == std::min(bound, cap));
      CHECK(out.num_sites == -1);
      CHECK(read_int(overflow) == 0);
      CHECK(read_int(needed) == n);
      check_same(scu::to_host(ctx, out), ref);
      CHECK(download_index(index) == expected_index(ref, n));
    }
    write_int(overflow, 1);  // the flag is only ever set: a fitting call leaves a 1 alone
    capped_conv<T>(ctx, op, din, dw.get(), db.get(), cout, p, true, n, overflow, nullptr, out, index);
    CHECK(read_int(overflow) == 1);
    if (n == 0) continue;
    // A cap below the count.
    const int64_t cap = uniform_int(0, int(n) - 1);
    INFO("cap " << cap << " < " << n << " sites");
    poison(out);
    write_int(overflow, 0);
    write_int(needed, -5);
    capped_conv<T>(ctx, op, din, dw.get(), db.get(), cout, p, true, cap, overflow, needed, out, index);
    CHECK(out.capacity == cap);
    CHECK(read_int(overflow) == 1);
    CHECK(read_int(needed) == n);
    CHECK(read_int(out.count.data()) == cap);
    const auto kept = scu::to_host(ctx, out);
    check_same(kept, first_sites(ref, cap));
    const auto grid = download_index(index);
    CHECK(grid == expected_index(ref, cap));
    CHECK(*std::max_element(grid.begin(), grid.end()) < cap);
    // Downstream: a submanifold conv through the capped index and a concat see exactly the
    // sites that fit (their reference is the CPU on the clamped output as the GPU holds it).
    const auto keptf = to_float_tensor(kept);
    scu::ConvOptions so;
    so.relu = true;
    scu::submanifold_conv2d_into(ctx, out, index, dwsub.get(), db.get(), cout, same, sub, so);
    check_same(scu::to_host(ctx, sub), sc::cpu::submanifold_conv2d(keptf, wsub.data(), bias.data(), cout, same, true));
    scu::sparse_concat_into<T>(ctx, {&out, &out}, cat);
    CHECK(cat.capacity == std::min<int64_t>(2 * cap, int64_t(ref.batch) * ref.height * ref.width));
    check_same(scu::to_host(ctx, cat), sc::sparse_concat<float>({&keptf, &keptf}));
    // Host counts: a cap below the count throws without a flag, clamps with one; a cap that
    // holds the count is exact.
    ctx.site_count = scu::SiteCount::host;
    const char* name = op == Op::sparse ? "cuda::sparse_conv2d" : "cuda::sparse_conv_transpose2d";
    try {
      capped_conv<T>(ctx, op, din, dw.get(), db.get(), cout, p, true, cap, nullptr, nullptr, out, index);
      FAIL_CHECK("no SiteCapacityExceeded for " << n << " sites over a cap of " << cap);
    } catch (const scu::SiteCapacityExceeded& e) {
      CHECK(e.sites() == n);
      CHECK(e.cap() == cap);
      CHECK(e.op() == name);
      CHECK_THAT(e.what(), Catch::Contains(std::string(name) + ": " + std::to_string(n) +
                                           " output sites exceed max_output_sites = " + std::to_string(cap)));
    }
    write_int(overflow, 0);
    capped_conv<T>(ctx, op, din, dw.get(), db.get(), cout, p, true, cap, overflow, nullptr, out, index);
    CHECK(out.num_sites == cap);
    CHECK(index.num_sites == cap);
    CHECK(read_int(overflow) == 1);
    check_same(scu::to_host(ctx, out), first_sites(ref, cap));
    CHECK(download_index(index) == expected_index(ref, cap));
    capped_conv<T>(ctx, op, din, dw.get(), db.get(), cout, p, true, n, nullptr, needed, out, index);
    CHECK(out.num_sites == n);
    CHECK(read_int(needed) == n);
    check_same(scu::to_host(ctx, out), ref);
  }
  // Refused: a cap with device counts but no flag, a cap below -1.
  ctx.site_count = scu::SiteCount::device;
  scu::DeviceSparseTensor<T> out;
  scu::DeviceSiteIndex index;
  CHECK_THROWS_WITH(capped_conv<T>(ctx, op, din, dw.get(), db.get(), cout, p, true, n, nullptr, nullptr, out, index),
                    Catch::Contains("with SiteCount::device needs an overflow flag"));
  CHECK_THROWS_AS(capped_conv<T>(ctx, op, din, dw.get(), db.get(), cout, p, true, n, nullptr, nullptr, out, index),
                  std::invalid_argument);
  CHECK_THROWS_WITH(capped_conv<T>(ctx, op, din, dw.get(), db.get(), cout, p, true, -2, overflow, nullptr, out, index),
                    Catch::Contains("max_output_sites = -2 must be >= 0, or -1 for no cap"));
  ctx.algo = scu::Algo::automatic;
  ctx.site_count = scu::SiteCount::host;
}

}  // namespace

TEMPLATE_TEST_CASE("a capped output capacity: exact when the sites fit, flagged and clamped when not",
                   "[cuda][capacity]", float, __half) {
  reseed_for_capacity_tests();
  scu::Context ctx;
  for (int i = 0; i < 4; ++i) {
    capped_layer<TestType>(ctx, Op::sparse);
    capped_layer<TestType>(ctx, Op::transposed);
  }
}

TEMPLATE_TEST_CASE("a capped concat: exact when the union fits, flagged and clamped when not", "[cuda][capacity]",
                   float, __half) {
  reseed_for_capacity_tests();
  scu::Context ctx;
  for (int i = 0; i < 4; ++i) {
    const int b = uniform_int(1, 2), h = uniform_int(4, 30), w = uniform_int(4, 30);
    auto x = random_tensor(b, h, w, uniform_int(1, 9), uniform_real(0.05f, 0.4f));
    auto y = random_tensor(b, h, w, uniform_int(1, 9), uniform_real(0.05f, 0.4f));
    if (std::is_same<TestType, __half>::value) {
      round_to_half(x.features);
      round_to_half(y.features);
    }
    const auto ref = sc::sparse_concat<float>({&x, &y});
    const int64_t n = ref.num_sites();
    INFO("concat of " << x.num_sites() << " and " << y.num_sites() << " sites: " << n);
    const auto dx = scu::to_device(ctx, convert<TestType>(x)), dy = scu::to_device(ctx, convert<TestType>(y));
    scu::DeviceBuffer<int32_t> flags;
    flags.reserve(2);
    scu::DeviceSparseTensor<TestType> out;
    scu::DeviceSiteIndex index;
    scu::ConcatOptions o;
    o.overflow = flags.data();
    o.needed_sites = flags.data() + 1;
    ctx.site_count = scu::SiteCount::device;
    for (int64_t cap : {n, int64_t(uniform_int(0, int(n) - 1))}) {
      INFO("cap " << cap);
      o.max_output_sites = cap;
      scu::sparse_concat_into<TestType>(ctx, {&dx, &dy}, out, &index, {}, o);
      poison(out);
      write_int(o.overflow, 0);
      write_int(o.needed_sites, -5);
      scu::sparse_concat_into<TestType>(ctx, {&dx, &dy}, out, &index, {}, o);
      CHECK(out.capacity == cap);
      CHECK(read_int(o.overflow) == (cap < n ? 1 : 0));
      CHECK(read_int(o.needed_sites) == n);
      check_same(scu::to_host(ctx, out), first_sites(ref, cap));
      CHECK(download_index(index) == expected_index(ref, cap));
    }
    ctx.site_count = scu::SiteCount::host;
    scu::ConcatOptions no_flag;
    no_flag.max_output_sites = n - 1;
    CHECK_THROWS_AS(scu::sparse_concat_into<TestType>(ctx, {&dx, &dy}, out, &index, {}, no_flag),
                    scu::SiteCapacityExceeded);
    CHECK_THROWS_WITH(scu::sparse_concat_into<TestType>(ctx, {&dx, &dy}, out, &index, {}, no_flag),
                      Catch::Contains("cuda::sparse_concat: " + std::to_string(n) +
                                      " output sites exceed max_output_sites = " + std::to_string(n - 1)));
    no_flag.max_output_sites = n;
    scu::sparse_concat_into<TestType>(ctx, {&dx, &dy}, out, &index, {}, no_flag);
    CHECK(out.num_sites == n);
    check_same(scu::to_host(ctx, out), ref);
    ctx.site_count = scu::SiteCount::device;
    CHECK_THROWS_WITH(scu::sparse_concat_into<TestType>(ctx, {&dx, &dy}, out, &index, {}, no_flag),
                      Catch::Contains("needs an overflow flag"));
  }
}

int main(int argc, char** argv) { return scatterconv::cuda::testing::run_on_gpu(argc, argv); }
