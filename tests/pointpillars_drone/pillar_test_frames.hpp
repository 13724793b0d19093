// Random frames for the pillarizer tests: points in clumps (so pillars overflow their limits)
// over an area a little larger than the range, with a NaN point, from a given generator.
#pragma once

#include <cmath>
#include <random>
#include <vector>

#include "pointpillars_drone/pillars/pillarizer.hpp"

namespace scatterconv::drone::testing {

inline std::vector<DetectorPoint> clumped_frame(std::mt19937_64& rng, const PillarConfig& c, int n) {
  std::uniform_real_distribution<double> ux(c.range[0] - 2, c.range[3] + 2), uy(c.range[1] - 2, c.range[4] + 2),
      uz(c.range[2] - 1, c.range[5] + 1), u01(0, 1);
  std::normal_distribution<double> g(0, 0.05);
  std::vector<DetectorPoint> pts;
  while (int(pts.size()) < n) {
    const double cx = ux(rng), cy = uy(rng), cz = uz(rng);
    const int clump = 1 + int(u01(rng) * 150);
    for (int k = 0; k < clump && int(pts.size()) < n; ++k)
      pts.push_back({float(cx + g(rng)), float(cy + g(rng)), float(cz + g(rng)), float(u01(rng) * 255), 0.0});
  }
  if (n > 3) pts[size_t(n / 2)].x = NAN;  // not finite: out of range
  return pts;
}

}  // namespace scatterconv::drone::testing
