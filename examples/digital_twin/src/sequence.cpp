// Frame-by-frame simulation of a scenario.
#include <algorithm>
#include <cmath>

#include "digital_twin/background.hpp"
#include "digital_twin/errors.hpp"
#include "digital_twin/procedural_scenes.hpp"
#include "digital_twin/sequence.hpp"
#include "pointpillars_drone/frames/las_frames.hpp"

namespace digital_twin {

namespace {
std::string mesh_key(const TargetSpec& t) { return t.mesh + "@" + std::to_string(t.mesh_scale); }
constexpr std::uint64_t kDroneSurface = 1ull << 32;  // noise stream of drone returns (+ track id)
}  // namespace

SequenceSimulator::SequenceSimulator(const Scenario& sc, const std::string& mesh_dir) : scenario_(sc) {
  pattern_ = std::make_unique<ScanPattern>(sc.sensor);
  for (const auto& t : sc.targets) {
    const std::string key = mesh_key(t);
    if (models_.count(key)) continue;  // one BVH per mesh
    DroneMeshSpec spec = t.mesh == "iris" ? DroneMeshSpec::iris(mesh_dir) : DroneMeshSpec::single(t.mesh, t.mesh_scale);
    spec.scale = t.mesh_scale;
    models_[key] = std::make_unique<DroneModel>(spec);
  }
  if (sc.scene.kind == "las") {
    scatterconv::drone::FrameSplitter::Options opt;
    opt.window_s = sc.sensor.frame_s;
    // Frames are placed by their window index; windows without points stay empty.
    opt.emit_empty = false;
    const std::int64_t want = sc.frames();
    try {
      scatterconv::drone::split_las_file(sc.scene.las_file, opt, [&](scatterconv::drone::Frame&& fr) {
        if (fr.index < 0 || fr.index >= want) return;
        if (std::int64_t(las_frames_.size()) <= fr.index) las_frames_.resize(std::size_t(fr.index + 1));
        std::vector<FramePoint> pts;
        pts.reserve(fr.points.size());
        for (const auto& p : fr.points) {
          FramePoint q;
          q.x = p.x; q.y = p.y; q.z = p.z;
          q.time = float(p.time - fr.start_time);
          q.intensity = std::uint8_t(std::min(255.f, std::max(0.f, p.intensity)));
          q.ray = -1;
          pts.push_back(q);
        }
        las_frames_[std::size_t(fr.index)] = std::move(pts);
      });
    } catch (const TwinError&) {
      throw;
    } catch (const std::exception& e) {
      throw TwinError("scenario " + sc.file + ": LAS background: " + e.what());
    }
    if (las_frames_.empty()) throw TwinError("scenario " + sc.file + ": LAS background " + sc.scene.las_file + " has no frame");
  } else {
    const ProceduralScene ps = make_scene(sc.scene.kind, sc.scene.seed, sc.scene.height);
    if (!ps.meshes.empty()) scene_ = std::make_unique<EmbreeScene>(ps.meshes, ps.surfaces);
  }
}

SequenceSimulator::~SequenceSimulator() = default;

SimFrame SequenceSimulator::frame(std::int64_t f) const {
  const Scenario& sc = scenario_;
  const SensorSpec& spec = sc.sensor;
  SimFrame out;
  out.index = f;
  out.start_time = sc.gps_start + double(f) * spec.frame_s;
  const double tmid = (double(f) + 0.5) * spec.frame_s;
  const double sensor_yaw = sc.monitor.heading(tmid);
  out.sensor.t = sc.monitor.position(tmid);
  out.sensor.R = sc.monitor.attitude(tmid);
  const Mat3 Rt = out.sensor.R.transposed();
  const Vec3 v_monitor = sc.monitor.velocity_at(tmid);
  const RayFrame& rays = pattern_->cached_frame(f);
  ReturnModel model{&spec, sc.seed};
  // Earth-frame flights: the monitor moves and turns during the frame (a rolling drone turns by
  // a degree in 50 ms), so every ray leaves from the sensor's pose at its own time, in the world
  // (background) and in this frame's mid-time sensor frame (drones); points are georeferenced
  // with the same pose. Sensor output keeps one pose per frame.
  const bool earth = sc.output == OutputFrame::earth;
  const double t0 = double(f) * spec.frame_s;
  std::vector<Pose> ray_world, ray_motion;
  double reach = 0, turn = 0;
  if (earth) {
    ray_world.resize(rays.size());
    ray_motion.resize(rays.size());
    for (std::size_t i = 0; i < rays.size(); ++i) {
      ray_world[i] = sc.monitor.pose(t0 + double(rays.time[i]));
      ray_motion[i].t = Rt * (ray_world[i].t - out.sensor.t);
      ray_motion[i].R = Rt * ray_world[i].R;
      const Mat3& m = ray_motion[i].R;
      reach = std::max(reach, ray_motion[i].t.norm());
      turn = std::max(turn, std::acos(std::max(-1.0, std::min(1.0, (m.m[0][0] + m.m[1][1] + m.m[2][2] - 1) / 2))));
    }
  }

  std::vector<DroneReturn> returns;
  std::vector<const DroneModel*> models;
  std::vector<DroneInFrame> poses;
  std::vector<std::int32_t> scratch;
  const double half_h = deg2rad(spec.fov_h_deg) / 2, half_v = deg2rad(spec.fov_v_deg) / 2;
  for (const auto& t : sc.targets) {
    const DroneModel& m = *models_.at(mesh_key(t));
    DroneInFrame pose;
    const double yaw = t.path.heading(tmid);
    pose.centre = out.sensor.to_body(t.path.position(tmid));
    pose.velocity = earth ? Rt * t.path.velocity_at(tmid) : Rt * (t.path.velocity_at(tmid) - v_monitor);
    pose.attitude = Rt * Mat3::rot_z(yaw);
    pose.track_id = t.track_id;
    if (earth) {
      pose.ray_motion = &ray_motion;
      pose.ray_motion_reach = reach;
      pose.ray_motion_turn = turn;
    }
    trace_drone(m, rays, spec.frame_s, pose, model, f, kDroneSurface + std::uint64_t(t.track_id), returns, &scratch);
    models.push_back(&m);
    poses.push_back(pose);
    // A label for every target that is in the field of view (its centre, with the drone's
    // radius as margin) and within the maximum range, returns or not.
    const Vec3& c = pose.centre;
    const double D = c.norm();
    if (D > spec.max_range_m || D < 1e-6) continue;
    const double margin = std::asin(std::min(1.0, m.radius() / D));
    const double az = std::atan2(c.y, c.x), el = std::asin(c.z / D);
    const double a = std::max(0.0, std::abs(az) - margin) / half_h, e = std::max(0.0, std::abs(el) - margin) / half_v;
    if (c.x <= 0 || a * a + e * e > 1) continue;
    LabelBox b;
    b.x = c.x; b.y = c.y; b.z = c.z;
    b.l = sc.label_l; b.w = sc.label_w; b.h = sc.label_h;
    b.yaw = wrap_angle(yaw - sensor_yaw);  // sensor output: the monitor does not tilt
    b.track_id = t.track_id;
    b.tight = m.tight();
    out.boxes.push_back(b);
  }

  ComposedFrame cf;
  if (sc.scene.kind == "las") {
    std::vector<FramePoint> bg = f < std::int64_t(las_frames_.size()) ? las_frames_[std::size_t(f)] : std::vector<FramePoint>{};
    out.occluded_background = occlude_recorded_points(bg, models, poses);
    cf = compose_frame(rays, nullptr, returns);
    cf.points.insert(cf.points.end(), bg.begin(), bg.end());
    std::stable_sort(cf.points.begin(), cf.points.end(), [](const FramePoint& x, const FramePoint& y) { return x.time < y.time; });
  } else if (scene_) {
    BackgroundFrame bgf;
    trace_background(*scene_, rays, out.sensor, model, f, bgf, earth ? &ray_world : nullptr);
    cf = compose_frame(rays, &bgf, returns);
    out.occluded_background = cf.occluded_background;
  } else {
    cf = compose_frame(rays, nullptr, returns);
  }
  out.occluded_drone = cf.occluded_drone;
  for (auto& b : out.boxes) {
    const auto it = cf.drone_points.find(b.track_id);
    b.points = it == cf.drone_points.end() ? 0 : it->second;
  }
  out.points = std::move(cf.points);
  if (sc.output == OutputFrame::earth) {
    out.sensor_points = out.points;
    // Earth-frame flight: points in the world frame, each by the pose of its own time (that it
    // was traced from); boxes by the pose at the frame's mid-time.
    for (auto& p : out.points) {
      const Vec3 w = sc.monitor.pose(t0 + double(p.time)).to_world(Vec3(p.x, p.y, p.z));
      p.x = float(w.x); p.y = float(w.y); p.z = float(w.z);
    }
    for (auto& b : out.boxes) {
      const Vec3 w = out.sensor.to_world(Vec3(b.x, b.y, b.z));
      b.x = w.x; b.y = w.y; b.z = w.z;
      for (const auto& t : sc.targets)
        if (t.track_id == b.track_id) b.yaw = wrap_angle(t.path.heading(tmid));
    }
  }
  return out;
}

}  // namespace digital_twin
