// Rotated BEV and 3D IoU by exact convex-polygon clipping, in double (docs/weights.md;
// ppdrone/iou.py). Sutherland-Hodgman clipping of one rectangle by the other, shoelace area,
// relative to the first box's centre (ppdrone's reference form; its vectorised form agrees to
// 1e-12).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>

#include "types.hpp"

namespace scatterconv::drone {

namespace detail {

struct Pt {
  double x, y;
};

/// A convex polygon of at most 8 vertices (a rectangle clipped by 4 half-planes has at most 8).
struct Poly {
  std::array<Pt, 16> p;
  std::size_t n = 0;
  void push(Pt q) { p[n++] = q; }
};

template <class B>
inline Poly bev_corners(const B& b, double ox, double oy) {
  const double x = static_cast<double>(b.x) - ox, y = static_cast<double>(b.y) - oy;
  const double l = static_cast<double>(b.l), w = static_cast<double>(b.w), yaw = static_cast<double>(b.yaw);
  const double c = std::cos(yaw), s = std::sin(yaw);
  const double us[4] = {-l / 2, l / 2, l / 2, -l / 2};
  const double vs[4] = {-w / 2, -w / 2, w / 2, w / 2};
  Poly out;
  for (int i = 0; i < 4; ++i) out.push({x + c * us[i] - s * vs[i], y + s * us[i] + c * vs[i]});
  return out;
}

inline double polygon_area(const Poly& poly) {
  double s = 0;
  for (std::size_t i = 0; i < poly.n; ++i) {
    const Pt& a = poly.p[i];
    const Pt& b = poly.p[(i + 1) % poly.n];
    s += a.x * b.y - b.x * a.y;
  }
  return 0.5 * s;
}

/// Clips subject by the convex counter-clockwise polygon clip.
inline Poly sutherland_hodgman(const Poly& subject, const Poly& clip) {
  Poly out = subject;
  for (std::size_t j = 0; j < clip.n && out.n > 0; ++j) {
    const Pt a = clip.p[j], b = clip.p[(j + 1) % clip.n];
    auto side = [&](const Pt& q) { return (b.x - a.x) * (q.y - a.y) - (b.y - a.y) * (q.x - a.x); };
    const Poly src = out;
    out.n = 0;
    for (std::size_t i = 0; i < src.n; ++i) {
      const Pt cur = src.p[i], nxt = src.p[(i + 1) % src.n];
      const double sc = side(cur), sn = side(nxt);
      if (sc >= 0) out.push(cur);
      if ((sc >= 0) != (sn >= 0)) {
        const double t = sc / (sc - sn);
        out.push({cur.x + t * (nxt.x - cur.x), cur.y + t * (nxt.y - cur.y)});
      }
    }
  }
  return out;
}

}  // namespace detail

/// Area of the BEV (x-y) intersection of two rotated boxes (Box3d or Box3dF64), in double.
template <class A, class B>
inline double bev_intersection(const A& a, const B& b) {
  const double ox = static_cast<double>(a.x), oy = static_cast<double>(a.y);
  const detail::Poly pa = detail::bev_corners(a, ox, oy);
  const detail::Poly pb = detail::bev_corners(b, ox, oy);
  const detail::Poly poly = detail::sutherland_hodgman(pa, pb);
  if (poly.n < 3) return 0.0;
  return std::max(0.0, detail::polygon_area(poly));
}

/// Rotated BEV IoU in [0, 1]; 0 where the union is not positive.
template <class A, class B>
inline double bev_iou(const A& a, const B& b) {
  const double inter = bev_intersection(a, b);
  const double uni = static_cast<double>(a.l) * static_cast<double>(a.w) +
                     static_cast<double>(b.l) * static_cast<double>(b.w) - inter;
  return uni > 0 ? inter / uni : 0.0;
}

/// Rotated 3D IoU: BEV intersection area x z overlap / union volume.
template <class A, class B>
inline double iou3d(const A& a, const B& b) {
  const double inter_bev = bev_intersection(a, b);
  const double az = a.z, ah = a.h, bz = b.z, bh = b.h;
  const double top = std::min(az + ah / 2, bz + bh / 2);
  const double bottom = std::max(az - ah / 2, bz - bh / 2);
  const double inter = inter_bev * std::max(0.0, top - bottom);
  const double uni = static_cast<double>(a.l) * a.w * ah + static_cast<double>(b.l) * b.w * bh - inter;
  return uni > 0 ? inter / uni : 0.0;
}

}  // namespace scatterconv::drone
