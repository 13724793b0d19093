// Greedy class-agnostic rotated BEV NMS (docs/weights.md; ppdrone/nms.py nms_bev).
#pragma once

#include <cstddef>
#include <vector>

#include "iou.hpp"

namespace scatterconv::drone {

/// Greedy NMS over boxes already in rank order (best first): take the next unsuppressed box,
/// suppress every later box whose rotated BEV IoU with it is strictly greater than
/// iou_threshold; stop after max_keep kept boxes. Returns the kept positions, in order.
template <class B>
inline std::vector<std::size_t> nms_bev_sorted(const std::vector<B>& boxes, double iou_threshold,
                                               std::size_t max_keep = static_cast<std::size_t>(-1)) {
  std::vector<std::size_t> keep;
  std::vector<char> suppressed(boxes.size(), 0);
  for (std::size_t i = 0; i < boxes.size() && keep.size() < max_keep; ++i) {
    if (suppressed[i]) continue;
    keep.push_back(i);
    for (std::size_t j = i + 1; j < boxes.size(); ++j)
      if (!suppressed[j] && bev_iou(boxes[i], boxes[j]) > iou_threshold) suppressed[j] = 1;
  }
  return keep;
}

}  // namespace scatterconv::drone
