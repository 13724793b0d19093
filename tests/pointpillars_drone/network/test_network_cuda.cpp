// The CUDA network (CudaNetwork, network_cuda.hpp) against the CPU network (Network), on
// random-weight models written by the test (random_model.hpp: the tiny config of the parity
// fixture and a medium one with the default channel counts) and generated frames (printed seed):
//
//   - fp32 raw head outputs within 1e-4 relative (|gpu - cpu| <= 1e-4 max(|cpu|, 1)), the
//     head sites exactly, eager and graph, sparse and dense backbone;
//   - fp16 within 5e-2 relative, and within 3x the error that fp16 storage alone causes
//     (Fp16StorageReference: the CPU layers with every map rounded to half);
//   - detections after NMS identical in "clear" cases: score thresholds chosen where the
//     reference's decisions have margins above the precision's tolerance (decision_margins);
//   - the candidate view holds every anchor that can pass the threshold, no other;
//   - steady-state frames allocate nothing and capture nothing;
//   - speculative site capacities in the graph: a frame that overflows them is run again
//     with grown ones, and gives eager mode's outputs;
//   - bad input is refused with a message; drone-detect --device cuda end to end;
//   - the PyTorch parity fixture when it exists (NETWORK_PARITY_DIR or the CTest fixture).
//
// Exits 77 (skipped) without a CUDA device. The "[nogpu]" cases run only without one: the CUDA
// path must then fail with a clear message.
#define CATCH_CONFIG_RUNNER
#include <catch2/catch.hpp>

#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <iostream>
#include <map>
#include <sstream>

#include <nlohmann/json.hpp>

#include "../pillar_test_frames.hpp"
#include "fp16_storage_reference.hpp"
#include "network_cuda_test_util.hpp"
#include "pointpillars_drone/frames/las_frames.hpp"
#include "pointpillars_drone/las/writer.hpp"

using namespace scatterconv::drone;
using namespace scatterconv::drone::testing;

namespace {

uint64_t g_seed = 0;
bool g_have_gpu = false;

constexpr double kTolFp32 = 1e-4, kTolFp16 = 5e-2;

struct TestFrame {
  std::string name;
  std::vector<DetectorPoint> points;
  Pillars pillars;
  HeadOutput cpu, ref16;  // the CPU network's outputs, and the fp16-storage reference's
};

// Frames of a model: empty, a sparse one, a busy one (the pillar limit reached in the medium
// config), the sparse one again (buffers reused after a bigger frame), two more.
std::vector<TestFrame> frames_for(const Model& m, bool with_ref16) {
  std::mt19937_64 rng(g_seed ^ std::hash<std::string>{}(m.name));
  const PillarConfig& pc = m.config().pillars;
  const bool medium = m.name == "medium";
  std::vector<TestFrame> f(6);
  f[0].name = "empty";
  f[1].name = "sparse";
  f[1].points = scene_frame(rng, pc, 300, 4, 60);
  f[2].name = "busy";
  f[2].points = scene_frame(rng, pc, medium ? 16000 : 5000, 25, medium ? 2000 : 600);
  f[3] = f[1];
  f[3].name = "sparse again";
  f[4].name = "sparse 2";
  f[4].points = scene_frame(rng, pc, 500, 8, 100);
  f[5].name = "busy 2";
  f[5].points = scene_frame(rng, pc, medium ? 9000 : 3000, 40, medium ? 1000 : 300);
  Pillarizer pz(pc);
  Fp16StorageReference ref16(*m.net);
  for (auto& fr : f) {
    pz.run(fr.points.data(), int64_t(fr.points.size()), fr.pillars);
    m.net->run(fr.pillars, fr.cpu);
    if (with_ref16) ref16.run(fr.pillars, fr.ref16);
  }
  return f;
}

const Model& tiny_model() {
  static Model m = make_model("tiny", tiny_config_json(), 1);
  return m;
}
const Model& medium_model() {
  static Model m = make_model("medium", medium_config_json(), 2);
  return m;
}
const std::vector<TestFrame>& frames_of(const Model& m) {
  static std::map<std::string, std::vector<TestFrame>> cache;
  auto it = cache.find(m.name);
  if (it == cache.end()) it = cache.emplace(m.name, frames_for(m, true)).first;
  return it->second;
}

// Head outputs of the same sites within tol; returns the three worst errors.
std::array<RelError, 3> check_head(const HeadOutput& got, const HeadOutput& ref, double tol) {
  REQUIRE(got.height == ref.height);
  REQUIRE(got.width == ref.width);
  REQUIRE(got.num_sites() == ref.num_sites());
  REQUIRE(got.sites == ref.sites);
  const std::array<RelError, 3> e = {max_rel_error(got.cls, ref.cls), max_rel_error(got.box, ref.box),
                                     max_rel_error(got.dir, ref.dir)};
  INFO("cls " << e[0].str() << ", box " << e[1].str() << ", dir " << e[2].str());
  CHECK(e[0].worst <= tol);
  CHECK(e[1].worst <= tol);
  CHECK(e[2].worst <= tol);
  return e;
}

HeadOutput poisoned() {
  HeadOutput h;
  h.sites.assign(6, -7);
  h.cls.assign(5, NAN);
  h.box.assign(5, NAN);
  h.dir.assign(5, NAN);
  return h;
}

// A score threshold for a "clear" comparison: the largest k <= max_k such that the reference's
// top k + 1 logits are all more than 2 m apart (so neither the threshold nor the order of the k
// candidates can change under errors below m), cut in the middle of the k-th gap. m: for fp32
// the raw tolerance (1e-4 of the largest logit); for fp16 three times the largest error the
// fp16-storage reference makes at those logits (what half storage costs there); at least
// min_rel_margin of the largest logit. NAN: no clear cut in this frame.
double clear_threshold(const HeadOutput& ref, const HeadOutput* ref16, int max_k, int* k_out,
                       double min_rel_margin = 0) {
  const std::vector<float>& v = ref.cls;
  if (v.size() < 2) return NAN;
  const size_t top = std::min(v.size(), size_t(max_k + 1));
  std::vector<size_t> idx(v.size());
  for (size_t i = 0; i < idx.size(); ++i) idx[i] = i;
  std::partial_sort(idx.begin(), idx.begin() + std::ptrdiff_t(top), idx.end(),
                    [&](size_t a, size_t b) { return v[a] > v[b] || (v[a] == v[b] && a < b); });
  double m = kTolFp32 * std::max(1.0, double(std::abs(v[idx[0]])));
  if (ref16) {
    m = 0;
    for (size_t i = 0; i < top; ++i) m = std::max(m, 3.0 * std::abs(double(ref16->cls[idx[i]]) - v[idx[i]]));
  }
  m = std::max(m, min_rel_margin * std::max(1.0, double(std::abs(v[idx[0]]))));
  const auto at = [&](size_t i) { return double(v[idx[i]]); };
  for (int k = int(top) - 1; k >= 1; --k) {
    bool clear = at(size_t(k - 1)) - at(size_t(k)) > 2 * m;
    for (int i = 1; i < k && clear; ++i) clear = at(size_t(i - 1)) - at(size_t(i)) > 2 * m;
    if (clear) {
      *k_out = k;
      const double logit = 0.5 * (at(size_t(k - 1)) + at(size_t(k)));
      return 1.0 / (1.0 + std::exp(-logit));
    }
  }
  return NAN;
}

std::string frame_info(const Model& m, const TestFrame& f) {
  std::ostringstream s;
  s << m.name << " frame '" << f.name << "': " << f.points.size() << " points, " << f.pillars.num_pillars()
    << " pillars, " << f.cpu.num_sites() << " head sites";
  return s.str();
}

}  // namespace

TEST_CASE("fp32: the CUDA network's head outputs equal the CPU network's", "[cuda][fp32]") {
  for (const Model* m : {&tiny_model(), &medium_model()}) {
    const auto& frames = frames_of(*m);
    for (bool graph : {true, false})
    for (int streams = 0; streams < 4; ++streams) {  // bit 0: the upsamples on their own stream;
      const bool overlap = streams & 1, ahead = streams & 2;  // bit 1: the site passes on theirs
      CudaNetworkOptions o;
      o.graph = graph;
      o.overlap_upsamples = overlap;
      o.sites_ahead = ahead;
      CudaNetwork gpu(m->layers(), m->config().pillars, o);
      for (int pass = 0; pass < 2; ++pass)
        for (const TestFrame& f : frames) {
          INFO(frame_info(*m, f) << (graph ? ", graph" : ", eager") << (overlap ? ", overlapped upsamples" : "")
                                 << (ahead ? ", sites ahead" : "") << ", pass " << pass);
          HeadOutput out = poisoned();
          CudaFrameTimes t;
          gpu.run(f.pillars, out, &t);
          const auto e = check_head(out, f.cpu, kTolFp32);
          CHECK(gpu.last_head_sites() == f.cpu.num_sites());
          if (pass == 0)
            std::printf("fp32 %-6s %-5s%s%s %-12s sites %6lld: max rel error cls %.2e box %.2e dir %.2e; network %.3f ms\n",
                        m->name.c_str(), graph ? "graph" : "eager", overlap ? " overlap" : "", ahead ? " ahead" : "",
                        f.name.c_str(),
                        (long long)out.num_sites(), e[0].worst, e[1].worst, e[2].worst, t.network_ms);
        }
      // Steady state: a third pass over the same frames allocates nothing, and (the site
      // capacities having seen every frame; they shrink only after 64 frames) captures nothing.
      const int64_t before = cuda_allocation_count(), captures = gpu.graph_captures();
      HeadOutput out;
      for (const TestFrame& f : frames) gpu.run(f.pillars, out);
      CHECK(cuda_allocation_count() == before);
      CHECK(gpu.graph_captures() == captures);
      CHECK(gpu.graph_captures() >= (graph ? 1 : 0));
      if (!graph) CHECK(gpu.graph_captures() == 0);
      if (!graph) CHECK(gpu.capacity_regrows() == 0);
    }
  }
}

TEST_CASE("fp16: the CUDA network is within the tolerance of fp16 storage", "[cuda][fp16]") {
  for (const Model* m : {&tiny_model(), &medium_model()})
  for (int streams = 0; streams < 4; ++streams) {
    const bool overlap = streams & 1, ahead = streams & 2;
    CudaNetworkOptions o;
    o.precision = Precision::fp16;
    o.overlap_upsamples = overlap;
    o.sites_ahead = ahead;
    CudaNetwork gpu(m->layers(), m->config().pillars, o);
    for (const TestFrame& f : frames_of(*m)) {
      INFO(frame_info(*m, f) << (overlap ? ", overlapped upsamples" : "") << (ahead ? ", sites ahead" : ""));
      HeadOutput out = poisoned();
      gpu.run(f.pillars, out);
      const auto e32 = check_head(out, f.cpu, kTolFp16);
      const auto eref = check_head(f.ref16, f.cpu, kTolFp16);  // what fp16 storage alone costs
      const auto e16 = check_head(out, f.ref16, kTolFp16);
      for (int k = 0; k < 3; ++k) {
        INFO("output " << k << ": gpu fp16 vs cpu fp32 " << e32[size_t(k)].worst << ", fp16-storage reference vs cpu "
                       << eref[size_t(k)].worst);
        CHECK(e32[size_t(k)].worst <= std::max(3 * eref[size_t(k)].worst, 1e-3));
      }
      std::printf("fp16 %-6s %-12s sites %6lld: vs cpu fp32 cls %.2e box %.2e dir %.2e; fp16-storage reference vs cpu "
                  "cls %.2e box %.2e dir %.2e; vs that reference cls %.2e\n",
                  m->name.c_str(), f.name.c_str(), (long long)out.num_sites(), e32[0].worst, e32[1].worst, e32[2].worst,
                  eref[0].worst, eref[1].worst, eref[2].worst, e16[0].worst);
    }
  }
}

TEST_CASE("the GPU pillarizers equal the CPU Pillarizer bit for bit", "[cuda][pillarizer]") {
  const Model& m = tiny_model();
  std::mt19937_64 rng(g_seed + 5);
  for (int trial = 0; trial < 4; ++trial) {
    PillarConfig c = m.config().pillars;  // the network's grid; limits varied, overflowing
    c.max_points_per_pillar = 1 + int(rng() % 40);
    c.max_pillars = 50 + int(rng() % 4000);
    c.use_intensity = trial % 3 != 0;
    std::vector<std::vector<DetectorPoint>> frames = {{}, clumped_frame(rng, c, 20000), clumped_frame(rng, c, 70000)};
    frames.push_back(frames[1]);
    for (PillarizerMode mode : {PillarizerMode::in_graph, PillarizerMode::thrust})
      for (bool graph : {true, false}) {
        CudaNetworkOptions o;
        o.graph = graph;
        o.pillarizer = mode;
        o.speculative_capacities = false;  // captures counted below: only the point capacity's
        CudaNetwork gpu(m.layers(), c, o);
        int64_t allocations = 0;
        for (size_t f = 0; f < frames.size(); ++f) {
          INFO("trial " << trial << " (max points " << c.max_points_per_pillar << ", max pillars " << c.max_pillars
                        << ") frame " << f << " of " << frames[f].size() << " points, "
                        << (mode == PillarizerMode::in_graph ? "in graph" : "thrust") << (graph ? ", graph" : ", eager"));
          Pillars want, got;
          Pillarizer(c).run(frames[f].data(), int64_t(frames[f].size()), want);
          HeadOutput out;
          PillarStats st;
          if (f == 3) allocations = cuda_allocation_count();
          gpu.detect(frames[f].data(), int64_t(frames[f].size()), 0.3, out, st);
          got.features.assign(7, NAN);  // poison
          gpu.download_pillars(got);
          const PillarStats& w = want.stats;
          CHECK(st.points_in == w.points_in);
          CHECK(st.points_out_of_range == w.points_out_of_range);
          CHECK(st.points_over_pillar_limit == w.points_over_pillar_limit);
          CHECK(st.pillars_over_limit == w.pillars_over_limit);
          CHECK(st.points_in_dropped_pillars == w.points_in_dropped_pillars);
          CHECK(st.points_used == w.points_used);
          CHECK(st.pillars == w.pillars);
          CHECK(got.stats.pillars == w.pillars);
          REQUIRE(got.coords == want.coords);
          REQUIRE(got.offsets == want.offsets);
          REQUIRE(got.features.size() == want.features.size());
          size_t mismatches = 0;
          for (size_t i = 0; i < want.features.size(); ++i)
            mismatches += std::memcmp(&got.features[i], &want.features[i], sizeof(float)) != 0;
          CHECK(mismatches == 0);
          if (f == 3 && mode == PillarizerMode::in_graph) CHECK(cuda_allocation_count() == allocations);
        }
        // In the graph the pillarizer's capacity grew once (70,000 points > 2^15): two captures.
        if (graph) CHECK(gpu.graph_captures() == (mode == PillarizerMode::in_graph ? 2 : 1));
        CHECK(gpu.capacity_regrows() == 0);
      }
  }
}

TEST_CASE("graph replays equal eager runs; a replay is deterministic", "[cuda][graph]") {
  const Model& m = tiny_model();
  const auto& frames = frames_of(m);
  for (Precision p : {Precision::fp32, Precision::fp16}) {
    CudaNetworkOptions eo, go;
    eo.precision = go.precision = p;
    eo.graph = false;
    CudaNetwork eager(m.layers(), m.config().pillars, eo), graph(m.layers(), m.config().pillars, go);
    // Every frame once first: the site capacities then hold them all (they shrink only after
    // 64 frames), so that b and c below are replays of one captured graph.
    for (const TestFrame& f : frames) {
      HeadOutput warm;
      graph.run(f.pillars, warm);
    }
    for (const TestFrame& f : frames) {
      INFO(frame_info(m, f) << " " << precision_name(p));
      HeadOutput a, b, c;
      eager.run(f.pillars, a);
      graph.run(f.pillars, b);
      const int64_t captures = graph.graph_captures(), regrows = graph.capacity_regrows();
      graph.run(f.pillars, c);
      check_head(b, a, p == Precision::fp32 ? 1e-5 : 1e-2);
      CHECK(graph.graph_captures() == captures);
      CHECK(graph.capacity_regrows() == regrows);
      // The tiny model's layers take the deterministic kernels (tiled, one-to-one scatters,
      // cuBLAS): a replay of the same frame gives the same bits.
      CHECK(b.cls == c.cls);
      CHECK(b.box == c.box);
      CHECK(b.dir == c.dir);
    }
  }
}

namespace {
// Two candidate views of the same frame: the same sites and candidate anchors (cls -inf
// elsewhere), the candidates' values within tol (1 + |want|).
void check_candidates(const HeadOutput& got, const HeadOutput& want, double tol) {
  REQUIRE(got.sites == want.sites);
  REQUIRE(got.cls.size() == want.cls.size());
  REQUIRE(got.box.size() == want.box.size());
  REQUIRE(got.dir.size() == want.dir.size());
  size_t bad = 0, candidates = 0;
  const size_t a = want.cls.size() / std::max<size_t>(1, want.sites.size() / 2);
  for (size_t e = 0; e < want.cls.size(); ++e) {
    const float g = got.cls[e], w = want.cls[e];
    if (w == -INFINITY || g == -INFINITY) {
      bad += g != w;
      continue;
    }
    ++candidates;
    bad += !(std::abs(double(g) - w) <= tol * (1 + std::abs(double(w))));
    for (int k = 0; k < 7; ++k)
      bad += !(std::abs(double(got.box[e * 7 + size_t(k)]) - want.box[e * 7 + size_t(k)]) <=
               tol * (1 + std::abs(double(want.box[e * 7 + size_t(k)]))));
    for (int k = 0; k < 2; ++k)
      bad += !(std::abs(double(got.dir[e * 2 + size_t(k)]) - want.dir[e * 2 + size_t(k)]) <=
               tol * (1 + std::abs(double(want.dir[e * 2 + size_t(k)]))));
  }
  INFO(candidates << " candidates of " << want.sites.size() / 2 << " sites x " << a << " anchors");
  CHECK(bad == 0);
}

// The output sites of the network's first sparse conv on these pillars, by the CPU library's
// operator (one channel of ones): what block 1's capacity must hold.
int64_t first_conv_sites(const NetworkLayers& L, const Pillars& p) {
  const ConvLayer& conv = L.blocks.at(0).at(0);
  REQUIRE(conv.kind == LayerKind::sparse_conv);
  scatterconv::SparseTensor<float> x;
  x.height = L.input_height;
  x.width = L.input_width;
  x.channels = 1;
  for (int64_t q = 0; q < p.num_pillars(); ++q) {
    x.coords.push_back(0);
    x.coords.push_back(p.coords[size_t(2 * q)]);
    x.coords.push_back(p.coords[size_t(2 * q + 1)]);
  }
  x.features.assign(size_t(p.num_pillars()), 1.0f);
  const std::vector<float> w(size_t(conv.params.kernel_volume()), 1.0f);
  return scatterconv::cpu::sparse_conv2d(x, w.data(), nullptr, 1, conv.params).num_sites();
}
}  // namespace

// Speculative site capacities (docs/network.md, "Site capacities in the graph"), tiny and medium
// models: the first frame runs with the bounds, after it the capacities shrink to what its
// counts ask for; a much larger frame then overflows them (block 1's at least), the network
// grows them, captures again and runs the frame again before returning; the small frame after
// it runs on the grown capacities. Every frame's
// outputs must equal eager mode's (exact host counts), through run() (raw head outputs) and
// detect() (the in-graph pillarizer, whose whole graph is run again; candidates, detections).
TEST_CASE("graph site capacities: shrink, overflow, regrow and rerun give eager mode's outputs", "[cuda][capacity]") {
  int64_t clear_all = 0;  // clear frames over every model and precision (detect() path)
  for (const Model* model : {&tiny_model(), &medium_model()}) {
    for (Precision p : {Precision::fp32, Precision::fp16}) {
      const Model& m = *model;
      const auto& frames = frames_of(m);
      const TestFrame& small = frames[1];  // "sparse"
      const TestFrame& large = frames[2];  // "busy"
      const std::vector<const TestFrame*> seq = {&small, &large, &small};
      const bool fp32 = p == Precision::fp32;
      // Graph against eager: the tiny model's tolerance of [graph]; the medium one's layers take
      // atomics (gemm_scatter) and other GEMM shapes, within the CPU comparison's tolerance.
      const double tol = &m == &tiny_model() ? (fp32 ? 1e-5 : 1e-2) : (fp32 ? kTolFp32 : kTolFp16);
      CudaNetworkOptions eo, go;
      eo.precision = go.precision = p;
      eo.graph = false;
      CudaNetwork eager(m.layers(), m.config().pillars, eo);
      std::vector<HeadOutput> wants(seq.size()), gots(seq.size());
      for (int path = 0; path < 4; ++path) {  // 0: run(), 1: detect(); 2, 3: the same with the site passes ahead
        go.sites_ahead = path >= 2;
        const bool run_path = path % 2 == 0;
        CudaNetwork graph(m.layers(), m.config().pillars, go);
        const std::vector<int64_t> bounds = graph.site_capacities();
        size_t capped = 1;  // the concat, the upsamples of stride > 1, the sparse convs
        for (const auto& u : m.layers().upsamples) capped += u.params.stride[0] * u.params.stride[1] > 1;
        for (const auto& block : m.layers().blocks)
          for (const auto& l : block) capped += l.kind == LayerKind::sparse_conv;
        REQUIRE(bounds.size() == capped);
        int64_t allocations = 0, regrows_after_large = 0, clear = 0;
        for (size_t i = 0; i < seq.size(); ++i) {
          const TestFrame& f = *seq[i];
          INFO(frame_info(m, f) << " " << precision_name(p)
                                << (run_path ? ", run()" : ", detect()") << (go.sites_ahead ? ", sites ahead" : "")
                                << ", frame " << i
                                << " of the sequence; regrows so far " << graph.capacity_regrows() << ", captures "
                                << graph.graph_captures());
          if (run_path) {
            wants[i] = poisoned();
            gots[i] = poisoned();
            eager.run(f.pillars, wants[i]);
            graph.run(f.pillars, gots[i]);
            check_head(gots[i], wants[i], tol);
            check_head(gots[i], f.cpu, fp32 ? kTolFp32 : kTolFp16);
            CHECK(graph.last_head_sites() == f.cpu.num_sites());
          } else {
            // A clear threshold of this frame: the decisions' margins above 3x the graph's
            // measured difference from eager mode and above the tolerance (and the NMS IoU
            // margin of [detections]).
            int k = 0;
            const double thr = clear_threshold(wants[i], &gots[i], 40, &k, fp32 ? 1e-5 : 1e-3);
            PostprocessConfig post = m.post;
            post.post.score_threshold = std::isnan(thr) ? m.post.post.score_threshold : thr;
            const DecisionMargins dm = decision_margins(post, wants[i]);
            const bool is_clear = !std::isnan(thr) && dm.iou > (fp32 ? 1e-3 : 2e-2);
            HeadOutput ec = poisoned(), gc = poisoned();
            PillarStats es, gs;
            eager.detect(f.points.data(), int64_t(f.points.size()), post.post.score_threshold, ec, es);
            graph.detect(f.points.data(), int64_t(f.points.size()), post.post.score_threshold, gc, gs);
            CHECK(gs.pillars == f.pillars.stats.pillars);
            CHECK(gs.points_used == es.points_used);
            CHECK(graph.last_head_sites() == f.cpu.num_sites());
            INFO("threshold " << post.post.score_threshold
                              << (is_clear ? " (clear)" : " (no clear cut: outputs only)"));
            if (is_clear) {
              ++clear;
              check_candidates(gc, ec, tol);
              const auto want = detections_of(post, ec), got = detections_of(post, gc);
              std::string why;
              CHECK(!want.empty());
              const bool same = same_detections(got, want, fp32 ? 1e-5 : 1e-2, fp32 ? 1e-4 : 2e-2, &why);
              INFO(why);
              CHECK(same);
            }
          }
          if (i == 0) {
            // The first frame ran with the bounds; after it the capacities follow its counts.
            allocations = cuda_allocation_count();
            CHECK(graph.capacity_regrows() == 0);
            CHECK(graph.graph_captures() == 1);
            const auto caps = graph.site_capacities();
            REQUIRE(caps.size() == bounds.size());
            for (size_t c = 0; c < caps.size(); ++c) CHECK(caps[c] <= bounds[c]);
            CHECK(caps.front() < bounds.front());  // block 1's sparse conv
            // The large frame's block 1 cannot fit: it must overflow.
            const int64_t block1 = first_conv_sites(m.layers(), large.pillars);
            INFO("block 1: capacity " << caps.front() << ", the large frame's sites " << block1);
            REQUIRE(block1 > caps.front());
          }
          if (i == 1) {
            CHECK(graph.capacity_regrows() >= 1);
            CHECK(graph.graph_captures() >= 3);  // shrunk capacities, then grown ones
            regrows_after_large = graph.capacity_regrows();
            CHECK(graph.site_capacities().back() >= large.cpu.num_sites());
          }
        }
        CHECK(graph.capacity_regrows() == regrows_after_large);  // the small frame again fits
        // No capture allocates (detect() may grow its pinned host buffer of candidate records).
        if (run_path) CHECK(cuda_allocation_count() == allocations);
        // The detection check must not be vacuous: a clear frame needs random score margins
        // above 3x the graph-eager difference, and the sequence has two distinct frames, so one
        // model and precision can draw none (session 5, medium-sized draws in fp16); over the
        // whole case at least one must be compared.
        if (!run_path) {
          std::printf("capacity detections %-6s %s%s: %lld clear frames compared\n", m.name.c_str(),
                      precision_name(p), go.sites_ahead ? " sites ahead" : "", (long long)clear);
          clear_all += clear;
        }
      }
    }
  }
  CHECK(clear_all >= 1);
}

TEST_CASE("dense backbone: the same weights run densely equal a CPU dense network", "[cuda][dense]") {
  const Model& m = tiny_model();
  const NetworkLayers& L = m.layers();
  const TestFrame& f = frames_of(m)[2];
  // CPU reference: the PFN output scattered into the zero map, every layer dense (im2col /
  // col2im), bias and ReLU everywhere, the three upsampled maps joined, the 1x1 head.
  std::vector<float> pfn;
  m.net->pfn(f.pillars, pfn);
  scatterconv::DenseTensor<float> x(1, L.input_height, L.input_width, L.pfn.out_channels);
  for (int64_t q = 0; q < f.pillars.num_pillars(); ++q)
    std::copy_n(pfn.data() + q * x.channels, x.channels,
                x.at(0, f.pillars.coords[size_t(2 * q)], f.pillars.coords[size_t(2 * q + 1)]));
  std::vector<scatterconv::DenseTensor<float>> ups;
  for (size_t b = 0; b < L.blocks.size(); ++b) {
    for (const auto& l : L.blocks[b])
      x = scatterconv::dense::conv2d_im2col(x, l.weight.data(), l.bias.data(), l.out_channels, l.params, l.relu);
    const auto& u = L.upsamples[b];
    ups.push_back(scatterconv::dense::conv_transpose2d_col2im(x, u.weight.data(), u.bias.data(), u.out_channels,
                                                              u.params, u.relu));
  }
  int channels = 0;
  for (const auto& u : ups) channels += u.channels;
  scatterconv::DenseTensor<float> cat(1, ups[0].height, ups[0].width, channels);
  for (int64_t p = 0; p < cat.pixels(); ++p) {
    int off = 0;
    for (const auto& u : ups) {
      std::copy_n(u.data.data() + p * u.channels, u.channels, cat.data.data() + p * channels + off);
      off += u.channels;
    }
  }
  const auto& h = L.head;
  const auto head = scatterconv::dense::conv2d_im2col(cat, h.weight.data(), h.bias.data(), h.out_channels, h.params, false);
  HeadOutput ref;
  ref.height = head.height;
  ref.width = head.width;
  const int a = L.cls_channels, bx = L.box_channels, d = L.dir_channels;
  for (int64_t p = 0; p < head.pixels(); ++p) {
    ref.sites.push_back(int32_t(p / head.width));
    ref.sites.push_back(int32_t(p % head.width));
    const float* row = head.data.data() + p * h.out_channels;
    ref.cls.insert(ref.cls.end(), row, row + a);
    ref.box.insert(ref.box.end(), row + a, row + a + bx);
    ref.dir.insert(ref.dir.end(), row + a + bx, row + a + bx + d);
  }
  for (bool graph : {true, false}) {
    CudaNetworkOptions o;
    o.backbone = BackboneMode::dense;
    o.graph = graph;
    CudaNetwork gpu(L, m.config().pillars, o);
    HeadOutput out = poisoned();
    gpu.run(f.pillars, out);
    INFO("dense fp32, " << (graph ? "graph" : "eager"));
    check_head(out, ref, kTolFp32);
    o.precision = Precision::fp16;
    CudaNetwork gpu16(L, m.config().pillars, o);
    gpu16.run(f.pillars, out);
    check_head(out, ref, kTolFp16);
  }
}

TEST_CASE("the candidate view: every anchor that can pass the threshold, with the full outputs' values",
          "[cuda][candidates]") {
  for (const Model* m : {&tiny_model(), &medium_model()}) {
    const double thr = m->post.post.score_threshold;
    const double lt = std::log(thr / (1 - thr));
    for (Precision p : {Precision::fp32, Precision::fp16}) {
      const double tol = p == Precision::fp32 ? kTolFp32 : kTolFp16;
      CudaNetworkOptions o;
      o.precision = p;
      CudaNetwork gpu(m->layers(), m->config().pillars, o);
      for (const TestFrame& f : frames_of(*m)) {
        INFO(frame_info(*m, f) << " " << precision_name(p));
        // From points (the GPU pillarizer) and from host pillars: the same candidates.
        HeadOutput from_points = poisoned(), from_pillars = poisoned();
        PillarStats stats;
        gpu.detect(f.points.data(), int64_t(f.points.size()), thr, from_points, stats);
        CHECK(stats.pillars == f.pillars.stats.pillars);
        CHECK(stats.points_used == f.pillars.stats.points_used);
        CHECK(stats.points_out_of_range == f.pillars.stats.points_out_of_range);
        CHECK(stats.pillars_over_limit == f.pillars.stats.pillars_over_limit);
        gpu.run_candidates(f.pillars, thr, from_pillars);
        REQUIRE(from_points.sites == from_pillars.sites);
        // Against the CPU's full outputs: site by site (both in raster order).
        const int A = m->layers().cls_channels;
        size_t j = 0, kept = 0, must = 0;
        for (int64_t r = 0; r < f.cpu.num_sites(); ++r) {
          const bool here = j < from_points.sites.size() / 2 && from_points.sites[2 * j] == f.cpu.sites[size_t(2 * r)] &&
                            from_points.sites[2 * j + 1] == f.cpu.sites[size_t(2 * r + 1)];
          for (int an = 0; an < A; ++an) {
            const double ref = f.cpu.cls[size_t(r * A + an)];
            const double slack = tol * std::max(1.0, std::abs(ref));
            const float got = here ? from_points.cls[j * size_t(A) + size_t(an)] : -INFINITY;
            const bool is_cand = got != -INFINITY;
            if (ref >= lt + slack) {  // must be a candidate
              ++must;
              if (!is_cand) FAIL_CHECK("site " << r << " anchor " << an << " (cls " << ref << ") missing");
            }
            if (is_cand) {
              ++kept;
              if (ref < lt - slack) FAIL_CHECK("site " << r << " anchor " << an << " (cls " << ref << ") is no candidate");
              CHECK(std::abs(got - ref) <= slack);
              for (int k = 0; k < 7; ++k) {
                const double b = f.cpu.box[size_t((r * A + an) * 7 + k)];
                CHECK(std::abs(from_points.box[(j * A + an) * 7 + size_t(k)] - b) <= tol * std::max(1.0, std::abs(b)));
              }
              for (int k = 0; k < 2; ++k) {
                const double d = f.cpu.dir[size_t((r * A + an) * 2 + k)];
                CHECK(std::abs(from_points.dir[(j * A + an) * 2 + size_t(k)] - d) <= tol * std::max(1.0, std::abs(d)));
              }
            }
          }
          j += here;
        }
        CHECK(j == from_points.sites.size() / 2);  // every candidate site is a head site
        CHECK(int64_t(kept) == gpu.last_candidates());
        CHECK(kept >= must);
        if (f.name == "busy") CHECK(must > 0);  // the random models do score above 0.3
      }
    }
  }
}

TEST_CASE("the split head (candidates' box and dir alone) gives the whole head's values; switching recaptures",
          "[cuda][candidates]") {
  // run_candidates and detect compute the head's cls columns for every site and the box and
  // dir outputs of the candidates alone (candidate_box_dir_kernel); run with full outputs
  // computes the whole 1x1 conv. Both are GPU fp32 accumulations of the same stored inputs and
  // weights, in another order: they agree far inside the CPU tolerances.
  const double kSplit = 1e-4;
  for (const Model* m : {&tiny_model(), &medium_model()}) {
    const double thr = m->post.post.score_threshold, lt = std::log(thr / (1 - thr));
    const int A = m->layers().cls_channels;
    for (Precision p : {Precision::fp32, Precision::fp16})
      for (bool graph : {true, false}) {
        CudaNetworkOptions o;
        o.precision = p;
        o.graph = graph;
        CudaNetwork gpu(m->layers(), m->config().pillars, o);
        size_t compared = 0;
        for (const TestFrame& f : frames_of(*m)) {
          INFO(frame_info(*m, f) << " " << precision_name(p) << (graph ? " graph" : " eager"));
          HeadOutput split = poisoned(), full = poisoned(), again = poisoned();
          gpu.run_candidates(f.pillars, thr, split);
          const int64_t c0 = gpu.graph_captures();
          gpu.run(f.pillars, full);
          const int64_t c1 = gpu.graph_captures();
          gpu.run_candidates(f.pillars, thr, again);
          if (graph && f.pillars.num_pillars() > 0) {  // each switch of head drops the graph
            CHECK(c1 > c0);
            CHECK(gpu.graph_captures() > c1);
          }
          CHECK(again.sites == split.sites);  // the same head, the same kernels: the same bits
          CHECK(again.cls == split.cls);
          CHECK(again.box == split.box);
          CHECK(again.dir == split.dir);
          // Every candidate against the full outputs at its site (both in raster order).
          size_t r = 0, bad = 0, membership = 0;
          for (size_t j = 0; j < split.sites.size() / 2; ++j) {
            while (r < full.sites.size() / 2 &&
                   (full.sites[2 * r] != split.sites[2 * j] || full.sites[2 * r + 1] != split.sites[2 * j + 1]))
              ++r;
            REQUIRE(r < full.sites.size() / 2);  // a candidate site is a head site
            for (int an = 0; an < A; ++an) {
              const size_t e = j * size_t(A) + size_t(an), ef = r * size_t(A) + size_t(an);
              const double want = full.cls[ef];
              const bool near = std::abs(want - lt) <= 1e-5 * (1 + std::abs(lt));
              if (split.cls[e] == -INFINITY) {
                membership += want >= lt && !near;
                continue;
              }
              ++compared;
              const auto close = [&](double g, double w) { return std::abs(g - w) <= kSplit * (1 + std::abs(w)); };
              bad += !close(split.cls[e], want);
              for (int k = 0; k < 7; ++k) bad += !close(split.box[e * 7 + size_t(k)], full.box[ef * 7 + size_t(k)]);
              for (int k = 0; k < 2; ++k) bad += !close(split.dir[e * 2 + size_t(k)], full.dir[ef * 2 + size_t(k)]);
            }
          }
          CHECK(bad == 0);
          CHECK(membership == 0);
        }
        INFO(m->name << " " << precision_name(p) << (graph ? " graph" : " eager"));
        CHECK(compared > 0);  // the random models do score above the threshold
      }
  }
}

TEST_CASE("few and many candidates in turn: the early copy and the full download give the same records",
          "[cuda][candidates]") {
  // The network copies the first 64 candidate records to pinned memory with the frame's counts;
  // only a frame with more is downloaded after the network. Thresholds that keep very many and
  // a few, in turn, on one network: the few are exactly the many cut at the threshold, the same
  // bits (the same head GEMM: fixed capacities, speculative ones off).
  const Model& m = tiny_model();
  const TestFrame& f = frames_of(m)[2];  // busy
  const int A = m.layers().cls_channels;
  for (bool graph : {true, false})
    for (bool from_points : {true, false}) {
      INFO(frame_info(m, f) << (graph ? " graph" : " eager") << (from_points ? ", detect" : ", run_candidates"));
      CudaNetworkOptions o;
      o.graph = graph;
      o.speculative_capacities = false;
      CudaNetwork gpu(m.layers(), m.config().pillars, o);
      const auto candidates = [&](double t) {
        HeadOutput h = poisoned();
        PillarStats st;
        if (from_points)
          gpu.detect(f.points.data(), int64_t(f.points.size()), t, h, st);
        else
          gpu.run_candidates(f.pillars, t, h);
        return h;
      };
      const HeadOutput all = candidates(0.0);  // t <= 0: every anchor of every head site
      REQUIRE(gpu.last_candidates() == int64_t(all.cls.size()));
      REQUIRE(gpu.last_candidates() > 64);
      // A cut keeping k <= 40 anchors with a wide gap below them.
      std::vector<float> sorted = all.cls;
      std::sort(sorted.begin(), sorted.end(), std::greater<float>());
      int k = 0;
      for (int i = 40; i >= 1 && k == 0; --i) {
        const double hi = sorted[size_t(i - 1)], lo = sorted[size_t(i)];
        if (hi - lo > 1e-3 * (1 + std::abs(hi) + std::abs(lo))) k = i;
      }
      REQUIRE(k > 0);
      const double cut = 0.5 * (double(sorted[size_t(k - 1)]) + sorted[size_t(k)]);
      const double t = 1.0 / (1.0 + std::exp(-cut));
      HeadOutput want;
      want.height = all.height;
      want.width = all.width;
      for (size_t s = 0; s < all.sites.size() / 2; ++s) {
        bool any = false;
        for (int an = 0; an < A; ++an) any = any || all.cls[s * size_t(A) + size_t(an)] >= cut;
        if (!any) continue;
        want.sites.push_back(all.sites[2 * s]);
        want.sites.push_back(all.sites[2 * s + 1]);
        for (int an = 0; an < A; ++an) {
          const size_t e = s * size_t(A) + size_t(an);
          const bool kept = all.cls[e] >= cut;
          want.cls.push_back(kept ? all.cls[e] : -INFINITY);
          for (int j = 0; j < 7; ++j) want.box.push_back(kept ? all.box[e * 7 + size_t(j)] : 0.f);
          for (int j = 0; j < 2; ++j) want.dir.push_back(kept ? all.dir[e * 2 + size_t(j)] : 0.f);
        }
      }
      for (int round = 0; round < 2; ++round) {
        INFO("round " << round << ": " << k << " of " << all.cls.size() << " anchors above the cut");
        const HeadOutput few = candidates(t);
        CHECK(gpu.last_candidates() == k);
        CHECK(few.sites == want.sites);
        CHECK(few.cls == want.cls);
        CHECK(few.box == want.box);
        CHECK(few.dir == want.dir);
        const HeadOutput again = candidates(0.0);
        CHECK(again.sites == all.sites);
        CHECK(again.cls == all.cls);
        CHECK(again.box == all.box);
        CHECK(again.dir == all.dir);
      }
    }
}

TEST_CASE("detections after NMS are the CPU's in clear cases", "[cuda][detections]") {
  int clear_all = 0;
  for (const Model* m : {&tiny_model(), &medium_model()}) {
    for (Precision p : {Precision::fp32, Precision::fp16}) {
      CudaNetworkOptions o;
      o.precision = p;
      CudaNetwork gpu(m->layers(), m->config().pillars, o);
      int clear = 0, compared = 0;
      for (const TestFrame& f : frames_of(*m)) {
        if (f.cpu.num_sites() == 0) continue;
        int k = 0;
        PostprocessConfig post = m->post;
        const bool fp32 = p == Precision::fp32;
        const double thr = clear_threshold(f.cpu, fp32 ? nullptr : &f.ref16, fp32 ? 40 : 12, &k);
        INFO(frame_info(*m, f) << " " << precision_name(p) << ": threshold " << thr << " keeps " << k);
        if (std::isnan(thr)) continue;
        post.post.score_threshold = thr;
        const DecisionMargins dm = decision_margins(post, f.cpu);
        INFO("margins: threshold " << dm.threshold << ", order " << dm.order << ", iou " << dm.iou);
        const double iou_margin = fp32 ? 1e-3 : 2e-2;  // box errors: ~1e-6 / ~1e-3 relative
        if (dm.iou <= iou_margin) continue;  // an NMS decision too close to call at this precision
        ++clear;
        const auto want = detections_of(post, f.cpu);
        HeadOutput cand;
        PillarStats stats;
        gpu.detect(f.points.data(), int64_t(f.points.size()), thr, cand, stats);
        const auto got = detections_of(post, cand);
        std::string why;
        CHECK(!want.empty());
        const bool same =
            same_detections(got, want, p == Precision::fp32 ? 1e-5 : 1e-2, p == Precision::fp32 ? 1e-4 : 2e-2, &why);
        INFO(why);
        CHECK(same);
        ++compared;
      }
      std::printf("detections %-6s %s: %d clear frames compared\n", m->name.c_str(), precision_name(p), compared);
      clear_all += clear;
    }
  }
  // The check must not be vacuous. Whether a frame is clear is decided on the CPU's outputs
  // alone (before the GPU runs), from random weights and frames, so one model and precision
  // can draw none (tiny fp16 with seed 484693053, session 16): over the whole case at least
  // one frame must be compared, as in the capacity case.
  CHECK(clear_all >= 1);
}

TEST_CASE("bad input is refused with a message", "[cuda][bad]") {
  const Model& m = tiny_model();
  CudaNetwork gpu(m.layers(), m.config().pillars);
  HeadOutput out;
  const TestFrame& f = frames_of(m)[1];
  Pillars p = f.pillars;
  p.nx += 1;
  CHECK_THROWS_WITH(gpu.run(p, out), Catch::Contains("is not the network's"));
  p = f.pillars;
  std::swap(p.coords[0], p.coords[2]);
  std::swap(p.coords[1], p.coords[3]);
  CHECK_THROWS_WITH(gpu.run(p, out), Catch::Contains("raster order"));
  p = f.pillars;
  p.features.pop_back();
  CHECK_THROWS_WITH(gpu.run(p, out), Catch::Contains("features has"));
  p = f.pillars;
  p.coords[0] = -1;
  CHECK_THROWS_WITH(gpu.run(p, out), Catch::Contains("outside the grid"));
  // More pillars than the config's max_pillars (a Pillarizer of a larger config).
  PillarConfig big = m.config().pillars;
  big.max_pillars *= 4;
  Pillarizer pz(big);
  std::mt19937_64 rng(g_seed);
  const auto pts = scene_frame(rng, big, 30000, 0, 0);
  pz.run(pts.data(), int64_t(pts.size()), p);
  REQUIRE(p.num_pillars() > m.config().pillars.max_pillars);
  CHECK_THROWS_WITH(gpu.run(p, out), Catch::Contains("more than max_pillars"));
  PillarStats st;
  CHECK_THROWS_AS(gpu.detect(nullptr, -1, 0.3, out, st), std::invalid_argument);
  CHECK_THROWS_AS(gpu.detect(nullptr, 5, 0.3, out, st), std::invalid_argument);
  // The network still works after refusing.
  gpu.run(f.pillars, out);
  check_head(out, f.cpu, kTolFp32);
  CudaNetworkOptions o;
  o.device = 99;
  CHECK_THROWS_AS(CudaNetwork(m.layers(), m.config().pillars, o), CudaUnavailable);
  CHECK_THROWS_WITH(parse_precision("bf16"), Catch::Contains("not fp32 or fp16"));
  CHECK(parse_precision("half") == Precision::fp16);
}

#ifdef DRONE_DETECT_EXE
namespace {
// A LAS file of three 100 ms frames of the tiny model's range, and the random model's file.
void write_cli_inputs(const std::string& las_path, const std::string& model_path) {
  const auto bytes = random_model_bytes(tiny_config_json(), 1);
  std::ofstream(model_path, std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
  std::mt19937_64 rng(g_seed);
  std::vector<scatterconv::las::Point> points;
  for (int fr = 0; fr < 3; ++fr) {
    const auto pts = scene_frame(rng, tiny_model().config().pillars, 2000, 10, 100);
    for (size_t j = 0; j < pts.size(); ++j) {
      scatterconv::las::Point q;
      q.x = pts[j].x;
      q.y = pts[j].y;
      q.z = pts[j].z;
      q.intensity = uint16_t(std::lround(pts[j].intensity * 255));
      q.gps_time = 7000.01 + 0.1 * fr + 0.08 * double(j) / double(pts.size());
      q.return_number = q.number_of_returns = 1;
      points.push_back(q);
    }
  }
  scatterconv::las::WriterOptions wo;
  wo.scale = std::array<double, 3>{1e-5, 1e-5, 1e-5};
  wo.offset = std::array<double, 3>{0, 0, 0};
  scatterconv::las::Writer w(las_path, wo);
  w.write(points);
  w.close();
}
std::string slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}
}  // namespace

TEST_CASE("drone-detect --device cuda prints the CUDA detector's detections", "[cuda][cli]") {
  const std::string work = NETWORK_CUDA_WORK_DIR, las = work + "/cli.las", model = work + "/cli_model.safetensors";
  write_cli_inputs(las, model);
  const std::string base = std::string(DRONE_DETECT_EXE) + " --weights " + model + " --score-threshold 0.6 ";
  for (const char* precision : {"fp32", "fp16"}) {
    const std::string out = work + "/cuda_" + precision + ".jsonl", err = work + "/cuda_" + precision + ".err";
    REQUIRE(std::system((base + "--device cuda --precision " + precision + " --timing --output " + out + " " + las +
                         " 2> " + err).c_str()) == 0);
    INFO(slurp(err));
    CHECK(slurp(err).find(std::string("device cuda ") + precision + " on") != std::string::npos);
    // The same frames through the library's detector on the GPU.
    DetectorOptions opt;
    opt.device = Device::cuda;
    opt.cuda.precision = parse_precision(precision);
    Detector detector(model, opt);
    detector.postprocess().post.score_threshold = 0.6;
    std::vector<std::pair<int64_t, Detection>> want;
    split_las_file(las, FrameSplitter::Options{}, [&](Frame&& f) {
      for (const auto& d : detector.detect(f.points)) want.push_back({f.index, d});
    });
    std::ifstream in(out);
    std::string line;
    size_t i = 0;
    while (std::getline(in, line)) {
      REQUIRE(i < want.size());
      const auto j = nlohmann::json::parse(line);
      const auto& [frame, d] = want[i++];
      CHECK(j.at("frame").get<int64_t>() == frame);
      CHECK(j.at("layer").get<int>() == d.layer);
      CHECK(j.at("x").get<double>() == Approx(d.box.x).margin(1e-4));
      CHECK(j.at("l").get<double>() == Approx(d.box.l).margin(1e-4));
      CHECK(j.at("score").get<double>() == Approx(d.score).margin(1e-5));
    }
    CHECK(i == want.size());
    CHECK(!want.empty());
  }
}
#endif

// ---- the PyTorch parity fixture (float64 reference) -------------------------------------------
TEST_CASE("the PyTorch parity fixture through the CUDA network", "[cuda][parity]") {
  std::string dir;
  if (const char* env = std::getenv("NETWORK_PARITY_DIR")) dir = env;
#ifdef PARITY_DIR
  if (dir.empty()) dir = PARITY_DIR;
#endif
  if (dir.empty() || !std::ifstream(dir + "/model.safetensors")) {
    WARN("no parity fixture at '" << dir << "' (python3 -m ppdrone.parity_dump --tiny): this case checked nothing");
    return;
  }
  const auto model = SafetensorsFile::load(dir + "/model.safetensors");
  SafetensorsFile::Options ro;
  ro.allowed_dtypes = {"F32", "I32", "I64"};
  const auto ref = SafetensorsFile::load(dir + "/reference.safetensors", ro);
  Network net(model);
  Pillarizer pz(net.config().pillars);
  for (Precision p : {Precision::fp32, Precision::fp16}) {
    CudaNetworkOptions o;
    o.precision = p;
    CudaNetwork gpu(net.layers(), net.config().pillars, o);
    const int frames = std::stoi(ref.metadata_value("frames"));
    for (int i = 0; i < frames; ++i) {
      const std::string k = "frame" + std::to_string(i);
      const auto& xyzi = ref.floats(k + ".points");
      std::vector<DetectorPoint> pts;
      for (size_t j = 0; j + 3 < xyzi.size(); j += 4) pts.push_back({xyzi[j], xyzi[j + 1], xyzi[j + 2], xyzi[j + 3], 0.0});
      Pillars pillars;
      pz.run(pts.data(), int64_t(pts.size()), pillars);
      HeadOutput out = poisoned();
      gpu.run(pillars, out);
      HeadOutput want;
      const auto sites = ref.integers(k + ".sites");
      want.sites.assign(sites.begin(), sites.end());
      want.cls = ref.floats(k + ".cls");
      want.box = ref.floats(k + ".box");
      want.dir = ref.floats(k + ".dir");
      want.height = out.height;
      want.width = out.width;
      INFO("parity fixture " << k << " " << precision_name(p));
      const auto e = check_head(out, want, p == Precision::fp32 ? kTolFp32 : kTolFp16);
      std::printf("parity fixture %s %s: cls %.2e box %.2e dir %.2e\n", k.c_str(), precision_name(p), e[0].worst,
                  e[1].worst, e[2].worst);
    }
  }
}

// ---- without a GPU --------------------------------------------------------------------------
TEST_CASE("without a GPU the CUDA path fails with a clear message", "[nogpu]") {
  const Model& m = tiny_model();
  std::string why;
  CHECK(cuda_device_count(&why) == 0);
  CHECK(!why.empty());
  try {
    CudaNetwork gpu(m.layers(), m.config().pillars);
    FAIL("CudaNetwork was constructed without a GPU");
  } catch (const CudaUnavailable& e) {
    CHECK_THAT(e.what(), Catch::Contains("CUDA network: ") && Catch::Contains(why));
  }
#ifdef DRONE_DETECT_EXE
  const std::string work = NETWORK_CUDA_WORK_DIR, las = work + "/nogpu.las", model = work + "/nogpu_model.safetensors";
  write_cli_inputs(las, model);
  const std::string cmd = std::string(DRONE_DETECT_EXE) + " --weights " + model + " --device cuda " + las + " > " + work +
                          "/nogpu.out 2> " + work + "/nogpu.err";
  const int rc = std::system(cmd.c_str());
  CHECK(WIFEXITED(rc));
  CHECK(WEXITSTATUS(rc) == 1);
  const std::string err = slurp(work + "/nogpu.err");
  CHECK_THAT(err, Catch::Contains("drone-detect: --device cuda: CUDA network: "));
  CHECK(slurp(work + "/nogpu.out").empty());
#endif
}

int main(int argc, char** argv) {
  std::string why;
  g_have_gpu = cuda_device_count(&why) > 0;
  bool nogpu_only = false;
  for (int i = 1; i < argc; ++i) nogpu_only = nogpu_only || std::string(argv[i]) == "[nogpu]";
  if (nogpu_only && g_have_gpu) {
    std::cout << "SKIPPED: a CUDA device is present (the [nogpu] case checks the failure without one)\n";
    return 77;
  }
  if (!nogpu_only && !g_have_gpu) {
    std::cout << "SKIPPED: " << why << " (the CUDA network tests run on a GPU machine)\n";
    return 77;
  }
  const char* env = std::getenv("SCATTERCONV_TEST_SEED");
  g_seed = env ? std::strtoull(env, nullptr, 10) : std::random_device{}();
  std::cout << "CUDA network test seed: " << g_seed << "  (replay: SCATTERCONV_TEST_SEED=" << g_seed << ")\n";
  if (g_have_gpu) {
    CudaNetwork probe(tiny_model().layers(), tiny_model().config().pillars);
    std::cout << "device: " << probe.device_name() << "\n";
  }
  return Catch::Session().run(argc, argv);
}
