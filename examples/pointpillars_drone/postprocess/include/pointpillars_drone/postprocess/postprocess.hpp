// Post-processing of the drone detector's raw head outputs: sigmoid scores, score threshold,
// decode, ordering, greedy BEV NMS (docs/postprocess.md; ppdrone/nms.py postprocess), and the
// optional far-range score rule (off by default; not in ppdrone).
// Umbrella header: includes the anchors, the box coder, IoU and NMS.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "anchors.hpp"
#include "box_coder.hpp"
#include "iou.hpp"
#include "nms.hpp"
#include "types.hpp"

namespace scatterconv::drone {

/// The JSON config's `post` section, and the far-range score rule (not in the config).
struct PostConfig {
  double score_threshold = 0.3;
  int nms_pre_max = 1000;
  double nms_iou_threshold = 0.1;
  int max_detections = 100;
  // Far-range score rule (drone-detect --far-score-threshold R:S; off by default: R = +inf): a
  // decoded box whose centre lies more than far_range_m from the sensor origin (3D distance in
  // the detector frame, the network's z, before any altitude refinement) also needs
  // score >= far_score_threshold. Applied after decoding, before NMS (docs/postprocess.md).
  double far_range_m = std::numeric_limits<double>::infinity();
  double far_score_threshold = 0.0;
};

/// Whether the far-range rule is on (a finite far_range_m).
inline bool far_score_rule_on(const PostConfig& post) { return std::isfinite(post.far_range_m); }

/// Throws std::invalid_argument unless far_range_m is +inf (off) or finite and >= 0, and
/// far_score_threshold is in [0, 1].
inline void check_far_score_rule(const PostConfig& post) {
  if (!(post.far_range_m >= 0))  // NaN and negative values, -inf included
    throw std::invalid_argument("postprocess: far_range_m must be >= 0 or +inf (off), got " +
                                std::to_string(post.far_range_m));
  if (!(post.far_score_threshold >= 0.0 && post.far_score_threshold <= 1.0))
    throw std::invalid_argument("postprocess: far_score_threshold must be in [0, 1], got " +
                                std::to_string(post.far_score_threshold));
}

/// The far-range rule on one decoded box: true when it is kept (its centre within far_range_m
/// of the origin, or its score >= far_score_threshold).
inline bool passes_far_score_rule(const PostConfig& post, const Box3dF64& b, double score) {
  if (!far_score_rule_on(post)) return true;
  const double r = std::sqrt(b.x * b.x + b.y * b.y + b.z * b.z);
  return !(r > post.far_range_m) || score >= post.far_score_threshold;
}

/// Everything post-processing needs (the `pillars`/`anchors`, `box_coder` and `post` sections).
struct PostprocessConfig {
  AnchorConfig anchors;
  BoxCoderConfig box_coder;
  PostConfig post;
};

/// Raw head outputs of one frame at its M active head sites, row-major float32:
///   sites (M, 2) int32 (y, x), strictly increasing raster order (y * W + x);
///   cls (M, A) logits; box (M, 7A): box[a * 7 + k]; dir (M, 2A): dir[a * 2 + d]
/// (channel order of docs/weights.md). Pointers are not owned.
struct HeadOutputs {
  const std::int32_t* sites = nullptr;
  std::size_t num_sites = 0;
  const float* cls = nullptr;
  const float* box = nullptr;
  const float* dir = nullptr;
};

/// A candidate before NMS (exposed for tests and tooling).
struct Candidate {
  double score;
  std::int64_t n;  // flat anchor index (y * W + x) * A + a
  std::size_t site;
  int anchor;
};

/// 1 / (1 + exp(-x)) in double.
inline double sigmoid(double x) { return 1.0 / (1.0 + std::exp(-x)); }

/// Rank order: descending score, ties by ascending flat anchor index.
inline bool candidate_before(const Candidate& p, const Candidate& q) {
  if (p.score != q.score) return p.score > q.score;
  return p.n < q.n;
}

/// Scores >= threshold, sorted by rank, at most nms_pre_max (steps 1-3 without decoding).
inline std::vector<Candidate> select_candidates(const PostprocessConfig& cfg, const HeadOutputs& out) {
  const AnchorConfig& ac = cfg.anchors;
  ac.validate();
  const int a_n = ac.anchors_per_cell();
  const std::int64_t hh = ac.head_h, ww = ac.head_w;
  if (out.num_sites > 0 && (!out.sites || !out.cls || !out.box || !out.dir))
    throw std::invalid_argument("postprocess: null head output pointer");
  std::vector<Candidate> cands;
  // sigmoid is increasing, so a logit below logit(threshold) can never pass: skip its exp.
  // The margin keeps the exact double comparison below the only judge near the boundary.
  const double t = cfg.post.score_threshold;
  const double logit_floor = (t > 0.0 && t < 1.0) ? std::log(t / (1.0 - t)) - 1e-6 * (1.0 + std::abs(std::log(t / (1.0 - t))))
                                                  : -std::numeric_limits<double>::infinity();
  std::int64_t prev = -1;
  for (std::size_t m = 0; m < out.num_sites; ++m) {
    const std::int64_t y = out.sites[2 * m], x = out.sites[2 * m + 1];
    if (y < 0 || y >= hh || x < 0 || x >= ww)
      throw std::invalid_argument("postprocess: site " + std::to_string(m) + " (" + std::to_string(y) + ", " +
                                  std::to_string(x) + ") outside the head grid");
    const std::int64_t cell = y * ww + x;
    if (cell <= prev)
      throw std::invalid_argument("postprocess: sites not in strictly increasing raster order at site " +
                                  std::to_string(m));
    prev = cell;
    const float* cls = out.cls + m * static_cast<std::size_t>(a_n);
    for (int a = 0; a < a_n; ++a) {
      if (!(static_cast<double>(cls[a]) >= logit_floor)) continue;  // NaN: skipped, as the exact test would
      const double s = sigmoid(static_cast<double>(cls[a]));
      if (s >= cfg.post.score_threshold) cands.push_back({s, cell * a_n + a, m, a});
    }
  }
  // Unique keys (n is unique), so this equals ppdrone's stable sort by descending score.
  const std::size_t pre =
      cfg.post.nms_pre_max < 0 ? cands.size() : std::min(cands.size(), static_cast<std::size_t>(cfg.post.nms_pre_max));
  std::partial_sort(cands.begin(), cands.begin() + static_cast<std::ptrdiff_t>(pre), cands.end(), candidate_before);
  cands.resize(pre);
  return cands;
}

/// The decoded box (with the direction rule) of candidate c, in double.
inline Box3dF64 decode_candidate(const PostprocessConfig& cfg, const HeadOutputs& out, const Candidate& c) {
  const int a_n = cfg.anchors.anchors_per_cell();
  const int y = out.sites[2 * c.site], x = out.sites[2 * c.site + 1];
  const Box3dF64 anc = anchor_at_f64(cfg.anchors, y, x, c.anchor);
  const float* t = out.box + (c.site * a_n + c.anchor) * 7;
  const float* d = out.dir + (c.site * a_n + c.anchor) * static_cast<std::size_t>(cfg.box_coder.num_dir_bins);
  return decode_with_direction(t, d, anc, cfg.box_coder);
}

/// Detections of one frame, in rank order (docs/postprocess.md).
inline std::vector<Detection> postprocess(const PostprocessConfig& cfg, const HeadOutputs& out) {
  check_far_score_rule(cfg.post);
  std::vector<Candidate> cands = select_candidates(cfg, out);
  std::vector<Box3dF64> boxes;
  boxes.reserve(cands.size());
  std::size_t kept = 0;  // the far-range rule drops candidates here, keeping rank order
  for (const Candidate& c : cands) {
    const Box3dF64 b = decode_candidate(cfg, out, c);
    if (!passes_far_score_rule(cfg.post, b, c.score)) continue;
    boxes.push_back(b);
    cands[kept++] = c;
  }
  cands.resize(kept);
  const std::size_t max_keep =
      cfg.post.max_detections < 0 ? boxes.size() : static_cast<std::size_t>(cfg.post.max_detections);
  const std::vector<std::size_t> keep = nms_bev_sorted(boxes, cfg.post.nms_iou_threshold, max_keep);
  std::vector<Detection> dets;
  dets.reserve(keep.size());
  for (std::size_t k : keep) {
    const Candidate& c = cands[k];
    Detection d;
    d.box = to_float(boxes[k]);
    d.score = static_cast<float>(c.score);
    d.layer = anchor_layer(cfg.anchors, c.anchor);
    d.anchor = c.anchor;
    d.anchor_index = c.n;
    dets.push_back(d);
  }
  return dets;
}

/// Convenience overload on vectors (sizes checked against the config).
inline std::vector<Detection> postprocess(const PostprocessConfig& cfg, const std::vector<std::int32_t>& sites,
                                          const std::vector<float>& cls, const std::vector<float>& box,
                                          const std::vector<float>& dir) {
  const std::size_t a_n = static_cast<std::size_t>(cfg.anchors.anchors_per_cell());
  const std::size_t m = sites.size() / 2;
  if (sites.size() != 2 * m || cls.size() != m * a_n || box.size() != m * a_n * 7 ||
      dir.size() != m * a_n * static_cast<std::size_t>(cfg.box_coder.num_dir_bins))
    throw std::invalid_argument("postprocess: head output sizes do not match M = " + std::to_string(m) +
                                " sites and A = " + std::to_string(a_n) + " anchors");
  return postprocess(cfg, HeadOutputs{sites.data(), m, cls.data(), box.data(), dir.data()});
}

}  // namespace scatterconv::drone
