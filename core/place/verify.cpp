#include "place/verify.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>

namespace waymark::place {

double loop_discrepancy_m(const Eigen::Isometry3d& map_T_query,
                          const Eigen::Isometry3d& map_T_candidate,
                          const Eigen::Matrix4d& T_candidate_query) {
  const Eigen::Isometry3d implied = map_T_candidate * Eigen::Isometry3d(T_candidate_query);
  return (implied.inverse() * map_T_query).translation().norm();
}

Verification verify_candidate(const PointCloud& query, const PointCloud& candidate,
                              const PlaceCandidate& hypothesis, const VerifyOptions& options) {
  const auto start = std::chrono::steady_clock::now();
  Verification v;
  registration::RegisterOptions reg = options.registration;
  reg.method = registration::Method::kAuto;
  if (hypothesis.has_pose && hypothesis.pose.allFinite()) {
    reg.initial = hypothesis.pose;
    reg.allow_global_fallback = false;
  } else if (hypothesis.has_yaw && std::isfinite(hypothesis.yaw_rad)) {
    Eigen::Matrix4d guess = Eigen::Matrix4d::Identity();
    guess.topLeftCorner<3, 3>() =
        Eigen::AngleAxisd(hypothesis.yaw_rad, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    reg.initial = guess;
  } else {
    reg.initial.reset();
  }
  const registration::RegisterResult r = registration::register_clouds(query, candidate, reg);
  v.T_candidate_query = r.transform;
  v.fitness = r.fitness;
  v.rmse_m = r.rmse_m;
  v.method = r.method;
  const auto finish = [&]() {
    v.ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    return v;
  };
  if (!r.converged) {
    v.reason = "registration refused: " + r.reason;
    return finish();
  }
  if (r.fitness < options.min_fitness) {
    char text[96];
    std::snprintf(text, sizeof text, "fitness %.3f below %.3f", r.fitness, options.min_fitness);
    v.reason = text;
    return finish();
  }
  if (options.two_way) {
    registration::RegisterOptions back = options.registration;
    back.method = registration::Method::kAuto;
    back.initial = r.transform.inverse();
    back.allow_global_fallback = false;
    const registration::RegisterResult b = registration::register_clouds(candidate, query, back);
    const Eigen::Matrix4d loop = r.transform * b.transform;  // identity when they agree
    v.two_way_m = loop.topRightCorner<3, 1>().norm();
    const Eigen::Matrix3d rot = loop.topLeftCorner<3, 3>();
    v.two_way_deg = std::acos(std::clamp((rot.trace() - 1.0) / 2.0, -1.0, 1.0)) * 180.0 / M_PI;
    if (!b.converged || v.two_way_m > options.two_way_tolerance_m ||
        v.two_way_deg > options.two_way_tolerance_deg) {
      char text[160];
      std::snprintf(text, sizeof text, "two-way check: reverse %s, %.3f m / %.2f deg apart",
                    b.converged ? "converged" : "refused", v.two_way_m, v.two_way_deg);
      v.reason = text;
      return finish();
    }
  }
  const double sigma_t = std::max(options.min_sigma_m, r.rmse_m);
  const double sigma_r = sigma_t / options.lever_m;
  v.information.setZero();
  v.information.diagonal() << Eigen::Vector3d::Constant(1.0 / (sigma_t * sigma_t)),
      Eigen::Vector3d::Constant(1.0 / (sigma_r * sigma_r));
  v.accepted = true;
  return finish();
}

}  // namespace waymark::place
