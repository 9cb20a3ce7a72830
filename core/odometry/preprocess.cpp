// The odometry's preprocessing: timestamps, validation and the range crop,
// the two voxel samples (and the session grid fitted to the first scan),
// the sweep timing and deskew, the sensor check.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "odometry/odometry_engine.hpp"

namespace waymark::odometry {

using detail::map_config;

bool OdometryEngine::check_timestamp(const PointCloud& scan, FrameResult& out) {
  const double t = scan.timestamp;
  if (!std::isfinite(t)) {
    out.flags |= kBadTimestamp;  // registered without time
    return true;
  }
  if (t != 0.0 && have_timestamp_ && t <= last_timestamp_) {
    out.flags |= kBadTimestamp | kRejected;
    char buffer[160];
    std::snprintf(buffer, sizeof buffer,
                  "timestamp %.6f does not advance past the previous scan's %.6f; scan skipped", t,
                  last_timestamp_);
    out.error = buffer;
    return false;
  }
  return true;
}

double OdometryEngine::sweep_ratio(const PointCloud& scan, const Prepared& prepared) const {
  const double t = scan.timestamp;
  const double interval =
      have_timestamp_ && std::isfinite(t) && t != 0.0 ? t - last_timestamp_ : last_interval_s_;
  if (prepared.map_timing.duration_s > 0.0 && interval > 0.0) {
    return std::clamp(prepared.map_timing.duration_s / interval, 0.0, 2.0);
  }
  return config_.deskew.sweep_fraction;
}

void OdometryEngine::deskew(Prepared& prepared, const Pose& frame_motion) const {
  prepared.map_points = prepared.map_raw;
  prepared.source_points = prepared.source_raw;
  prepared.deskew_motion = frame_motion;
  if (!prepared.can_deskew() || frame_motion.isApprox(Pose::Identity())) return;
  const Pose sweep_motion = scale_motion(frame_motion, prepared.sweep_ratio);
  deskew_points(prepared.map_points, prepared.map_timing.fractions, sweep_motion, solve_fraction());
  deskew_points(prepared.source_points, prepared.source_timing.fractions, sweep_motion,
                solve_fraction());
}

bool OdometryEngine::prepare(const PointCloud& scan, const Pose& initial, double max_range_m,
                             Prepared& prepared, FrameResult& out) {
  if (scan.empty()) {
    out.error = "scan is empty";
    return false;
  }
  prepared.scan = &scan;
  if (scan.origin.isZero()) {
    prepared.positions = &scan.xyz;
  } else {
    prepared.shifted.reserve(scan.size());
    const Eigen::Vector3f origin = scan.origin.cast<float>();
    for (const Eigen::Vector3f& p : scan.xyz) prepared.shifted.push_back(p + origin);
    prepared.positions = &prepared.shifted;
  }
  const std::vector<Eigen::Vector3f>& positions = *prepared.positions;
  const auto min_sq = static_cast<float>(config_.min_range_m * config_.min_range_m);
  const auto max_sq = static_cast<float>(max_range_m * max_range_m);
  prepared.valid.reserve(positions.size());
  for (std::size_t i = 0; i < positions.size(); ++i) {
    const Eigen::Vector3f& p = positions[i];
    if (!p.allFinite()) {
      ++prepared.invalid;
      continue;
    }
    const float r2 = p.squaredNorm();
    if (r2 >= min_sq && r2 <= max_sq) prepared.valid.push_back(static_cast<std::uint32_t>(i));
  }
  out.valid_points = prepared.valid.size();
  if (prepared.invalid) out.flags |= kInvalidPoints;
  if (prepared.invalid == positions.size()) {
    out.error = "scan has no finite points (" + std::to_string(prepared.invalid) + " NaN/Inf)";
    return false;
  }
  if (prepared.valid.size() < config_.min_points) {
    out.error = "scan has " + std::to_string(prepared.valid.size()) +
                " valid points within the range crop, need at least " +
                std::to_string(config_.min_points);
    return false;
  }

  sample(prepared);
  if (!grid_fixed_) {
    fit_grid_to_scan(prepared);
    grid_fixed_ = true;
  }
  auto gather = [&](const std::vector<std::uint32_t>& indices) {
    std::vector<Eigen::Vector3f> points;
    points.reserve(indices.size());
    for (const std::uint32_t i : indices) points.push_back(positions[i]);
    return points;
  };
  prepared.map_raw = gather(prepared.map_indices);
  prepared.source_raw = gather(prepared.source_indices);
  out.source_points = prepared.source_raw.size();

  // Deskew by the predicted motion for now; registration redoes it with the
  // motion it finds when the two differ.
  prepared.map_timing = sweep_timing(scan, prepared.map_indices, config_.deskew);
  if (prepared.can_deskew()) {
    prepared.source_timing = sweep_timing(scan, prepared.source_indices, config_.deskew);
    prepared.sweep_ratio = sweep_ratio(scan, prepared);
  }
  deskew(prepared, have_pose_ ? Pose(last_pose_.inverse() * initial) : Pose::Identity());

  // The sensor's vertical field of view, from every finite point (a sample):
  // the range crop would make it follow the scene (a depth camera seeing
  // only the floor within 3.5 m) and flag a sensor change that is not one.
  float min_elevation = std::numeric_limits<float>::max();
  float max_elevation = std::numeric_limits<float>::lowest();
  const std::size_t stride = std::max<std::size_t>(1, positions.size() / 8192);
  for (std::size_t i = 0; i < positions.size(); i += stride) {
    const Eigen::Vector3f& p = positions[i];
    if (!p.allFinite() || p.isZero()) continue;
    const float e = fast_atan2(p.z(), std::sqrt(p.x() * p.x() + p.y() * p.y()));
    min_elevation = std::min(min_elevation, e);
    max_elevation = std::max(max_elevation, e);
  }
  prepared.fov_rad = max_elevation - min_elevation;
  return true;
}

void OdometryEngine::sample(Prepared& prepared) {
  const std::vector<Eigen::Vector3f>& positions = *prepared.positions;
  const double voxel = config_.voxel_size_m;
  prepared.map_indices =
      voxel_downsample(positions, prepared.valid,
                       static_cast<float>(voxel * config_.map_sample_factor), scratch_table_);
  prepared.source_indices =
      voxel_downsample(positions, prepared.map_indices,
                       static_cast<float>(voxel * config_.source_sample_factor), scratch_table_);
}

void OdometryEngine::fit_grid_to_scan(Prepared& prepared) {
  // Never more than 1 in 8 of the scan's points: a near-empty first scan
  // must not put the whole session on the finest grid.
  const std::size_t wanted = std::min(config_.min_source_points, prepared.valid.size() / 8);
  if (wanted == 0 || prepared.source_indices.size() >= wanted) return;
  // Steps of 0.9: the grid lands within ~10% of the coarsest one that
  // keeps enough points; a few downsamplings of one scan, once a session.
  constexpr double kStep = 0.9;
  const double finest_voxel = 0.25 * config_.voxel_size_m;
  while (prepared.source_indices.size() < wanted) {
    if (config_.source_sample_factor > config_.map_sample_factor) {
      config_.source_sample_factor =
          std::max(config_.map_sample_factor, kStep * config_.source_sample_factor);
    } else if (config_.voxel_size_m > finest_voxel) {
      config_.voxel_size_m = std::max(finest_voxel, kStep * config_.voxel_size_m);
    } else {
      break;  // a small scene: the finest grid is as far as this goes
    }
    sample(prepared);
  }
  map_ = LocalMap(map_config(config_));  // still empty: the first scan has not gone in
}

void OdometryEngine::check_sensor(const PointCloud& scan, const Prepared& prepared,
                                  FrameResult& out) {
  if (!have_session_sensor_) {
    session_fields_ = scan.fields;
    session_fov_rad_ = prepared.fov_rad;
    have_session_sensor_ = true;
    return;
  }
  const float fov_change = std::abs(prepared.fov_rad - session_fov_rad_);
  if (scan.fields != session_fields_ || fov_change > 0.3f * std::max(session_fov_rad_, 1e-3f)) {
    out.flags |= kSensorChanged;
  }
}

}  // namespace waymark::odometry
