// Self-assessment of every registration and recovery from other starts
// (issue 14; the scores and the verdict are frame_check.hpp's).
#include <algorithm>
#include <cmath>
#include <exception>
#include <optional>
#include <string>

#include "odometry/global_init.hpp"
#include "odometry/odometry_engine.hpp"
#include "registration/register.hpp"

namespace waymark::odometry {

using detail::Clock;
using detail::elapsed_ms;
using detail::percent;
using detail::thread_cpu_ms;

FitScore OdometryEngine::score(const Prepared& prepared, const PlaneTarget& target,
                               const Pose& pose) const {
  // A point on a surface the map holds has a map point within about a voxel
  // (the map samples it at voxel * map_sample_factor): the gate. The tight
  // bound is three sigmas of the session's residual noise (its accepted
  // frames' median, or this fit's own before there are any).
  const double noise = fit_history_.size() ? fit_history_.residual_sigma_m() : 0.0;
  return score_fit(prepared.source_points, target, pose, config_.voxel_size_m, noise,
                   config_.icp.prior_min_residual_sigma_m);
}

void OdometryEngine::check_and_recover(Prepared& prepared, const PlaneTarget& target,
                                       const Pose& initial, double max_distance,
                                       double kernel_scale, IcpResult& icp, FrameResult& out) {
  FitCheckConfig check;
  check.min_history = config_.check_min_history;
  check.min_share_ratio = config_.check_min_share_ratio;
  check.max_sigma_ratio = config_.check_max_sigma_ratio;
  FitScore best = score(prepared, target, icp.pose);
  const FitVerdict first = judge_fit(best, fit_history_, check);
  const bool far_step =
      threshold_.samples() > 0 &&
      threshold_.displacement(initial.inverse() * icp.pose) >
          config_.check_step_sigmas * std::max(threshold_.sigma(), config_.min_threshold_m);
  const auto report = [&](const FitScore& s) {
    out.fit_share = s.tight_share;
    out.fit_sigma_m = s.residual_sigma_m;
    out.session_fit_share = fit_history_.tight_share();
    out.session_fit_sigma_m = fit_history_.residual_sigma_m();
  };
  if ((first == FitVerdict::kGood && !far_step) || !config_.recovery) {
    report(best);
    if (first == FitVerdict::kPoorOverlap)
      out.flags |= kSlid;
    else
      fit_history_.add(best);
    return;
  }
  const auto recovery_start = Clock::now();
  const double cpu_start = thread_cpu_ms();
  const IcpResult first_icp = icp;
  const auto accepted = [&](const IcpResult& r) {
    return r.valid && r.inlier_ratio >= config_.min_inlier_ratio;
  };
  const auto try_start = [&](const Pose& start, double gate) {
    ++out.recovery_starts;
    IcpResult r =
        align_point_to_plane(prepared.source_points, target, start, gate,
                             gate == max_distance ? kernel_scale : gate / 3.0, config_.icp);
    if (!accepted(r)) return;
    const FitScore s = score(prepared, target, r.pose);
    // The first registration (or the best start so far) stands unless this
    // one fits clearly better than the scores' own noise.
    if (fits_clearly_better(s, best)) {
      best = s;
      icp = r;
    }
  };
  // Local starts: no motion, half and twice the predicted step (a stop, a
  // slow-down, a dropped frame), each refined with the tracking gate.
  if (have_pose_) {
    try_start(last_pose_, max_distance);
    try_start(normalized(last_pose_ * scale_motion(last_motion_, 0.5)), max_distance);
    try_start(normalized(last_pose_ * last_motion_ * last_motion_), max_distance);
  }
  // Global starts, when no local one fits: the scan registered against the
  // previous accepted frame without a guess (link3d, then bev, then fpfh),
  // and FPFH + RANSAC against the local map. A descriptor match is good to
  // a voxel or two: refined with a wider gate than tracking.
  // Residuals noisier than the session's alone only ask for the local
  // starts: in a changing scene (a drive into a square, past parked cars)
  // the spread of the residuals varies far more than the share of points on
  // a surface, which alone decides a slide.
  if (judge_fit(best, fit_history_, check) == FitVerdict::kPoorOverlap && config_.recovery_global) {
    const double gate = std::max(max_distance, 2.0 * config_.voxel_size_m);
    if (!previous_points_.empty() && !prepared.map_points.empty()) {
      // Both frames' map samples (sensor frames, deskewed): `auto` tries
      // link3d, bev, then fpfh, and keeps the first pose its check accepts.
      PointCloud source, previous;
      source.xyz = prepared.map_points;
      previous.xyz = previous_points_;
      registration::RegisterOptions options;
      options.method = registration::Method::kAuto;
      try {
        const registration::RegisterResult r =
            registration::register_clouds(source, previous, options);
        if (r.converged) {
          Pose relative = Pose::Identity();
          relative.matrix() = r.transform;
          try_start(normalized(previous_pose_ * relative), gate);
        }
      } catch (const std::exception&) {
        // Unusable for global registration (too few points): the other starts stand.
      }
    }
    if (judge_fit(best, fit_history_, check) == FitVerdict::kPoorOverlap) {
      GlobalInitConfig global;
      global.voxel_m = config_.global_init_voxel_m > 0.0 ? config_.global_init_voxel_m
                                                         : 3.0 * config_.voxel_size_m;
      if (const std::optional<Pose> coarse =
              global_initial_pose(prepared.map_points, map_, initial, global)) {
        try_start(*coarse, std::max(gate, 4.0 * global.voxel_m));
      }
    }
  }
  const FitVerdict verdict = judge_fit(best, fit_history_, check);
  report(best);
  if (verdict == FitVerdict::kPoorOverlap) {
    out.flags |= kSlid;
    out.error = "slid: " + percent(best.tight_share) +
                " of the scan lies on the map within the session's noise (the session's " +
                percent(fit_history_.tight_share()) + "), after " +
                std::to_string(out.recovery_starts + 1) + " starts";
  } else {
    fit_history_.add(best);
    // A pose other than the first registration's: recovered.
    const Pose moved = first_icp.pose.inverse() * icp.pose;
    if (translation_norm(moved) > 0.5 * config_.voxel_size_m * config_.map_sample_factor ||
        rotation_angle(moved) > 0.01) {
      out.flags |= kRecovered;
    }
  }
  out.ms.recovery_ms = elapsed_ms(recovery_start);
  out.ms.recovery_cpu_ms = thread_cpu_ms() - cpu_start;
}

}  // namespace waymark::odometry
