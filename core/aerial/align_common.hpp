#pragma once
// Internal to align_aerial.cpp and align_open_ground.cpp: the local frames
// both paths work in, the small helpers they share, and the open-ground route
// that align_aerial runs on its own or as the height-map path's fallback.
#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <sstream>
#include <string>
#include <vector>

#include "aerial/align_aerial.hpp"
#include "common/similarity.hpp"

namespace waymark::aerial::detail {

using Clock = std::chrono::steady_clock;

inline double elapsed_ms(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

// A cloud in double precision relative to its centroid: the inputs may sit
// at projected coordinates of hundreds of kilometres.
struct LocalCloud {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector3d> points;
};

// Similarity between the local frames -> between absolute coordinates.
inline Similarity to_absolute(const Similarity& local, const LocalCloud& source,
                              const LocalCloud& target) {
  Similarity out = local;
  out.translation =
      target.centre + local.translation - local.scale * (local.rotation * source.centre);
  return out;
}

inline std::string number(double value) {
  std::ostringstream s;
  s.precision(3);
  s << value;
  return s.str();
}

inline void set_model(AerialResult& result, const Similarity& absolute) {
  result.scale = absolute.scale;
  result.rotation = absolute.rotation;
  result.translation = absolute.translation;
  result.transform = absolute.matrix();
}

inline double angle_between(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  const double c = 0.5 * ((a.transpose() * b).trace() - 1.0);
  return std::acos(std::clamp(c, -1.0, 1.0));
}

// Whether a refined model is still the coarse one, improved: within 10 %
// in scale, max_tilt_deg in rotation.
inline bool stays_near(const Similarity& refined, const Similarity& coarse,
                       const AerialOptions& options) {
  return std::abs(std::log(refined.scale / coarse.scale)) <= 0.1 &&
         angle_between(refined.rotation, coarse.rotation) <= options.max_tilt_deg * M_PI / 180.0;
}

// The open-ground path (open_ground.hpp, docs/aerial.md): street-map and
// UAV open ground, distance fields aligned by the height-map method, the
// ground fit, the refinement on what both share, and its checks.
void align_open_ground(const LocalCloud& source, const LocalCloud& target,
                       const AerialOptions& options, AerialResult& result);

}  // namespace waymark::aerial::detail
