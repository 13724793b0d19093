// A LAS file cut into frames: the reader streams its points (bounded memory) into a
// FrameSplitter. The file's point format must carry GPS time.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "pointpillars_drone/frames/frame_splitter.hpp"
#include "pointpillars_drone/las/reader.hpp"

namespace scatterconv::drone {

// Calls on_frame(Frame&&) for each frame of the file, in time order of the stream; returns the
// splitter's counts (points, frames, backward steps, late points). Throws las::Error for a bad
// file, and when its point format has no GPS time.
template <class OnFrame>
FrameSplitterStats split_las_file(const std::string& path, const FrameSplitter::Options& options,
                                  OnFrame&& on_frame) {
  las::Reader reader(path);
  if (!(las::point_format_info(reader.header().point_format)->fields & las::kHasGpsTime))
    throw las::Error(path, 104,
                     "point format " + std::to_string(reader.header().point_format) +
                         " at byte 104 has no GPS time, which cutting frames needs (formats 1, 3, 4..10 have it)");
  FrameSplitter splitter(options);
  reader.for_each([&](const las::Point& p) {
    splitter.push(p.x, p.y, p.z, double(p.intensity), p.gps_time, on_frame);
  });
  splitter.finish(on_frame);
  return splitter.stats();
}

// The points of each frame of the file that has any (arrival order), with the default frame
// options: what the detector benchmarks run. Throws as split_las_file does.
inline std::vector<std::vector<DetectorPoint>> las_frames_with_points(const std::string& path) {
  std::vector<std::vector<DetectorPoint>> frames;
  split_las_file(path, FrameSplitter::Options{}, [&](Frame&& f) {
    if (!f.points.empty()) frames.push_back(std::move(f.points));
  });
  return frames;
}

}  // namespace scatterconv::drone
