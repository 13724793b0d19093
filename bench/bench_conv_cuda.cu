// bench_conv_cuda: the CUDA backend against dense GPU convolution (im2col + cuBLAS, cuDNN) on the
// paper's setting (504 x 504 grid, 5,124 active sites, 3x3, 16-256 channels) and the whole
// backbone + head of DESIGN.md, fp32 and fp16, eager and replayed from a CUDA graph; and the
// site passes and the scan alone, per launch inside a graph (rows sites/ and scan/); and the
// algorithms cuBLASLt offers for gather_gemm's GEMM shapes, each timed (rows lt/).
//
// Timing: CUDA events around each run, 10 warm-up runs, median of 200 runs (each Google
// Benchmark entry runs its case once and reports that median as its manual time). Floors:
// FLOPs over the GEMM rate measured here (cuBLAS, 8192^3) and bytes over the device-to-device
// copy bandwidth measured here (bytes read + written); x_floor = measured / (floor + one
// launch), the launch measured as the median of an empty kernel. A markdown table is printed
// last. Inputs stay in L2 between runs, as they do between the layers of a network.
#include <benchmark/benchmark.h>
#include <cublas_v2.h>
#include <cuda_fp16.h>
#include <cuda_runtime.h>
#if defined(SCATTERCONV_BENCH_CUDNN)
#include <cudnn.h>
#endif

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <functional>
#include <map>
#include <memory>
#include <random>
#include <set>
#include <string>
#include <vector>

#include <scatterconv/cuda/scatterconv_cuda.cuh>
#include <scatterconv/site_index.hpp>
#include <scatterconv/sparse_tensor.hpp>

#include "../examples/common/synthetic_sites.hpp"

namespace sc = scatterconv;
namespace scu = scatterconv::cuda;
using sc::Conv2dParams;

namespace {

constexpr int kWarmup = 10, kRuns = 200;

#if defined(SCATTERCONV_BENCH_CUDNN)
#define CUDNN_CHECK(expr)                                                                   \
  do {                                                                                      \
    cudnnStatus_t s_ = (expr);                                                              \
    if (s_ != CUDNN_STATUS_SUCCESS)                                                         \
      throw std::runtime_error(std::string(#expr) + ": " + cudnnGetErrorString(s_) + " at " + \
                               __FILE__ + ":" + std::to_string(__LINE__));                  \
  } while (0)
#endif

// ---- timing ---------------------------------------------------------------------------------
cudaStream_t g_stream;

double median_us(const std::function<void()>& fn, int warmup = kWarmup, int runs = kRuns) {
  for (int i = 0; i < warmup; ++i) fn();
  SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(g_stream));
  std::vector<cudaEvent_t> ev(size_t(runs) + 1);
  for (auto& e : ev) SCATTERCONV_CUDA_CHECK(cudaEventCreate(&e));
  SCATTERCONV_CUDA_CHECK(cudaEventRecord(ev[0], g_stream));
  for (int i = 0; i < runs; ++i) {
    fn();
    SCATTERCONV_CUDA_CHECK(cudaEventRecord(ev[size_t(i) + 1], g_stream));
  }
  SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(g_stream));
  std::vector<double> t(static_cast<size_t>(runs));
  for (int i = 0; i < runs; ++i) {
    float ms = 0;
    SCATTERCONV_CUDA_CHECK(cudaEventElapsedTime(&ms, ev[size_t(i)], ev[size_t(i) + 1]));
    t[size_t(i)] = 1e3 * ms;
  }
  for (auto& e : ev) cudaEventDestroy(e);
  std::nth_element(t.begin(), t.begin() + runs / 2, t.end());
  return t[size_t(runs) / 2];
}

struct Ceilings {
  double fp32_flops = 0, fp16_flops = 0, copy_bytes = 0, launch_us = 0;
} g_ceil;

__global__ void empty_kernel() {}

void measure_ceilings() {
  cublasHandle_t h;
  SCATTERCONV_CUBLAS_CHECK(cublasCreate(&h));
  SCATTERCONV_CUBLAS_CHECK(cublasSetStream(h, g_stream));
  const int n = 8192;
  scu::DeviceBuffer<float> a(size_t(n) * n), b(size_t(n) * n), c(size_t(n) * n);
  std::vector<float> host(size_t(n) * n);
  std::mt19937 g(1);
  std::uniform_real_distribution<float> u(-1, 1);
  for (auto& v : host) v = u(g);
  SCATTERCONV_CUDA_CHECK(cudaMemcpy(a.data(), host.data(), host.size() * 4, cudaMemcpyHostToDevice));
  SCATTERCONV_CUDA_CHECK(cudaMemcpy(b.data(), host.data(), host.size() * 4, cudaMemcpyHostToDevice));
  const float one = 1, zero = 0;
  const double flops = 2.0 * n * n * double(n);
  double us = median_us([&] {
    SCATTERCONV_CUBLAS_CHECK(cublasGemmEx(h, CUBLAS_OP_N, CUBLAS_OP_N, n, n, n, &one, a.data(),
                                          CUDA_R_32F, n, b.data(), CUDA_R_32F, n, &zero, c.data(),
                                          CUDA_R_32F, n, CUBLAS_COMPUTE_32F, CUBLAS_GEMM_DEFAULT));
  }, 2, 5);
  g_ceil.fp32_flops = flops / (us * 1e-6);
  // fp16 operands (random values, converted), fp32 accumulation, fp16 result.
  std::vector<__half> hh(host.size());
  for (size_t i = 0; i < host.size(); ++i) hh[i] = __float2half(host[i]);
  auto* ah = reinterpret_cast<__half*>(a.data());
  auto* bh = reinterpret_cast<__half*>(b.data());
  SCATTERCONV_CUDA_CHECK(cudaMemcpy(ah, hh.data(), hh.size() * 2, cudaMemcpyHostToDevice));
  SCATTERCONV_CUDA_CHECK(cudaMemcpy(bh, hh.data(), hh.size() * 2, cudaMemcpyHostToDevice));
  us = median_us([&] {
    SCATTERCONV_CUBLAS_CHECK(cublasGemmEx(h, CUBLAS_OP_N, CUBLAS_OP_N, n, n, n, &one, ah,
                                          CUDA_R_16F, n, bh, CUDA_R_16F, n, &zero, c.data(),
                                          CUDA_R_16F, n, CUBLAS_COMPUTE_32F, CUBLAS_GEMM_DEFAULT));
  }, 3, 10);
  g_ceil.fp16_flops = flops / (us * 1e-6);
  const size_t bytes = size_t(1) << 30;
  scu::DeviceBuffer<unsigned char> src(bytes), dst(bytes);
  SCATTERCONV_CUDA_CHECK(cudaMemset(src.data(), 1, bytes));
  us = median_us([&] {
    SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(dst.data(), src.data(), bytes, cudaMemcpyDeviceToDevice, g_stream));
  }, 3, 20);
  g_ceil.copy_bytes = 2.0 * double(bytes) / (us * 1e-6);
  g_ceil.launch_us = median_us([&] { empty_kernel<<<1, 32, 0, g_stream>>>(); });
  cublasDestroy(h);
}

// ---- results --------------------------------------------------------------------------------
struct Row {
  std::string name;
  double us, floor_us;
};
std::vector<Row> g_rows;

void report(benchmark::State& state, const std::string& name, double us, double flops,
            double bytes, bool half) {
  const double floor_us =
      std::max(flops / (half ? g_ceil.fp16_flops : g_ceil.fp32_flops), bytes / g_ceil.copy_bytes) * 1e6;
  state.SetIterationTime(us * 1e-6);
  state.counters["median_us"] = us;
  state.counters["floor_us"] = floor_us;
  state.counters["x_floor"] = us / (floor_us + g_ceil.launch_us);
  g_rows.push_back({name, us, floor_us});
}

// ---- the scene: 5,124 pillars of 504 x 504 --------------------------------------------------
// The CPU benchmark's sites (examples/common/synthetic_sites.hpp, seed 7): LiDAR-like (the cells
// hit by a forward-looking sensor's rays: dense near the sensor, scattered far, lines on a wall
// and poles), or uniform at random (the worst case for the dilation of the active set).
sc::SparseTensor<float> scene(int channels, bool uniform) {
  return sc::examples::synthetic_sites(504, 504, 5124, channels,
                                       uniform ? sc::examples::SiteLayout::uniform
                                               : sc::examples::SiteLayout::lidar,
                                       7);
}

template <class T>
std::vector<T> convert_vec(const std::vector<float>& v) {
  std::vector<T> o(v.size());
  for (size_t i = 0; i < v.size(); ++i) o[i] = scu::detail::Num<T>::from_float(v[i]);
  return o;
}
template <class T>
sc::SparseTensor<T> convert_tensor(const sc::SparseTensor<float>& t) {
  sc::SparseTensor<T> o;
  o.batch = t.batch;
  o.height = t.height;
  o.width = t.width;
  o.channels = t.channels;
  o.coords = t.coords;
  o.features = convert_vec<T>(t.features);
  return o;
}
std::vector<float> random_weights(size_t n, float scale, unsigned seed) {
  std::mt19937 g(seed);
  std::uniform_real_distribution<float> u(-scale, scale);
  std::vector<float> v(n);
  for (auto& x : v) x = u(g);
  return v;
}
template <class T>
struct DevVec {
  scu::DeviceBuffer<T> b;
  explicit DevVec(const std::vector<float>& v) {
    b.reserve(v.size());
    auto h = convert_vec<T>(v);
    SCATTERCONV_CUDA_CHECK(cudaMemcpy(b.data(), h.data(), h.size() * sizeof(T), cudaMemcpyHostToDevice));
  }
  const T* get() const { return b.data(); }
};

// Active (input, output) pairs of a conv: the products that are not dropped.
int64_t active_pairs(const std::vector<int32_t>& in_coords, const sc::SiteIndex& out_index,
                     const sc::TapGeometry& g) {
  int64_t n = 0;
  for (size_t r = 0; r < in_coords.size() / 3; ++r)
    for (int t = 0; t < g.taps(); ++t) {
      int oy, ox;
      if (g.target(in_coords[3 * r + 1], in_coords[3 * r + 2], t, oy, ox) &&
          out_index(in_coords[3 * r], oy, ox) >= 0)
        ++n;
    }
  return n;
}

template <class T>
const char* type_name() {
  return std::is_same<T, float>::value ? "fp32" : "fp16";
}

// ---- per-operator cases: the paper's setting ------------------------------------------------
template <class T>
void bench_op(benchmark::State& state, std::string op, int channels, scu::Algo algo, bool pipeline,
              int k_chunk = 0, int stages = 0, int groups = 0) {
  const bool half = std::is_same<T, __half>::value;
  scu::Context ctx(g_stream);
  ctx.algo = algo;
  ctx.tiled_pipeline = pipeline;
  ctx.tiled_k_chunk = k_chunk;
  ctx.tiled_stages = stages;
  ctx.tiled_tap_groups = groups;
  ctx.site_count = scu::SiteCount::device;
  const auto host = scene(channels, false);
  auto in = scu::to_device(ctx, convert_tensor<T>(host));
  Conv2dParams p;
  p.padding = {1, 1};
  const DevVec<T> w(random_weights(size_t(9) * channels * channels, 0.05f, 3)),
      b(random_weights(size_t(channels), 0.1f, 4));
  scu::DeviceSparseTensor<T> out;
  scu::DeviceSiteIndex index, out_index;
  scu::build_site_index(ctx, in, index);
  scu::ConvOptions o;
  o.relu = true;
  o.input_index = &index;
  o.output_index = &out_index;
  std::function<void()> run;
  if (op == "submanifold")
    run = [&] { scu::submanifold_conv2d_into(ctx, in, index, w.get(), b.get(), channels, p, out, o); };
  else
    run = [&] { scu::sparse_conv2d_into(ctx, in, w.get(), b.get(), channels, p, out, o); };
  run();
  const auto h = scu::to_host(ctx, out);
  sc::SiteIndex hin(host), hout;
  hout.assign(1, h.height, h.width, h.coords);
  const auto g = sc::TapGeometry::make(p, 504, 504, sc::ConvDirection::forward);
  const int64_t pairs = active_pairs(host.coords, hout, g);
  const double flops = 2.0 * double(pairs) * channels * channels;
  const double bytes = double(sizeof(T)) * (host.num_sites() + h.num_sites()) * channels +
                       double(sizeof(T)) * 9 * channels * channels;
  const double us = median_us(run);
  state.counters["out_sites"] = double(h.num_sites());
  state.counters["pairs"] = double(pairs);
  report(state,
         op + " " + std::to_string(channels) + "ch " + type_name<T>() + " " +
             (algo == scu::Algo::tiled       ? (k_chunk == 32 ? "tiled-k32" : stages == 2 ? "tiled-2stage" : groups == 1 ? "tiled-1group" : groups == 2 ? "tiled-2group" : pipeline ? "tiled" : "tiled-1stage")
              : algo == scu::Algo::gather_gemm ? "gather_gemm"
              : algo == scu::Algo::automatic   ? "automatic"
                                               : "gemm_scatter"),
         us, flops, bytes, half);
}

template <class T>
void bench_im2col(benchmark::State& state, int channels) {
  const bool half = std::is_same<T, __half>::value;
  scu::Context ctx(g_stream);
  const auto host = scene(channels, false);
  sc::DenseTensor<T> dense(1, 504, 504, channels);
  for (int64_t r = 0; r < host.num_sites(); ++r)
    for (int c = 0; c < channels; ++c)
      dense.at(0, host.coords[3 * r + 1], host.coords[3 * r + 2])[c] =
          scu::detail::Num<T>::from_float(host.features[size_t(r) * channels + c]);
  scu::DeviceDenseTensor<T> in, out;
  scu::to_device(ctx, dense, in);
  Conv2dParams p;
  p.padding = {1, 1};
  const DevVec<T> w(random_weights(size_t(9) * channels * channels, 0.05f, 3)),
      b(random_weights(size_t(channels), 0.1f, 4));
  auto run = [&] { scu::dense_conv2d_im2col_into(ctx, in, w.get(), b.get(), channels, p, true, out); };
  const double us = median_us(run, 3, 100);
  const double px = 504.0 * 504.0;
  report(state, std::string("im2col+cuBLAS ") + std::to_string(channels) + "ch " + type_name<T>(), us,
         2.0 * px * 9 * channels * channels, sizeof(T) * 2.0 * px * channels, half);
}

#if defined(SCATTERCONV_BENCH_CUDNN)
cudnnHandle_t g_cudnn;

// One cuDNN convolution (NHWC, KRSC filters, fp32 compute; FMA math for fp32 so that no TF32
// is used, tensor-op math for fp16), forward or transposed (backward data), best algorithm.
template <class T>
struct CudnnConv {
  cudnnTensorDescriptor_t x, y;
  cudnnFilterDescriptor_t w;
  cudnnConvolutionDescriptor_t conv;
  bool transposed = false;
  cudnnConvolutionFwdAlgo_t fwd;
  cudnnConvolutionBwdDataAlgo_t bwd;
  size_t ws_bytes = 0;
  int out_h = 0, out_w = 0;
  scu::DeviceBuffer<unsigned char> ws;

  CudnnConv(int h, int wd, int cin, int cout, const Conv2dParams& p, bool transpose) : transposed(transpose) {
    const cudnnDataType_t dt = std::is_same<T, float>::value ? CUDNN_DATA_FLOAT : CUDNN_DATA_HALF;
    CUDNN_CHECK(cudnnCreateTensorDescriptor(&x));
    CUDNN_CHECK(cudnnCreateTensorDescriptor(&y));
    CUDNN_CHECK(cudnnCreateFilterDescriptor(&w));
    CUDNN_CHECK(cudnnCreateConvolutionDescriptor(&conv));
    CUDNN_CHECK(cudnnSetConvolution2dDescriptor(conv, p.padding[0], p.padding[1], p.stride[0], p.stride[1],
                                                p.dilation[0], p.dilation[1], CUDNN_CROSS_CORRELATION,
                                                CUDNN_DATA_FLOAT));
    CUDNN_CHECK(cudnnSetConvolutionMathType(conv, std::is_same<T, float>::value ? CUDNN_FMA_MATH
                                                                                  : CUDNN_TENSOR_OP_MATH));
    CUDNN_CHECK(cudnnSetTensor4dDescriptor(x, CUDNN_TENSOR_NHWC, dt, 1, cin, h, wd));
    if (!transposed) {
      CUDNN_CHECK(cudnnSetFilter4dDescriptor(w, dt, CUDNN_TENSOR_NHWC, cout, cin, p.kernel[0], p.kernel[1]));
      int n, c;
      CUDNN_CHECK(cudnnGetConvolution2dForwardOutputDim(conv, x, w, &n, &c, &out_h, &out_w));
      CUDNN_CHECK(cudnnSetTensor4dDescriptor(y, CUDNN_TENSOR_NHWC, dt, 1, cout, out_h, out_w));
      cudnnConvolutionFwdAlgoPerf_t perf[8];
      int found = 0;
      CUDNN_CHECK(cudnnFindConvolutionForwardAlgorithm(g_cudnn, x, w, conv, y, 8, &found, perf));
      int i = 0;
      while (i < found && perf[i].status != CUDNN_STATUS_SUCCESS) ++i;
      if (i == found) throw std::runtime_error("no cuDNN forward algorithm");
      fwd = perf[i].algo;
      ws_bytes = perf[i].memory;
    } else {
      // ConvTranspose2d(cin -> cout) is the data gradient of a Conv2d(cout -> cin) whose filter
      // is K = cin, C = cout.
      out_h = int(sc::conv_transpose_output_extent(h, p.kernel[0], p.stride[0], p.padding[0], p.dilation[0]));
      out_w = int(sc::conv_transpose_output_extent(wd, p.kernel[1], p.stride[1], p.padding[1], p.dilation[1]));
      CUDNN_CHECK(cudnnSetFilter4dDescriptor(w, dt, CUDNN_TENSOR_NHWC, cin, cout, p.kernel[0], p.kernel[1]));
      CUDNN_CHECK(cudnnSetTensor4dDescriptor(y, CUDNN_TENSOR_NHWC, dt, 1, cout, out_h, out_w));
      cudnnConvolutionBwdDataAlgoPerf_t perf[8];
      int found = 0;
      CUDNN_CHECK(cudnnFindConvolutionBackwardDataAlgorithm(g_cudnn, w, x, conv, y, 8, &found, perf));
      int i = 0;
      while (i < found && perf[i].status != CUDNN_STATUS_SUCCESS) ++i;
      if (i == found) throw std::runtime_error("no cuDNN backward-data algorithm");
      bwd = perf[i].algo;
      ws_bytes = perf[i].memory;
    }
    ws.reserve(std::max<size_t>(ws_bytes, 1));
  }
  void run(const T* in, const T* filt, T* out) {
    const float one = 1, zero = 0;
    if (!transposed)
      CUDNN_CHECK(cudnnConvolutionForward(g_cudnn, &one, x, in, w, filt, conv, fwd, ws.data(), ws_bytes, &zero, y, out));
    else
      CUDNN_CHECK(cudnnConvolutionBackwardData(g_cudnn, &one, w, filt, x, in, conv, bwd, ws.data(), ws_bytes, &zero, y, out));
  }
};

// HWIO (R, S, C, K) -> cuDNN's NHWC filter KRSC.
std::vector<float> hwio_to_krsc(const std::vector<float>& w, int kh, int kw, int cin, int cout) {
  std::vector<float> o(w.size());
  for (int m = 0; m < kh; ++m)
    for (int n = 0; n < kw; ++n)
      for (int c = 0; c < cin; ++c)
        for (int k = 0; k < cout; ++k)
          o[((size_t(k) * kh + m) * kw + n) * cin + c] = w[((size_t(m) * kw + n) * cin + c) * cout + k];
  return o;
}
// HWIO (R, S, Ci, Co) of a transposed conv -> the filter (K = Ci, R, S, C = Co).
std::vector<float> hwio_to_transposed_filter(const std::vector<float>& w, int kh, int kw, int cin, int cout) {
  std::vector<float> o(w.size());
  for (int m = 0; m < kh; ++m)
    for (int n = 0; n < kw; ++n)
      for (int c = 0; c < cin; ++c)
        for (int k = 0; k < cout; ++k)
          o[((size_t(c) * kh + m) * kw + n) * cout + k] = w[((size_t(m) * kw + n) * cin + c) * cout + k];
  return o;
}

template <class T>
__global__ void bias_relu_kernel(T* x, const T* bias, int64_t n, int c, bool relu) {
  const int64_t e = int64_t(blockIdx.x) * blockDim.x + threadIdx.x;
  if (e >= n) return;
  float v = scu::detail::Num<T>::to_float(x[e]) + scu::detail::Num<T>::to_float(bias[e % c]);
  if (relu) v = fmaxf(v, 0.f);
  x[e] = scu::detail::Num<T>::from_float(v);
}
template <class T>
void bias_relu(T* x, const T* bias, int64_t n, int c, bool relu) {
  bias_relu_kernel<T><<<unsigned((n + 255) / 256), 256, 0, g_stream>>>(x, bias, n, c, relu);
  SCATTERCONV_CUDA_CHECK_LAUNCH("bias_relu_kernel");
}

template <class T>
void bench_cudnn(benchmark::State& state, int channels) {
  const bool half = std::is_same<T, __half>::value;
  Conv2dParams p;
  p.padding = {1, 1};
  CudnnConv<T> conv(504, 504, channels, channels, p, false);
  const auto host = scene(channels, false);
  std::vector<float> dense(size_t(504) * 504 * channels, 0.f);
  for (int64_t r = 0; r < host.num_sites(); ++r)
    std::copy_n(host.features.data() + r * channels, channels,
                dense.data() + (size_t(host.coords[3 * r + 1]) * 504 + host.coords[3 * r + 2]) * channels);
  const DevVec<T> in(dense), w(hwio_to_krsc(random_weights(size_t(9) * channels * channels, 0.05f, 3), 3, 3, channels, channels)),
      b(random_weights(size_t(channels), 0.1f, 4));
  scu::DeviceBuffer<T> out(dense.size());
  auto run = [&] {
    conv.run(in.get(), w.get(), out.data());
    bias_relu(out.data(), b.get(), int64_t(dense.size()), channels, true);
  };
  const double us = median_us(run, 3, 100);
  const double px = 504.0 * 504.0;
  report(state, std::string("cuDNN ") + std::to_string(channels) + "ch " + type_name<T>(), us,
         2.0 * px * 9 * channels * channels, sizeof(T) * 2.0 * px * channels, half);
}
#endif

// ---- the backbone + head of DESIGN.md -------------------------------------------------------
// Block i: a stride-2 3x3 sparse conv then submanifold 3x3 convs (4, 6, 6 convs; 64, 128, 256
// channels), each with bias (folded BN) and ReLU; upsamples to stride 2 as transposed convs
// (1x1 s1, 2x2 s2, 4x4 s4; 128 channels, bias, ReLU); sparse concat (384); head 1x1 conv to
// 21 layers x 2 yaws x (1 score + 7 box + 2 direction) = 420 channels, bias, no ReLU.
struct LayerSpec {
  int kind;  // 0 sparse s2, 1 submanifold, 2 transposed
  int cin, cout, k, s;
};
std::vector<LayerSpec> backbone_layers() {
  std::vector<LayerSpec> L;
  const int ch[3] = {64, 128, 256}, n[3] = {4, 6, 6};
  int cin = 64;
  for (int b = 0; b < 3; ++b) {
    L.push_back({0, cin, ch[b], 3, 2});
    for (int i = 1; i < n[b]; ++i) L.push_back({1, ch[b], ch[b], 3, 1});
    cin = ch[b];
  }
  L.push_back({2, 64, 128, 1, 1});
  L.push_back({2, 128, 128, 2, 2});
  L.push_back({2, 256, 128, 4, 4});
  L.push_back({1, 384, 420, 1, 1});  // head
  return L;
}
Conv2dParams params_of(const LayerSpec& l) {
  Conv2dParams p;
  p.kernel = {l.k, l.k};
  p.stride = {l.s, l.s};
  p.padding = l.kind == 2 ? std::array<int, 2>{0, 0} : std::array<int, 2>{l.k / 2, l.k / 2};
  return p;
}

template <class T>
struct SparseBackbone {
  std::vector<LayerSpec> L = backbone_layers();
  std::vector<DevVec<T>> w, b;
  scu::Context ctx{g_stream};
  scu::DeviceSparseTensor<T> in, up[3], cat, head;
  std::vector<scu::DeviceSparseTensor<T>> act;
  scu::DeviceSiteIndex index[3], cat_index;
  std::vector<double> layer_us;
  // Capped capacities (ConvOptions / ConcatOptions::max_output_sites), -1: the bounds. The
  // capped graph variant sets them from an exact pass, as the detector's network does.
  int64_t cap_block[3] = {-1, -1, -1}, cap_up[3] = {-1, -1, -1}, cap_cat = -1;
  scu::DeviceBuffer<int32_t> overflow{1};
  // Sites ahead (the `-ahead` rows): every site pass on a second Context's stream, forked at
  // the start, an event after each; each products half waits for its own layer's pass only
  // (sparse_conv2d_sites / _products, docs/cuda.md "Site passes ahead of the products").
  bool ahead = false;
  cudaStream_t sites_stream = nullptr;
  std::unique_ptr<scu::Context> sites;
  cudaEvent_t ev_fork = nullptr, ev_site[7] = {};
  scu::DeviceSiteIndex up_index[3];

  void enable_ahead() {
    ahead = true;
    SCATTERCONV_CUDA_CHECK(cudaStreamCreateWithFlags(&sites_stream, cudaStreamNonBlocking));
    sites = std::make_unique<scu::Context>(sites_stream);
    sites->site_count = ctx.site_count;
    sites->programmatic_launch = ctx.programmatic_launch;
    SCATTERCONV_CUDA_CHECK(cudaEventCreateWithFlags(&ev_fork, cudaEventDisableTiming));
    for (auto& e : ev_site) SCATTERCONV_CUDA_CHECK(cudaEventCreateWithFlags(&e, cudaEventDisableTiming));
  }
  ~SparseBackbone() {
    for (auto& e : ev_site)
      if (e) cudaEventDestroy(e);
    if (ev_fork) cudaEventDestroy(ev_fork);
    sites.reset();
    if (sites_stream) cudaStreamDestroy(sites_stream);
  }
  SparseBackbone(const SparseBackbone&) = delete;
  SparseBackbone& operator=(const SparseBackbone&) = delete;

  // The site passes of run(), in its order, on the sites stream.
  void site_passes() {
    SCATTERCONV_CUDA_CHECK(cudaEventRecord(ev_fork, g_stream));
    SCATTERCONV_CUDA_CHECK(cudaStreamWaitEvent(sites_stream, ev_fork, 0));
    const scu::DeviceSparseTensor<T>* x = &in;
    size_t li = 0;
    size_t first[3];
    for (int blk = 0; blk < 3; ++blk) {
      scu::ConvOptions oc;
      oc.input_index = blk > 0 ? &index[blk - 1] : nullptr;
      oc.output_index = &index[blk];
      if (cap_block[blk] >= 0) oc.max_output_sites = cap_block[blk], oc.overflow = overflow.data();
      scu::sparse_conv2d_sites(*sites, *x, L[li].cout, params_of(L[li]), act[li], oc);
      SCATTERCONV_CUDA_CHECK(cudaEventRecord(ev_site[blk], sites_stream));
      x = &act[li];
      first[blk] = li;
      do ++li; while (L[li].kind == 1);
    }
    for (int u = 0; u < 3; ++u, ++li) {
      scu::ConvOptions o;
      o.input_index = &index[u];
      o.output_index = &up_index[u];
      if (cap_up[u] >= 0) o.max_output_sites = cap_up[u], o.overflow = overflow.data();
      scu::sparse_conv_transpose2d_sites(*sites, act[first[u]], 128, params_of(L[li]), up[u], o);
      SCATTERCONV_CUDA_CHECK(cudaEventRecord(ev_site[3 + u], sites_stream));
    }
    scu::ConcatOptions co;
    if (cap_cat >= 0) co.max_output_sites = cap_cat, co.overflow = overflow.data();
    scu::sparse_concat_sites<T>(*sites, {&up[0], &up[1], &up[2]}, cat, cat_index, {}, co);
    SCATTERCONV_CUDA_CHECK(cudaEventRecord(ev_site[6], sites_stream));
  }

  explicit SparseBackbone(const sc::SparseTensor<float>& host) : act(L.size()) {
    for (size_t i = 0; i < L.size(); ++i) {
      const float scale = std::sqrt(2.f / float(L[i].k * L[i].k * L[i].cin));
      w.emplace_back(random_weights(size_t(L[i].k) * L[i].k * L[i].cin * L[i].cout, scale, 100 + unsigned(i)));
      b.emplace_back(random_weights(size_t(L[i].cout), 0.1f, 200 + unsigned(i)));
    }
    scu::to_device(ctx, convert_tensor<T>(host), in, true, 12000);  // 12,000 pillars at most
    in.num_sites = -1;
  }
  // events: optional per-layer marks (eager profiling)
  void run(std::vector<cudaEvent_t>* ev = nullptr) {
    auto mark = [&](size_t k) {
      if (ev) SCATTERCONV_CUDA_CHECK(cudaEventRecord((*ev)[k], g_stream));
    };
    mark(0);
    if (ahead) site_passes();
    const scu::DeviceSparseTensor<T>* x = &in;
    size_t li = 0;
    const scu::DeviceSparseTensor<T>* block_out[3];
    for (int blk = 0; blk < 3; ++blk) {
      scu::ConvOptions o;
      o.relu = true;
      o.input_index = blk > 0 ? &index[blk - 1] : nullptr;
      o.output_index = &index[blk];
      scu::ConvOptions oc = o;
      if (cap_block[blk] >= 0) oc.max_output_sites = cap_block[blk], oc.overflow = overflow.data();
      if (ahead) {
        SCATTERCONV_CUDA_CHECK(cudaStreamWaitEvent(g_stream, ev_site[blk], 0));
        scu::sparse_conv2d_products(ctx, *x, w[li].get(), b[li].get(), L[li].cout, params_of(L[li]), act[li], oc);
      } else {
        scu::sparse_conv2d_into(ctx, *x, w[li].get(), b[li].get(), L[li].cout, params_of(L[li]), act[li], oc);
      }
      x = &act[li];
      mark(++li);
      while (L[li].kind == 1) {
        scu::submanifold_conv2d_into(ctx, *x, index[blk], w[li].get(), b[li].get(), L[li].cout,
                                     params_of(L[li]), act[li], o);
        x = &act[li];
        mark(++li);
      }
      block_out[blk] = x;
    }
    // li now indexes the first upsample
    for (int u = 0; u < 3; ++u, ++li) {
      scu::ConvOptions o;
      o.relu = true;
      o.input_index = &index[u];
      if (cap_up[u] >= 0) o.max_output_sites = cap_up[u], o.overflow = overflow.data();
      if (ahead) {
        o.output_index = &up_index[u];
        SCATTERCONV_CUDA_CHECK(cudaStreamWaitEvent(g_stream, ev_site[3 + u], 0));
        scu::sparse_conv_transpose2d_products(ctx, *block_out[u], w[li].get(), b[li].get(), 128, params_of(L[li]),
                                              up[u], o);
      } else {
        scu::sparse_conv_transpose2d_into(ctx, *block_out[u], w[li].get(), b[li].get(), 128, params_of(L[li]), up[u], o);
      }
      mark(li + 1);
    }
    if (ahead) {  // the sites stream's last pass: this wait joins it
      SCATTERCONV_CUDA_CHECK(cudaStreamWaitEvent(g_stream, ev_site[6], 0));
      scu::sparse_concat_features<T>(ctx, {&up[0], &up[1], &up[2]}, cat, cat_index, {});
    } else {
      scu::ConcatOptions co;
      if (cap_cat >= 0) co.max_output_sites = cap_cat, co.overflow = overflow.data();
      scu::sparse_concat_into<T>(ctx, {&up[0], &up[1], &up[2]}, cat, &cat_index, {}, co);
    }
    mark(li + 1);
    scu::ConvOptions o;
    scu::submanifold_conv2d_into(ctx, cat, cat_index, w[li].get(), b[li].get(), 420, params_of(L[li]), head, o);
    mark(li + 2);
  }
};

template <class T>
// pdl true: the kernels launched with PDL (cuda::Context::programmatic_launch, off by default),
// to measure what it gives.
void bench_sparse_backbone(benchmark::State& state, bool uniform, bool graph, bool capped = false,
                           bool pdl = false, bool ahead = false) {
  const bool half = std::is_same<T, __half>::value;
  SparseBackbone<T> net(scene(64, uniform));
  net.ctx.site_count = scu::SiteCount::device;
  net.ctx.programmatic_launch = pdl;
  if (ahead) net.enable_ahead();
  net.run();
  SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(g_stream));
  if (capped) {  // capacities of 1.25 x the sites + 64, in 256s (the detector network's rule)
    const auto cap_of = [&](const scu::DeviceSparseTensor<T>& t) {
      const int64_t n = scu::to_host(net.ctx, t).num_sites();
      return (int64_t(1.25 * double(n)) + 64 + 255) / 256 * 256;
    };
    size_t li = 0;
    for (int blk = 0; blk < 3; ++blk) {
      net.cap_block[blk] = cap_of(net.act[li]);
      do ++li; while (net.L[li].kind == 1);
    }
    for (int u = 0; u < 3; ++u) net.cap_up[u] = cap_of(net.up[u]);
    net.cap_cat = cap_of(net.cat);
    SCATTERCONV_CUDA_CHECK(cudaMemset(net.overflow.data(), 0, sizeof(int32_t)));
    net.run();
    SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(g_stream));
  }
  // FLOPs of the active pairs of every layer, from the sites the GPU produced.
  double flops = 0, bytes = 0;
  {
    std::vector<sc::SparseTensor<T>> hosts;
    const auto& L = net.L;
    auto sites_of = [&](const scu::DeviceSparseTensor<T>& t) { return scu::to_host(net.ctx, t); };
    auto host_in = sites_of(net.in);
    std::vector<sc::SparseTensor<T>> h(L.size());
    for (size_t i = 0; i + 4 < L.size(); ++i) h[i] = sites_of(net.act[i]);
    sc::SparseTensor<T> hu[3] = {sites_of(net.up[0]), sites_of(net.up[1]), sites_of(net.up[2])};
    auto hc = sites_of(net.cat);
    auto pairs_of = [&](const sc::SparseTensor<T>& a, const sc::SparseTensor<T>& o, const LayerSpec& l) {
      sc::SiteIndex oi;
      oi.assign(o.batch, o.height, o.width, o.coords);
      const auto g = sc::TapGeometry::make(params_of(l), o.height, o.width,
                                           l.kind == 2 ? sc::ConvDirection::transposed : sc::ConvDirection::forward);
      return active_pairs(a.coords, oi, g);
    };
    std::string counts;
    const sc::SparseTensor<T>* prev = &host_in;
    size_t li = 0;
    const sc::SparseTensor<T>* block_out[3];
    for (int blk = 0; blk < 3; ++blk) {
      do {
        const int64_t pr = pairs_of(*prev, h[li], L[li]);
        flops += 2.0 * double(pr) * L[li].cin * L[li].cout;
        bytes += sizeof(T) * (double(prev->num_sites()) * L[li].cin + double(h[li].num_sites()) * L[li].cout);
        if (L[li].kind == 0) counts += " b" + std::to_string(blk + 1) + "=" + std::to_string(h[li].num_sites());
        prev = &h[li];
        ++li;
      } while (L[li].kind == 1);
      block_out[blk] = prev;
    }
    for (int u = 0; u < 3; ++u, ++li) {
      flops += 2.0 * double(pairs_of(*block_out[u], hu[u], L[li])) * L[li].cin * L[li].cout;
      bytes += sizeof(T) * (double(block_out[u]->num_sites()) * L[li].cin + double(hu[u].num_sites()) * 128);
    }
    flops += 2.0 * double(hc.num_sites()) * 384 * 420;
    bytes += sizeof(T) * double(hc.num_sites()) * (384 * 2 + 420);
    counts += " concat=" + std::to_string(hc.num_sites());
    state.SetLabel(counts);
    std::printf("sparse backbone %s %s: sites in=%lld%s, %.2f GFLOP active\n", type_name<T>(),
                uniform ? "uniform" : "lidar", (long long)host_in.num_sites(), counts.c_str(), flops * 1e-9);
  }
  double us;
  if (!graph) {
    us = median_us([&] { net.run(); }, kWarmup, 100);
  } else {
    cudaGraph_t g;
    cudaGraphExec_t exec;
    SCATTERCONV_CUDA_CHECK(cudaStreamBeginCapture(g_stream, cudaStreamCaptureModeGlobal));
    net.run();
    SCATTERCONV_CUDA_CHECK(cudaStreamEndCapture(g_stream, &g));
    SCATTERCONV_CUDA_CHECK(cudaGraphInstantiateWithFlags(&exec, g, 0));
    // The replay must reproduce the eager result (the tiled path is deterministic).
    const auto eager = scu::to_host(net.ctx, net.head);
    SCATTERCONV_CUDA_CHECK(cudaMemsetAsync(net.head.features.data(), 0xFF,
                                           sizeof(T) * net.head.features.capacity(), g_stream));
    SCATTERCONV_CUDA_CHECK(cudaGraphLaunch(exec, g_stream));
    const auto replay = scu::to_host(net.ctx, net.head);
    const bool same = eager.coords == replay.coords &&
                      std::equal(eager.features.begin(), eager.features.end(), replay.features.begin(),
                                 [](T a, T b) { return scu::detail::Num<T>::to_float(a) == scu::detail::Num<T>::to_float(b); });
    if (!same) state.SkipWithError("graph replay differs from the eager run");
    size_t nodes = 0;
    cudaGraphGetNodes(g, nullptr, &nodes);
    state.counters["graph_nodes"] = double(nodes);
    us = median_us([&] { SCATTERCONV_CUDA_CHECK(cudaGraphLaunch(exec, g_stream)); });
    cudaGraphExecDestroy(exec);
    cudaGraphDestroy(g);
    if (capped) {
      int32_t flag = 0;
      SCATTERCONV_CUDA_CHECK(cudaMemcpy(&flag, net.overflow.data(), sizeof flag, cudaMemcpyDeviceToHost));
      if (flag) state.SkipWithError("a capped capacity overflowed");
    }
  }
  // Per-layer eager profile (once, for the notes).
  if (!graph && !uniform && !capped) {
    const size_t marks = net.L.size() + 2;
    std::vector<cudaEvent_t> ev(marks);
    for (auto& e : ev) cudaEventCreate(&e);
    std::vector<std::vector<float>> t(marks - 1);
    for (int rep = 0; rep < 30; ++rep) {
      net.run(&ev);
      cudaStreamSynchronize(g_stream);
      for (size_t k = 0; k + 1 < marks; ++k) {
        float ms = 0;
        cudaEventElapsedTime(&ms, ev[k], ev[k + 1]);
        t[k].push_back(ms * 1e3f);
      }
    }
    std::printf("  per-layer eager us (%s):", type_name<T>());
    for (auto& v : t) {
      std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
      std::printf(" %.1f", v[v.size() / 2]);
    }
    std::printf("\n");
    for (auto& e : ev) cudaEventDestroy(e);
  }
  report(state,
         std::string("backbone sparse ") + type_name<T>() + (uniform ? " uniform" : " lidar") +
             (graph ? (capped ? " graph capped" : " graph") : " eager") + (pdl ? " PDL" : "") +
             (ahead ? " sites ahead" : ""),
         us, flops, bytes, half);
}

#if defined(SCATTERCONV_BENCH_CUDNN)
template <class T>
__global__ void concat3_kernel(const T* a, const T* b, const T* c, int64_t pixels, int ca, T* out) {
  const int64_t e = int64_t(blockIdx.x) * blockDim.x + threadIdx.x;
  if (e >= pixels * 3 * ca) return;
  const int64_t p = e / (3 * ca);
  const int k = int(e % (3 * ca)), part = k / ca, ch = k % ca;
  const T* src = part == 0 ? a : part == 1 ? b : c;
  out[e] = src[p * ca + ch];
}

template <class T>
void bench_dense_backbone(benchmark::State& state, bool graph) {
  const bool half = std::is_same<T, __half>::value;
  const auto L = backbone_layers();
  const auto host = scene(64, false);
  std::vector<float> dense(size_t(504) * 504 * 64, 0.f);
  for (int64_t r = 0; r < host.num_sites(); ++r)
    std::copy_n(host.features.data() + r * 64, 64,
                dense.data() + (size_t(host.coords[3 * r + 1]) * 504 + host.coords[3 * r + 2]) * 64);
  const DevVec<T> in(dense);
  std::vector<std::unique_ptr<CudnnConv<T>>> convs;
  std::vector<DevVec<T>> w, b;
  std::vector<scu::DeviceBuffer<T>> out(L.size());
  int h = 504;
  int hs[3];
  double flops = 0;
  size_t li = 0;
  for (int blk = 0; blk < 3; ++blk) {
    do {
      const auto& l = L[li];
      convs.emplace_back(new CudnnConv<T>(h, h, l.cin, l.cout, params_of(l), false));
      h = convs.back()->out_h;
      flops += 2.0 * h * h * 9.0 * l.cin * l.cout;
      ++li;
    } while (L[li].kind == 1);
    hs[blk] = h;
  }
  for (int u = 0; u < 3; ++u, ++li) {
    const auto& l = L[li];
    convs.emplace_back(new CudnnConv<T>(hs[u], hs[u], l.cin, l.cout, params_of(l), true));
    flops += 2.0 * hs[u] * hs[u] * l.k * l.k * double(l.cin) * l.cout;
  }
  convs.emplace_back(new CudnnConv<T>(252, 252, 384, 420, params_of(L[li]), false));
  flops += 2.0 * 252 * 252 * 384.0 * 420;
  for (size_t i = 0; i < L.size(); ++i) {
    const auto& l = L[i];
    const float scale = std::sqrt(2.f / float(l.k * l.k * l.cin));
    auto wt = random_weights(size_t(l.k) * l.k * l.cin * l.cout, scale, 100 + unsigned(i));
    w.emplace_back(l.kind == 2 ? hwio_to_transposed_filter(wt, l.k, l.k, l.cin, l.cout)
                               : hwio_to_krsc(wt, l.k, l.k, l.cin, l.cout));
    b.emplace_back(random_weights(size_t(l.cout), 0.1f, 200 + unsigned(i)));
    out[i].reserve(size_t(convs[i]->out_h) * convs[i]->out_w * l.cout);
  }
  scu::DeviceBuffer<T> cat(size_t(252) * 252 * 384);
  auto run = [&] {
    const T* x = in.get();
    size_t i = 0;
    const T* bo[3];
    for (int blk = 0; blk < 3; ++blk) {
      do {
        convs[i]->run(x, w[i].get(), out[i].data());
        bias_relu(out[i].data(), b[i].get(), int64_t(convs[i]->out_h) * convs[i]->out_w * L[i].cout, L[i].cout, true);
        x = out[i].data();
        ++i;
      } while (L[i].kind == 1);
      bo[blk] = x;
    }
    for (int u = 0; u < 3; ++u, ++i) {
      convs[i]->run(bo[u], w[i].get(), out[i].data());
      bias_relu(out[i].data(), b[i].get(), int64_t(252) * 252 * 128, 128, true);
    }
    concat3_kernel<T><<<unsigned((252 * 252 * 384 + 255) / 256), 256, 0, g_stream>>>(
        out[i - 3].data(), out[i - 2].data(), out[i - 1].data(), 252 * 252, 128, cat.data());
    convs[i]->run(cat.data(), w[i].get(), out[i].data());
    bias_relu(out[i].data(), b[i].get(), int64_t(252) * 252 * 420, 420, false);
  };
  double us;
  if (!graph) {
    us = median_us(run, 3, 100);
  } else {
    cudaGraph_t g;
    cudaGraphExec_t exec;
    SCATTERCONV_CUDA_CHECK(cudaStreamBeginCapture(g_stream, cudaStreamCaptureModeGlobal));
    run();
    SCATTERCONV_CUDA_CHECK(cudaStreamEndCapture(g_stream, &g));
    SCATTERCONV_CUDA_CHECK(cudaGraphInstantiateWithFlags(&exec, g, 0));
    us = median_us([&] { SCATTERCONV_CUDA_CHECK(cudaGraphLaunch(exec, g_stream)); }, 3, 100);
    cudaGraphExecDestroy(exec);
    cudaGraphDestroy(g);
  }
  report(state, std::string("backbone cuDNN dense ") + type_name<T>() + (graph ? " graph" : " eager"), us,
         flops, 0, half);
}
#endif

// ---- site passes and the scan alone, per launch inside a CUDA graph -----------------------
// A graph of kGraphReps back-to-back launches of one case, timed per launch: what one site
// pass or one scan costs inside the detector's graph, node overhead included, next to an empty
// kernel's node (sites/empty-node). The site passes on the paper's scene (504 x 504, 5,124
// LiDAR-like sites): a 3x3 stride-2 conv's output sites (252 x 252 cells, the detector's block
// 1, mark kernel + scan), and a concat of three tensors with the scene's sites shifted by 0, 1
// and 2 cells (504 x 504 cells), marked (a mark kernel per input + scan) and from the inputs'
// indices (one kernel). The scan alone (scan.cuh, a 0/1 input near the scene's density,
// compacted) on a ScanBuffer (epochs, no clearing), at 2,048 to 262,144 items. (Session 14's
// one-shot rows, a state its last block cleared: 1.0-1.3 us more a launch; the path is gone.)
constexpr int kGraphReps = 20;

double graph_us_per_launch(const std::function<void()>& body) {
  body();  // sizes what the body sizes, outside the capture
  SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(g_stream));
  cudaGraph_t graph = nullptr;
  cudaGraphExec_t exec = nullptr;
  SCATTERCONV_CUDA_CHECK(cudaStreamBeginCapture(g_stream, cudaStreamCaptureModeThreadLocal));
  for (int i = 0; i < kGraphReps; ++i) body();
  SCATTERCONV_CUDA_CHECK(cudaStreamEndCapture(g_stream, &graph));
  SCATTERCONV_CUDA_CHECK(cudaGraphInstantiateWithFlags(&exec, graph, 0));
  const double us =
      median_us([&] { SCATTERCONV_CUDA_CHECK(cudaGraphLaunch(exec, g_stream)); }, 5, 100);
  cudaGraphExecDestroy(exec);
  cudaGraphDestroy(graph);
  return us / kGraphReps;
}

void bench_empty_node(benchmark::State& state) {
  const double us = graph_us_per_launch([] { empty_kernel<<<1, 32, 0, g_stream>>>(); });
  report(state, "empty kernel node (graph)", us, 0, 0, false);
}

void bench_conv_site_pass(benchmark::State& state) {
  scu::Context ctx(g_stream);
  ctx.site_count = scu::SiteCount::device;
  auto in = scu::to_device(ctx, scene(8, false));
  scu::DeviceSiteIndex out_index;
  Conv2dParams p;
  p.padding = {1, 1};
  p.stride = {2, 2};
  const auto grid = sc::conv_output_grid(504, 504, p);
  const auto g = sc::TapGeometry::make(p, grid[0], grid[1], sc::ConvDirection::forward);
  scu::DeviceSparseTensor<float> out;
  out.shape(1, grid[0], grid[1], 8, scu::detail::output_capacity(in.rows(), 1, g));
  const double us =
      graph_us_per_launch([&] { scu::detail::reached_sites(ctx, in, g, out, out_index); });
  report(state, "site pass 3x3 s2 (252x252, marked) (graph)", us, 0,
         double(grid[0]) * grid[1] * 8.0, false);
}

void bench_concat_site_pass(benchmark::State& state, bool from_indices) {
  scu::Context ctx(g_stream);
  ctx.site_count = scu::SiteCount::device;
  ctx.concat_sites_from_indices = from_indices;
  std::vector<scu::DeviceSparseTensor<__half>> ins;
  std::vector<scu::DeviceSiteIndex> ix(3);
  const auto base = scene(8, false);
  for (int shift = 0; shift < 3; ++shift) {  // x + shift, the sites shifted off the grid dropped
    sc::SparseTensor<float> t = base;
    t.coords.clear();
    t.features.clear();
    for (int64_t r = 0; r < base.num_sites(); ++r) {
      const int32_t* c = &base.coords[size_t(3 * r)];
      if (c[2] + shift >= 504) continue;
      t.coords.insert(t.coords.end(), {c[0], c[1], c[2] + shift});
      t.features.insert(t.features.end(), base.features.begin() + 8 * r, base.features.begin() + 8 * (r + 1));
    }
    ins.push_back(scu::to_device(ctx, convert_tensor<__half>(t)));
  }
  for (int i = 0; i < 3; ++i) scu::build_site_index(ctx, ins[size_t(i)], ix[size_t(i)]);
  const std::vector<const scu::DeviceSparseTensor<__half>*> in_ptrs{&ins[0], &ins[1], &ins[2]};
  const std::vector<const scu::DeviceSiteIndex*> ix_ptrs{&ix[0], &ix[1], &ix[2]};
  scu::DeviceSparseTensor<__half> out;
  scu::DeviceSiteIndex out_index;
  const double us = graph_us_per_launch(
      [&] { scu::sparse_concat_into<__half>(ctx, in_ptrs, out, &out_index, ix_ptrs); });
  report(state,
         std::string("concat of 3 x 8 ch fp16 (504x504, ") +
             (from_indices ? "sites from the indices" : "marked") + ") (graph)",
         us, 0, 504.0 * 504 * 8, true);
}

struct CompactOp {  // the scan's epilogue for the benchmark: item i to its prefix where set
  const int32_t* v;
  int32_t* out;
  __device__ int32_t value(int64_t i) const { return v[i]; }
  __device__ void apply(int64_t i, int32_t e, int32_t x) const {
    if (x) out[e] = int32_t(i);
  }
  __device__ void finish(int32_t) const {}
};

// The GEMMs of gather_gemm (cuBLASLt, bias + ReLU in its epilogue), one shape a row: every
// algorithm cuBLASLt's heuristic offers (up to 16), each timed alone (median of 50 after 5
// warm-ups), with its configuration: whether the heuristic's first (what the library takes, the
// row's time) is far from the fastest offer, and whether those are split-K ones. Shapes: m =
// Cout, n = output rows (a site capacity), k = 9 Cin, column-major as in gather_gemm.cuh.
template <class T>
void bench_lt_offers(benchmark::State& state, int m, int n, int k) {
  scu::Context ctx(g_stream);
  const bool half = std::is_same<T, __half>::value;
  const DevVec<T> w(random_weights(size_t(m) * k, 0.05f, 11)), g(random_weights(size_t(k) * n, 1.f, 12)),
      b(random_weights(size_t(m), 0.1f, 13));
  scu::DeviceBuffer<T> d(size_t(m) * n);
  const cudaDataType_t type = scu::detail::Num<T>::cuda_type;
  scu::detail::LtPlan plan;
  const auto offers = ctx.ws.lt.candidates(plan, 16, m, n, k, type, CUBLAS_COMPUTE_32F, b.get(), true,
                                           ctx.ws.cublas.capacity(), w.get(), g.get(), d.data());
  const double flops = 2.0 * m * n * k;
  const std::string name = std::string("lt GEMM ") + type_name<T>() + " m" + std::to_string(m) + " n" +
                           std::to_string(n) + " k" + std::to_string(k) + " (heuristic's first)";
  if (offers.empty()) {
    std::printf("lt offers %s: none\n", name.c_str());
    state.SkipWithError("cuBLASLt offered no algorithm");
    return;
  }
  auto config = [](const cublasLtMatmulAlgo_t& a, cublasLtMatmulAlgoConfigAttributes_t attr) {
    uint32_t v = 0;  // int32 or uint32 by attribute; all small non-negative values
    size_t written = 0;
    if (cublasLtMatmulAlgoConfigGetAttribute(&a, attr, &v, sizeof(v), &written) != CUBLAS_STATUS_SUCCESS) return -1L;
    return long(v);
  };
  double first_us = 0, best_us = 1e30;
  for (size_t i = 0; i < offers.size(); ++i) {
    plan.algo = offers[i].algo;
    plan.workspace = offers[i].workspaceSize;
    bool refused = false;
    const double us = median_us([&] {
      if (!refused && !ctx.ws.lt.run(plan, w.get(), g.get(), b.get(), d.data(), ctx.ws.cublas.data(), g_stream))
        refused = true;
    }, 5, 50);
    std::printf("lt offer %s #%zu: id %ld tile %ld stages %ld splitK %ld reduction %ld swizzle %ld custom %ld "
                "waves %.2f workspace %zu: %s%.1f us\n",
                name.c_str(), i, config(offers[i].algo, CUBLASLT_ALGO_CONFIG_ID),
                config(offers[i].algo, CUBLASLT_ALGO_CONFIG_TILE_ID), config(offers[i].algo, CUBLASLT_ALGO_CONFIG_STAGES_ID),
                config(offers[i].algo, CUBLASLT_ALGO_CONFIG_SPLITK_NUM),
                config(offers[i].algo, CUBLASLT_ALGO_CONFIG_REDUCTION_SCHEME),
                config(offers[i].algo, CUBLASLT_ALGO_CONFIG_CTA_SWIZZLING),
                config(offers[i].algo, CUBLASLT_ALGO_CONFIG_CUSTOM_OPTION), double(offers[i].wavesCount),
                offers[i].workspaceSize, refused ? "refused at run time, " : "", us);
    if (i == 0) first_us = us;
    if (!refused) best_us = std::min(best_us, us);
  }
  std::printf("lt offers %s: %zu offers, first %.1f us, fastest %.1f us\n", name.c_str(), offers.size(), first_us,
              best_us);
  const double bytes = double(sizeof(T)) * (double(m) * k + double(k) * n + double(m) * n);
  report(state, name, first_us, flops, bytes, half);
}

void bench_scan(benchmark::State& state, int64_t n) {
  std::mt19937 gen(5);
  std::bernoulli_distribution bit(0.08);
  std::vector<int32_t> host(static_cast<size_t>(n));
  for (auto& x : host) x = bit(gen);
  scu::DeviceBuffer<int32_t> v(static_cast<size_t>(n)), out(static_cast<size_t>(n));
  SCATTERCONV_CUDA_CHECK(
      cudaMemcpy(v.data(), host.data(), sizeof(int32_t) * size_t(n), cudaMemcpyHostToDevice));
  const CompactOp op{v.data(), out.data()};
  scu::detail::ScanBuffer buf(n);
  const double us = graph_us_per_launch([&] { scu::detail::scan_apply(buf, n, op, g_stream); });
  report(state, "scan " + std::to_string(n) + " epochs (graph)", us, 0, double(n) * 8.0, false);
}

void register_all() {
  auto reg = [](const std::string& name, std::function<void(benchmark::State&)> fn) {
    benchmark::RegisterBenchmark(name.c_str(), [fn](benchmark::State& s) {
      for (auto _ : s) fn(s);
    })->UseManualTime()->Iterations(1)->Unit(benchmark::kMicrosecond);
  };
  for (int c : {16, 32, 64, 128, 256}) {
    const std::string cs = std::to_string(c);
    for (int v = 0; v < 5; ++v) {
      const auto algo = v == 2   ? scu::Algo::gemm_scatter
                        : v == 3 ? scu::Algo::gather_gemm
                        : v == 4 ? scu::Algo::automatic
                                 : scu::Algo::tiled;
      const bool pipe = v != 1;
      const std::string an = v == 0   ? "tiled"
                             : v == 1 ? "tiled-1stage"
                             : v == 2 ? "gemm_scatter"
                             : v == 3 ? "gather_gemm"
                                      : "automatic";
      reg("submanifold/fp32/" + an + "/" + cs, [=](benchmark::State& s) { bench_op<float>(s, "submanifold", c, algo, pipe); });
      reg("submanifold/fp16/" + an + "/" + cs, [=](benchmark::State& s) { bench_op<__half>(s, "submanifold", c, algo, pipe); });
      reg("sparse/fp32/" + an + "/" + cs, [=](benchmark::State& s) { bench_op<float>(s, "sparse", c, algo, pipe); });
      reg("sparse/fp16/" + an + "/" + cs, [=](benchmark::State& s) { bench_op<__half>(s, "sparse", c, algo, pipe); });
    }
    // fp16 tiles at 32 input channels per step (the tiled rows take 64 from 64 channels on).
    reg("submanifold/fp16/tiled-k32/" + cs,
        [=](benchmark::State& s) { bench_op<__half>(s, "submanifold", c, scu::Algo::tiled, true, 32); });
    reg("sparse/fp16/tiled-k32/" + cs,
        [=](benchmark::State& s) { bench_op<__half>(s, "sparse", c, scu::Algo::tiled, true, 32); });
    // fp16 tiles with 2 shared stages (loads one step ahead; the tiled rows take 3 where they fit).
    reg("submanifold/fp16/tiled-2stage/" + cs,
        [=](benchmark::State& s) { bench_op<__half>(s, "submanifold", c, scu::Algo::tiled, true, 0, 2); });
    reg("sparse/fp16/tiled-2stage/" + cs,
        [=](benchmark::State& s) { bench_op<__half>(s, "sparse", c, scu::Algo::tiled, true, 0, 2); });
    // fp16 tiles with one and with two tap groups (the tiled rows let the host choose).
    for (int g : {1, 2}) {
      const std::string gn = g == 1 ? "tiled-1group/" : "tiled-2group/";
      reg("submanifold/fp16/" + gn + cs,
          [=](benchmark::State& s) { bench_op<__half>(s, "submanifold", c, scu::Algo::tiled, true, 0, 0, g); });
      reg("sparse/fp16/" + gn + cs,
          [=](benchmark::State& s) { bench_op<__half>(s, "sparse", c, scu::Algo::tiled, true, 0, 0, g); });
    }
    reg("im2col/fp32/" + cs, [=](benchmark::State& s) { bench_im2col<float>(s, c); });
    reg("im2col/fp16/" + cs, [=](benchmark::State& s) { bench_im2col<__half>(s, c); });
#if defined(SCATTERCONV_BENCH_CUDNN)
    reg("cudnn/fp32/" + cs, [=](benchmark::State& s) { bench_cudnn<float>(s, c); });
    reg("cudnn/fp16/" + cs, [=](benchmark::State& s) { bench_cudnn<__half>(s, c); });
#endif
  }
  for (bool uniform : {false, true})
    for (bool graph : {false, true}) {
      const std::string sfx = std::string(uniform ? "uniform" : "lidar") + (graph ? "/graph" : "/eager");
      reg("backbone/sparse/fp32/" + sfx, [=](benchmark::State& s) { bench_sparse_backbone<float>(s, uniform, graph); });
      reg("backbone/sparse/fp16/" + sfx, [=](benchmark::State& s) { bench_sparse_backbone<__half>(s, uniform, graph); });
      if (graph) {
        reg("backbone/sparse/fp32/" + sfx + "-capped", [=](benchmark::State& s) { bench_sparse_backbone<float>(s, uniform, true, true); });
        reg("backbone/sparse/fp16/" + sfx + "-capped", [=](benchmark::State& s) { bench_sparse_backbone<__half>(s, uniform, true, true); });
        reg("backbone/sparse/fp32/" + sfx + "-capped-ahead",
            [=](benchmark::State& s) { bench_sparse_backbone<float>(s, uniform, true, true, false, true); });
        reg("backbone/sparse/fp16/" + sfx + "-capped-ahead",
            [=](benchmark::State& s) { bench_sparse_backbone<__half>(s, uniform, true, true, false, true); });
        if (!uniform) {
          reg("backbone/sparse/fp32/" + sfx + "-capped-pdl",
              [=](benchmark::State& s) { bench_sparse_backbone<float>(s, uniform, true, true, true); });
          reg("backbone/sparse/fp16/" + sfx + "-capped-pdl",
              [=](benchmark::State& s) { bench_sparse_backbone<__half>(s, uniform, true, true, true); });
        }
      }
    }
  reg("sites/empty-node", [](benchmark::State& s) { bench_empty_node(s); });
  reg("sites/down3x3/marked", [](benchmark::State& s) { bench_conv_site_pass(s); });
  for (bool from_indices : {false, true})
    reg(std::string("sites/concat3/") + (from_indices ? "from-indices" : "marked"),
        [=](benchmark::State& s) { bench_concat_site_pass(s, from_indices); });
  // gather_gemm's GEMM shapes (m = Cout, n = rows, k = 9 Cin): the detector's blocks at ~4,800
  // pillars (capacities ~4,096 / 2,048 / 1,280) and the paper's scene at its input (5,124 rows).
  for (const auto& mnk : std::vector<std::array<int, 3>>{
           {64, 4096, 576}, {128, 2048, 1152}, {256, 1280, 2304}, {256, 5124, 2304}}) {
    const std::string sh = "m" + std::to_string(mnk[0]) + "-n" + std::to_string(mnk[1]) + "-k" + std::to_string(mnk[2]);
    reg("lt/fp32/" + sh, [=](benchmark::State& s) { bench_lt_offers<float>(s, mnk[0], mnk[1], mnk[2]); });
    reg("lt/fp16/" + sh, [=](benchmark::State& s) { bench_lt_offers<__half>(s, mnk[0], mnk[1], mnk[2]); });
  }
  for (int64_t n : {2048, 16384, 65536, 262144})
    reg("scan/epochs/" + std::to_string(n), [=](benchmark::State& s) { bench_scan(s, n); });
#if defined(SCATTERCONV_BENCH_CUDNN)
  for (bool graph : {false, true}) {
    const std::string sfx = graph ? "graph" : "eager";
    reg("backbone/cudnn/fp32/" + sfx, [=](benchmark::State& s) { bench_dense_backbone<float>(s, graph); });
    reg("backbone/cudnn/fp16/" + sfx, [=](benchmark::State& s) { bench_dense_backbone<__half>(s, graph); });
  }
#endif
}

}  // namespace

int main(int argc, char** argv) {
  int devices = 0;
  if (cudaGetDeviceCount(&devices) != cudaSuccess || devices == 0) {
    std::printf("SKIPPED: no CUDA device\n");
    return 77;
  }
  cudaDeviceProp prop;
  SCATTERCONV_CUDA_CHECK(cudaGetDeviceProperties(&prop, 0));
  SCATTERCONV_CUDA_CHECK(cudaStreamCreateWithFlags(&g_stream, cudaStreamNonBlocking));
#if defined(SCATTERCONV_BENCH_CUDNN)
  CUDNN_CHECK(cudnnCreate(&g_cudnn));
  CUDNN_CHECK(cudnnSetStream(g_cudnn, g_stream));
  std::printf("cuDNN %zu\n", cudnnGetVersion());
#endif
  int rt = 0;
  cudaRuntimeGetVersion(&rt);
  measure_ceilings();
  std::printf("device: %s, %d SMs, CUDA runtime %d\n", prop.name, prop.multiProcessorCount, rt);
  std::printf("measured: fp32 GEMM %.1f TFLOP/s, fp16 GEMM %.1f TFLOP/s, copy %.2f TB/s, launch %.2f us\n",
              g_ceil.fp32_flops * 1e-12, g_ceil.fp16_flops * 1e-12, g_ceil.copy_bytes * 1e-12, g_ceil.launch_us);
  register_all();
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  std::printf("\n| case | median us | floor us | measured / (floor + launch) |\n|---|---:|---:|---:|\n");
  for (const auto& r : g_rows)
    std::printf("| %s | %.1f | %.2f | %.1f |\n", r.name.c_str(), r.us, r.floor_us,
                r.us / (r.floor_us + g_ceil.launch_us));
  return 0;
}
