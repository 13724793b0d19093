// CPU benchmarks: the scatter operators against dense im2col on the same data and weights, in
// the paper's setting (504 x 504 grid, 5,124 active sites, 3x3 kernel), and the whole
// PointPillars backbone of DESIGN.md. bench/report.py turns the JSON output into the tables of
// docs/benchmarks.md.
#include <benchmark/benchmark.h>

#include <map>
#include <memory>
#include <tuple>

#include <scatterconv/scatterconv.hpp>

#include "../examples/common/synthetic_sites.hpp"

using namespace scatterconv;
using examples::SiteLayout;

namespace {

constexpr int kGrid = 504;
constexpr int64_t kSites = 5124;
const Conv2dParams kSame{{3, 3}, {1, 1}, {1, 1}, {1, 1}};

struct Scene {
  SparseTensor<float> sparse;
  DenseTensor<float> dense;
  std::vector<float> weight, bias;
};

// Built once per (layout, channels) and shared by every benchmark of that case, so sparse and
// dense see the same data and weights.
const Scene& scene(SiteLayout layout, int channels) {
  static std::map<std::pair<int, int>, std::unique_ptr<Scene>> cache;
  auto& s = cache[{int(layout), channels}];
  if (!s) {
    s = std::make_unique<Scene>();
    s->sparse = examples::synthetic_sites(kGrid, kGrid, kSites, channels, layout, 7);
    s->dense = densify(s->sparse);
    s->weight = examples::random_weights(size_t(9) * channels * channels, 11, 0.05f);
    s->bias = examples::random_weights(size_t(channels), 12, 0.05f);
  }
  return *s;
}

SiteLayout layout_of(const benchmark::State& st) { return SiteLayout(st.range(0)); }
const char* layout_name(SiteLayout l) { return l == SiteLayout::uniform ? "uniform" : "lidar"; }

void flops(benchmark::State& st, double per_iteration) {
  st.counters["GFLOP/s"] = benchmark::Counter(per_iteration * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

void BM_Submanifold(benchmark::State& st) {
  const int c = int(st.range(1));
  const auto& s = scene(layout_of(st), c);
  const SiteIndex index(s.sparse);
  SparseTensor<float> out;
  cpu::Workspace<float> ws;
  for (auto _ : st) {
    cpu::submanifold_conv2d_into(s.sparse, index, s.weight.data(), s.bias.data(), c, kSame, true, out, &ws);
    benchmark::DoNotOptimize(out.features.data());
  }
  st.SetLabel(layout_name(layout_of(st)));
  st.counters["sites"] = double(s.sparse.num_sites());
  flops(st, 2.0 * s.sparse.num_sites() * 9 * c * c);
}

void BM_Sparse(benchmark::State& st) {
  const int c = int(st.range(1));
  const auto& s = scene(layout_of(st), c);
  SparseTensor<float> out;
  SiteIndex out_index;
  cpu::Workspace<float> ws;
  for (auto _ : st) {
    cpu::sparse_conv2d_into(s.sparse, s.weight.data(), s.bias.data(), c, kSame, true, out, &out_index, &ws);
    benchmark::DoNotOptimize(out.features.data());
  }
  st.SetLabel(layout_name(layout_of(st)));
  st.counters["sites"] = double(s.sparse.num_sites());
  st.counters["out_sites"] = double(out.num_sites());
  flops(st, 2.0 * s.sparse.num_sites() * 9 * c * c);
}

void BM_DenseIm2col(benchmark::State& st) {
  const int c = int(st.range(1));
  const auto& s = scene(layout_of(st), c);
  for (auto _ : st) {
    auto out = dense::conv2d_im2col(s.dense, s.weight.data(), s.bias.data(), c, kSame, true);
    benchmark::DoNotOptimize(out.data.data());
  }
  st.SetLabel(layout_name(layout_of(st)));
  flops(st, 2.0 * kGrid * kGrid * 9 * c * c);
}

// The GEMM part alone: the operators' chunked products against one Eigen product of the same
// shape (N x Cin times Cin x 9 Cout) with Eigen's own threading.
void BM_GemmScatterChunks(benchmark::State& st) {
  const int c = int(st.range(1));
  const auto& s = scene(layout_of(st), c);
  std::vector<float> packed, products(size_t(s.sparse.num_sites()) * 9 * c);
  cpu::detail::pack_weight(s.weight.data(), 9, c, c, packed);
  for (auto _ : st) {
    cpu::detail::site_products(s.sparse.features.data(), s.sparse.num_sites(), c, packed.data(), 9 * c, products.data(),
                               scatterconv::detail::kScatterChunk);
    benchmark::DoNotOptimize(products.data());
  }
  flops(st, 2.0 * s.sparse.num_sites() * 9 * c * c);
}

void BM_GemmEigen(benchmark::State& st) {
  const int c = int(st.range(1));
  const auto& s = scene(layout_of(st), c);
  using Mat = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const Eigen::Map<const Mat> x(s.sparse.features.data(), s.sparse.num_sites(), c);
  const Mat w = Mat::Random(c, 9 * c);
  Mat p(s.sparse.num_sites(), 9 * c);
  for (auto _ : st) {
    p.noalias() = x * w;
    benchmark::DoNotOptimize(p.data());
  }
  flops(st, 2.0 * s.sparse.num_sites() * 9 * c * c);
}

void channel_args(benchmark::internal::Benchmark* b) {
  for (int layout : {int(SiteLayout::uniform), int(SiteLayout::lidar)})
    for (int c : {16, 32, 64, 128, 256}) b->Args({layout, c});
  b->ArgNames({"layout", "channels"})->Unit(benchmark::kMillisecond)->UseRealTime();
}

BENCHMARK(BM_Submanifold)->Apply(channel_args);
BENCHMARK(BM_Sparse)->Apply(channel_args);
BENCHMARK(BM_DenseIm2col)->Apply(channel_args);
BENCHMARK(BM_GemmScatterChunks)->Apply(channel_args);
BENCHMARK(BM_GemmEigen)->Apply(channel_args);

// --- the whole backbone of DESIGN.md, random weights -----------------------------------------
// Three blocks (a stride-2 sparse conv, then 3, 5, 5 submanifold convs; 64, 128, 256 channels),
// three transposed upsamples to stride 2 (128 channels each: 1x1/1, 2x2/2, 4x4/4) and the sparse
// concat; then, timed apart, the 1x1 head (21 layers x 2 yaws x (1 score + 7 box + 2 direction)
// = 420 outputs) at the concat's sites.
struct Layer {
  enum Kind { sparse, submanifold, transposed } kind;
  int cin, cout;
  Conv2dParams params;
  std::vector<float> weight, bias;
};

struct Backbone {
  std::vector<Layer> blocks[3];
  Layer up[3], head;
  Backbone() {
    const int widths[3] = {64, 128, 256}, convs[3] = {4, 6, 6};
    const Conv2dParams down{{3, 3}, {2, 2}, {1, 1}, {1, 1}};
    uint64_t seed = 100;
    const auto make = [&seed](Layer::Kind k, int cin, int cout, Conv2dParams p) {
      Layer l{k, cin, cout, p, examples::random_weights(size_t(p.kernel_volume()) * cin * cout, seed++, 0.05f),
              examples::random_weights(size_t(cout), seed++, 0.05f)};
      return l;
    };
    int cin = 64;
    for (int b = 0; b < 3; ++b) {
      blocks[b].push_back(make(Layer::sparse, cin, widths[b], down));
      for (int i = 1; i < convs[b]; ++i) blocks[b].push_back(make(Layer::submanifold, widths[b], widths[b], kSame));
      cin = widths[b];
    }
    for (int b = 0; b < 3; ++b) {
      const int k = 1 << b;
      up[b] = make(Layer::transposed, widths[b], 128, Conv2dParams{{k, k}, {k, k}, {0, 0}, {1, 1}});
    }
    head = make(Layer::submanifold, 384, 420, Conv2dParams{{1, 1}, {1, 1}, {0, 0}, {1, 1}});
  }
};

const Backbone& backbone() {
  static const Backbone b;
  return b;
}

// The buffers of one sparse backbone pass, kept across frames as a detector keeps them: the
// steady state allocates nothing.
struct SparseRun {
  SparseTensor<float> x, y, ups[3], cat;
  SiteIndex index;
  cpu::Workspace<float> ws;
};

const SparseTensor<float>& run_sparse(const Backbone& net, const SparseTensor<float>& pillars, SparseRun& run) {
  const SparseTensor<float>* in = &pillars;
  for (int b = 0; b < 3; ++b) {
    for (const auto& l : net.blocks[b]) {
      if (l.kind == Layer::sparse)
        cpu::sparse_conv2d_into(*in, l.weight.data(), l.bias.data(), l.cout, l.params, true, run.y, &run.index, &run.ws);
      else
        cpu::submanifold_conv2d_into(*in, run.index, l.weight.data(), l.bias.data(), l.cout, l.params, true, run.y, &run.ws);
      std::swap(run.x, run.y);
      in = &run.x;
    }
    const auto& u = net.up[b];
    cpu::sparse_conv_transpose2d_into(run.x, u.weight.data(), u.bias.data(), u.cout, u.params, true, run.ups[b], nullptr, &run.ws);
  }
  sparse_concat_into<float>({&run.ups[0], &run.ups[1], &run.ups[2]}, run.cat);
  return run.cat;
}

DenseTensor<float> run_dense(const Backbone& net, const DenseTensor<float>& pillars) {
  DenseTensor<float> x = pillars, ups[3];
  for (int b = 0; b < 3; ++b) {
    for (const auto& l : net.blocks[b]) x = dense::conv2d_im2col(x, l.weight.data(), l.bias.data(), l.cout, l.params, true);
    const auto& u = net.up[b];
    ups[b] = dense::conv_transpose2d_col2im(x, u.weight.data(), u.bias.data(), u.cout, u.params, true);
  }
  DenseTensor<float> cat(1, ups[0].height, ups[0].width, 384);
  for (int64_t p = 0; p < cat.pixels(); ++p)
    for (int b = 0; b < 3; ++b)
      std::copy_n(ups[b].data.data() + p * 128, 128, cat.data.data() + p * 384 + b * 128);
  return cat;
}

void BM_BackboneSparse(benchmark::State& st) {
  const auto& s = scene(layout_of(st), 64);
  SparseRun run;
  int64_t out_sites = 0;
  for (auto _ : st) {
    const auto& out = run_sparse(backbone(), s.sparse, run);
    out_sites = out.num_sites();
    benchmark::DoNotOptimize(out.features.data());
  }
  st.SetLabel(layout_name(layout_of(st)));
  st.counters["concat_sites"] = double(out_sites);
}

void BM_BackboneDense(benchmark::State& st) {
  const auto& s = scene(layout_of(st), 64);
  for (auto _ : st) {
    auto out = run_dense(backbone(), s.dense);
    benchmark::DoNotOptimize(out.data.data());
  }
  st.SetLabel(layout_name(layout_of(st)));
}

// The 1x1 head on the backbone's output: at the concat's active sites, or on the dense map.
void BM_HeadSparse(benchmark::State& st) {
  const auto& s = scene(layout_of(st), 64);
  SparseRun run;
  cpu::Workspace<float> ws;
  const auto& features = run_sparse(backbone(), s.sparse, run);
  const SiteIndex index(features);
  const auto& h = backbone().head;
  SparseTensor<float> out;
  for (auto _ : st) {
    cpu::submanifold_conv2d_into(features, index, h.weight.data(), h.bias.data(), h.cout, h.params, false, out, &ws);
    benchmark::DoNotOptimize(out.features.data());
  }
  st.SetLabel(layout_name(layout_of(st)));
  st.counters["sites"] = double(features.num_sites());
}

void BM_HeadDense(benchmark::State& st) {
  const auto& s = scene(layout_of(st), 64);
  const auto features = run_dense(backbone(), s.dense);
  const auto& h = backbone().head;
  for (auto _ : st) {
    auto out = dense::conv2d_im2col(features, h.weight.data(), h.bias.data(), h.cout, h.params, false);
    benchmark::DoNotOptimize(out.data.data());
  }
  st.SetLabel(layout_name(layout_of(st)));
}

void layout_args(benchmark::internal::Benchmark* b) {
  b->Arg(int(SiteLayout::uniform))->Arg(int(SiteLayout::lidar))->ArgNames({"layout"});
  b->Unit(benchmark::kMillisecond)->UseRealTime();
}
BENCHMARK(BM_BackboneSparse)->Apply(layout_args);
BENCHMARK(BM_BackboneDense)->Apply(layout_args);
BENCHMARK(BM_HeadSparse)->Apply(layout_args);
BENCHMARK(BM_HeadDense)->Apply(layout_args);

}  // namespace

BENCHMARK_MAIN();
