#include "odometry/odometry.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <limits>
#include <numbers>

#include "odometry/global_init.hpp"
#include "odometry/odometry_engine.hpp"
#include "odometry/targets.hpp"

namespace waymark::odometry {

namespace detail {

double elapsed_ms(Clock::time_point since) {
  return std::chrono::duration<double, std::milli>(Clock::now() - since).count();
}

double thread_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

LocalMapConfig map_config(const OdometryConfig& c) {
  LocalMapConfig m;
  m.voxel_size = c.voxel_size_m;
  m.max_points_per_voxel = c.max_points_per_voxel;
  m.max_distance = std::max(c.max_range_m, c.wide_max_range_m);
  m.max_voxels = c.max_voxels;
  m.max_age_frames = c.map_max_age_frames;
  return m;
}

std::string percent(double ratio) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.0f%%", 100.0 * ratio);
  return buffer;
}

}  // namespace detail

using detail::Clock;
using detail::elapsed_ms;
using detail::map_config;
using detail::percent;
using detail::thread_cpu_ms;

Odometry::Odometry(const OdometryConfig& config)
    : engine_(std::make_unique<OdometryEngine>(config)) {}
Odometry::~Odometry() = default;
Odometry::Odometry(Odometry&&) noexcept = default;
Odometry& Odometry::operator=(Odometry&&) noexcept = default;

void Odometry::reset() {
  engine_ = std::make_unique<OdometryEngine>(engine_->requested());
}

FrameResult Odometry::register_scan(const PointCloud& scan, const std::optional<Pose>& prior) {
  if (!prior) return engine_->register_impl(scan, nullptr);
  PosePrior initial_only;
  initial_only.pose = *prior;
  return engine_->register_impl(scan, &initial_only);
}

FrameResult Odometry::register_scan(const PointCloud& scan, const PosePrior& prior) {
  return engine_->register_impl(scan, &prior);
}

FrameResult Odometry::register_scan_at_solve(const PointCloud& scan, const PosePrior& prior) {
  return engine_->register_impl(scan, &prior, true);
}

const OdometryConfig& Odometry::config() const {
  return engine_->config();
}

const LocalMap& Odometry::local_map() const {
  return engine_->local_map();
}

const Pose& Odometry::pose() const {
  return engine_->pose();
}

std::size_t Odometry::frames() const {
  return engine_->frames();
}

OdometryEngine::OdometryEngine(const OdometryConfig& config)
    : requested_(config),
      config_(config),
      map_(map_config(config)),
      threshold_(config.initial_threshold_m, config.min_motion_m,
                 std::max(config.max_range_m, config.wide_max_range_m)),
      keyframes_(
          {config.keyframe_distance_m, config.keyframe_angle_deg, config.keyframe_max_frames}) {}

FrameResult OdometryEngine::register_impl(const PointCloud& scan, const PosePrior* prior,
                                          bool prior_at_solve) {
  const auto start = Clock::now();
  const double cpu_start = thread_cpu_ms();
  FrameResult out;
  out.index = frame_count_++;
  out.timestamp = scan.timestamp;
  out.input_points = scan.size();
  out.pose = last_pose_;
  // The frame motion and sweep ratio the reported pose is moved by from the
  // solve fraction to the reference (the prediction until the scan is read).
  Pose report_motion = last_motion_;
  double report_ratio = config_.deskew.sweep_fraction;
  const auto finish = [&]() {
    out.pose = reported(out.pose, report_motion, report_ratio);
    out.map_points = map_.point_count();
    out.ms.total_ms = elapsed_ms(start);
    out.ms.cpu_ms = thread_cpu_ms() - cpu_start;
    return out;
  };

  if (!check_timestamp(scan, out)) return finish();
  const Pose predicted = predict(scan);
  const Pose initial = !prior           ? predicted
                       : prior_at_solve ? prior->pose
                                        : internal_from_reported(prior->pose);
  if (prior) out.flags |= kUsedPrior;

  Prepared prepared;
  const double crop = wide_ ? config_.wide_max_range_m : config_.max_range_m;
  const bool usable = prepare(scan, initial, crop, prepared, out);
  out.ms.preprocess_ms = elapsed_ms(start);
  if (!usable) {
    // Dead-reckon through the unusable scan so the next one is predicted
    // for its own time.
    out.flags |= kRejected;
    out.pose = initial;
    advance(initial, scan, false);
    return finish();
  }
  check_sensor(scan, prepared, out);
  if (!prepared.can_deskew()) report_ratio = 0.0;  // no time in the scan: nothing to move by

  Pose pose = initial;
  if (map_.empty()) {
    out.flags |= kFirstFrame;
  } else {
    const auto registration_start = Clock::now();
    std::optional<PosePrior> fused;
    if (!prior) {
      fused = motion_prior(scan, predicted);
    } else if (prior->usable()) {
      fused = *prior;
      fused->pose = initial;  // in the internal convention
      fused->hold_weak_directions = true;
    }
    const PosePrior* fused_prior = fused ? &*fused : nullptr;
    register_frame(prepared, initial, fused_prior, out);
    if (out.has(kDegenerate) && !wide_ && config_.wide_max_range_m > config_.max_range_m) {
      // The scene needs more than the crop: from now on the session uses the
      // wide one, so the map fills with the far points the next frames need.
      wide_ = true;
      map_needs_update_ = true;  // the map holds only the crop: the next frames need the far points
      register_wide(scan, initial, fused_prior, prepared, out);
    }
    if (wide_) out.flags |= kWideRange;
    pose = out.pose;
    out.ms.registration_ms = elapsed_ms(registration_start);
  }
  out.pose = pose;

  if (!out.failed()) {
    const auto map_start = Clock::now();
    // A prior-free jump found by global initialisation is not a prediction
    // error the threshold should learn from.
    // Nor is a recovered one (the prediction was the wrong start).
    if (!out.has(kFirstFrame) && !out.has(kGlobalInit) && !out.has(kRecovered)) {
      threshold_.update(initial.inverse() * pose);
    }
    if (map_wants_update(pose)) update_map(prepared, pose);
    if (out.has(kFirstFrame)) widen_first_frame_if_degenerate(scan, pose, prepared, out);
    if (config_.self_check && config_.recovery && config_.recovery_global) {
      previous_points_ = std::move(prepared.map_points);  // the map has taken its points
      previous_pose_ = pose;
    }
    out.ms.map_update_ms = elapsed_ms(map_start);
    if (prepared.can_deskew()) {
      report_motion = prepared.deskew_motion;
      report_ratio = prepared.sweep_ratio;
      if (!report_origin_set_ && !out.has(kFirstFrame)) {
        set_report_origin(report_motion, report_ratio);
      }
    }
    out.keyframe = keyframes_.offer(pose);
    failures_in_a_row_ = 0;
  } else if (config_.restart_map_after_failures > 0 &&
             ++failures_in_a_row_ >= config_.restart_map_after_failures) {
    restart_map(prepared, pose, out);
  }
  advance(pose, scan, !out.failed());
  return finish();
}

Pose OdometryEngine::predict(const PointCloud& scan) const {
  if (!have_pose_) return last_pose_;
  double ratio = 1.0;
  const double t = scan.timestamp;
  if (have_timestamp_ && std::isfinite(t) && t != 0.0 && last_interval_s_ > 0.0) {
    // Constant velocity in time, not in frames: a dropped scan or an uneven
    // rate scales the predicted motion.
    ratio = std::clamp((t - last_timestamp_) / last_interval_s_, 0.0, 10.0);
  }
  if (ratio == 1.0) return normalized(last_pose_ * last_motion_);
  return normalized(last_pose_ * scale_motion(last_motion_, ratio));
}

std::optional<PosePrior> OdometryEngine::motion_prior(const PointCloud& scan,
                                                      const Pose& predicted) const {
  const double a = config_.prediction_acceleration_sigma;
  const double alpha = config_.prediction_angular_acceleration_sigma;
  const double t = scan.timestamp;
  if (!(a > 0.0 && alpha > 0.0) || !have_timestamp_ || !std::isfinite(t) || t == 0.0 ||
      !(last_interval_s_ > 0.0)) {
    return std::nullopt;  // no measured velocity, or no time to scale the noise by
  }
  const double dt = t - last_timestamp_;
  if (!(dt > 0.0)) return std::nullopt;
  // The velocity was measured over the previous step, centred half of it
  // back: by the middle of this step it has drifted by a * (dt + dt_prev) / 2.
  const double lever_s = dt * 0.5 * (dt + last_interval_s_);
  PosePrior p;
  p.pose = predicted;
  p.translation_sigma_m = a * lever_s;
  p.rotation_sigma_rad = alpha * lever_s;
  return p;
}

void OdometryEngine::register_wide(const PointCloud& scan, const Pose& initial,
                                   const PosePrior* motion_prior, Prepared& prepared,
                                   FrameResult& out) {
  Prepared wide;
  FrameResult wide_out = out;
  wide_out.flags &= ~(kDegenerate | kNotConverged | kGlobalInit);
  if (!prepare(scan, initial, config_.wide_max_range_m, wide, wide_out)) return;
  register_frame(wide, initial, motion_prior, wide_out);
  // The map holds only the crop so far and the wide frame may find too few
  // partners: then the crop's pose stands, but the map takes the wide points
  // either way so the next frames find theirs.
  const bool better = !wide_out.failed() &&
                      (!wide_out.has(kDegenerate) || wide_out.information[0] > out.information[0]);
  if (better) out = wide_out;
  prepared.take(std::move(wide));
}

void OdometryEngine::register_frame(Prepared& prepared, const Pose& initial,
                                    const PosePrior* motion_prior, FrameResult& out) {
  const double sigma = std::max(threshold_.sigma(), config_.min_threshold_m);
  const double max_distance = 3.0 * sigma;
  const double kernel_scale = sigma / 3.0;
  out.threshold_m = max_distance;

  MapTarget map_target(map_);
  ProjectiveTarget projective;
  const PlaneTarget* target = &map_target;
  if (config_.association == Association::kProjective) {
    RangeImageConfig view = config_.range_image;
    view.min_elevation_rad = view.max_elevation_rad = 0.0f;  // the map's own extent
    projective.build(map_, initial, view, static_cast<float>(config_.max_range_m));
    target = &projective;
  }
  const auto accepted = [&](const IcpResult& r) {
    return r.valid && r.inlier_ratio >= config_.min_inlier_ratio;
  };
  IcpResult icp = align_point_to_plane(prepared.source_points, *target, initial, max_distance,
                                       kernel_scale, config_.icp, motion_prior);
  const bool suspect = !icp.valid || icp.inlier_ratio < config_.global_init_below_inlier_ratio;
  // A caller's fused prior is an outside measurement: no descriptor jump away from it.
  const bool outside_prior = motion_prior && motion_prior->hold_weak_directions;
  if ((suspect || !accepted(icp)) && config_.global_init_on_failure && !outside_prior) {
    GlobalInitConfig global;
    global.voxel_m = config_.global_init_voxel_m > 0.0 ? config_.global_init_voxel_m
                                                       : 3.0 * config_.voxel_size_m;
    const std::optional<Pose> coarse =
        global_initial_pose(prepared.map_points, map_, initial, global);
    if (coarse) {
      // A descriptor match is good to a voxel or two, and a small rotation
      // error moves far points more: refine with a wider gate than tracking.
      const double gate = std::max(max_distance, 4.0 * global.voxel_m);
      IcpResult refined = align_point_to_plane(prepared.source_points, map_target, *coarse, gate,
                                               gate / 3.0, config_.icp);
      if (accepted(refined) && (!accepted(icp) || refined.inlier_ratio > icp.inlier_ratio)) {
        icp = refined;
        out.flags |= kGlobalInit;
      }
    }
  }
  // The points were deskewed for the predicted motion; when the motion found
  // differs (the sensor sped up or turned), deskew again and refine.
  // Not on degenerate frames: the motion along the weak directions was not
  // measured, and deskewing by it would feed the prediction back into itself.
  const bool icp_from_prior = !out.has(kGlobalInit);
  if (accepted(icp) && !icp.degenerate && prepared.can_deskew() && have_pose_) {
    const Pose found = last_pose_.inverse() * icp.pose;
    const Pose change = prepared.deskew_motion.inverse() * found;
    const double sweep = std::max(prepared.sweep_ratio, 1e-3);
    const double lever = std::min(config_.max_range_m, 30.0);
    if (sweep * (translation_norm(change) + lever * rotation_angle(change)) >
        config_.redeskew_threshold_m) {
      // On the second scan the map is still the raw first scan: deskew it
      // with the same motion so both sides agree.
      if (pending_first_) {
        redeskew_first_frame(found);
        if (config_.association == Association::kProjective) {
          RangeImageConfig view = config_.range_image;
          view.min_elevation_rad = view.max_elevation_rad = 0.0f;
          projective.build(map_, icp.pose, view, static_cast<float>(config_.max_range_m));
        }
      }
      deskew(prepared, found);
      IcpResult again =
          align_point_to_plane(prepared.source_points, *target, icp.pose, max_distance,
                               kernel_scale, config_.icp, icp_from_prior ? motion_prior : nullptr);
      if (accepted(again)) {
        again.iterations += icp.iterations;
        icp = again;
      }
    }
  }
  if (config_.self_check && accepted(icp)) {
    check_and_recover(prepared, map_target, initial, max_distance, kernel_scale, icp, out);
  }
  if (prepared.can_deskew() && !prepared.deskew_motion.isApprox(Pose::Identity())) {
    out.flags |= kDeskewed;
  }
  out.iterations = icp.iterations;
  out.correspondences = icp.correspondences;
  out.inlier_ratio = icp.inlier_ratio;
  out.rmse_m = icp.rmse_m;
  out.information = icp.information;
  out.scan_information = icp.scan_information;
  if (!accepted(icp)) {
    out.flags |= kRegistrationFailed;
    out.pose = initial;
    out.error = icp.valid ? "registration failed: " + percent(icp.inlier_ratio) +
                                " of the scan found partners in the map, need " +
                                percent(config_.min_inlier_ratio)
                          : "registration failed: " + std::to_string(icp.correspondences) +
                                " correspondences within " + std::to_string(max_distance) + " m";
    return;
  }
  out.pose = icp.pose;
  if (icp.degenerate) out.flags |= kDegenerate;
  if (!icp.converged) out.flags |= kNotConverged;
}

void OdometryEngine::widen_first_frame_if_degenerate(const PointCloud& scan, const Pose& pose,
                                                     Prepared& prepared, FrameResult& out) {
  if (wide_ || !(config_.wide_max_range_m > config_.max_range_m)) return;
  std::vector<Eigen::Vector3f> points, normals;
  points.reserve(map_.point_count());
  normals.reserve(map_.point_count());
  map_.for_each_point([&](const Eigen::Vector3f& p, const Eigen::Vector3f& n) {
    points.push_back(p);
    normals.push_back(n);
  });
  const Vector6d observability = plane_observability(points, normals, pose.translation());
  if (observability[0] >= config_.icp.degeneracy_threshold) return;
  // The crop leaves a direction the next scan could not be registered in
  // (a corridor's axis, a single wall). Widening only once the second scan
  // is found degenerate would leave that scan without partners beyond the
  // crop, and its motion (the first velocity) unmeasured: start the map
  // from the wide scan instead.
  Prepared wide;
  FrameResult wide_out = out;
  if (!prepare(scan, pose, config_.wide_max_range_m, wide, wide_out)) return;
  wide_ = true;
  map_.clear();
  pending_first_.reset();
  update_map(wide, pose);
  out.valid_points = wide_out.valid_points;
  out.source_points = wide_out.source_points;
  out.flags |= kWideRange;
  prepared.take(std::move(wide));
}

void OdometryEngine::restart_map(Prepared& prepared, const Pose& pose, FrameResult& out) {
  map_.clear();
  pending_first_.reset();
  update_map(prepared, pose);
  failures_in_a_row_ = 0;
  // The velocity and the gate were not measured for the failed frames: the
  // next frame starts from the prediction without fusing it, the gate from
  // its initial width.
  last_interval_s_ = 0.0;
  threshold_.reset();
  out.flags |= kMapRestarted;
  out.error += "; the map starts again from this scan after " +
               std::to_string(config_.restart_map_after_failures) +
               " failed registrations in a row";
}

bool OdometryEngine::map_wants_update(const Pose& pose) const {
  if (map_.empty() || pending_first_ || map_needs_update_) return true;
  const double distance = config_.map_update_distance_m;
  const double angle = config_.map_update_angle_deg * std::numbers::pi / 180.0;
  if (!(distance > 0.0) && !(angle > 0.0)) return true;
  const Pose motion = last_map_update_pose_.inverse() * pose;
  return (distance > 0.0 && translation_norm(motion) >= distance) ||
         (angle > 0.0 && rotation_angle(motion) >= angle);
}

void OdometryEngine::update_map(Prepared& prepared, const Pose& pose) {
  last_map_update_pose_ = pose;
  map_needs_update_ = false;
  // Normals cost far more than a voxel lookup, so only the points the map
  // will take get one.
  const Eigen::Matrix3f rotation = pose.linear().cast<float>();
  const Eigen::Vector3f translation = pose.translation().cast<float>();
  std::vector<std::uint32_t> takers;
  std::vector<std::size_t> taker_slot;
  for (std::size_t k = 0; k < prepared.map_points.size(); ++k) {
    if (map_.has_room(rotation * prepared.map_points[k] + translation)) {
      takers.push_back(prepared.map_indices[k]);
      taker_slot.push_back(k);
    }
  }
  std::vector<Eigen::Vector3f> normals;
  if (config_.normals == NormalMethod::kRangeImage) {
    image_.build(*prepared.positions, prepared.valid, config_.range_image);
    range_image_normals(image_, *prepared.positions, takers, config_.range_normals, normals);
  } else {
    knn_normals(*prepared.positions, prepared.valid, takers, config_.knn_normals, normals);
  }

  const bool first = map_.empty();
  if (pending_first_ && have_pose_) redeskew_first_frame(last_pose_.inverse() * pose);
  ++map_stamp_;
  for (std::size_t j = 0; j < takers.size(); ++j) {
    if (normals[j].isZero()) continue;
    map_.add(rotation * prepared.map_points[taker_slot[j]] + translation, rotation * normals[j],
             map_stamp_);
  }
  map_.prune(pose.translation(), map_stamp_);

  if (first && prepared.can_deskew()) {
    PendingFirstFrame pending;
    pending.pose = pose;
    pending.sweep_ratio = prepared.sweep_ratio;
    for (std::size_t j = 0; j < takers.size(); ++j) {
      if (normals[j].isZero()) continue;
      pending.points.push_back(prepared.map_raw[taker_slot[j]]);
      pending.normals.push_back(normals[j]);
      pending.fractions.push_back(prepared.map_timing.fractions[taker_slot[j]]);
    }
    pending_first_ = std::move(pending);
  }
}

void OdometryEngine::redeskew_first_frame(const Pose& frame_motion) {
  PendingFirstFrame pending = std::move(*pending_first_);
  pending_first_.reset();
  if (frame_motion.isApprox(Pose::Identity())) return;
  // The map holds only the first scan: rebuild it from that scan deskewed
  // with the motion the second one revealed (constant velocity).
  deskew_points(pending.points, pending.fractions, scale_motion(frame_motion, pending.sweep_ratio),
                solve_fraction());
  map_.clear();
  const Eigen::Matrix3f rotation = pending.pose.linear().cast<float>();
  const Eigen::Vector3f translation = pending.pose.translation().cast<float>();
  for (std::size_t j = 0; j < pending.points.size(); ++j) {
    map_.add(rotation * pending.points[j] + translation, rotation * pending.normals[j], map_stamp_);
  }
}

void OdometryEngine::advance(const Pose& pose, const PointCloud& scan, bool measured) {
  const double t = scan.timestamp;
  const bool timed = std::isfinite(t) && t != 0.0;
  if (measured && have_pose_) {
    last_motion_ = normalized(last_pose_.inverse() * pose);
    last_interval_s_ = timed && have_timestamp_ ? t - last_timestamp_ : 0.0;
  }
  last_pose_ = pose;
  have_pose_ = true;
  if (timed) {
    last_timestamp_ = t;
    have_timestamp_ = true;
  }
}

}  // namespace waymark::odometry
