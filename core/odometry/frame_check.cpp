#include "odometry/frame_check.hpp"

#include <algorithm>
#include <cmath>

namespace waymark::odometry {

namespace {

double median_of(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const auto middle = v.begin() + static_cast<long>(v.size() / 2);
  std::nth_element(v.begin(), middle, v.end());
  return *middle;
}

}  // namespace

FitScore score_fit(const std::vector<Eigen::Vector3f>& source, const PlaneTarget& target,
                   const Pose& pose, double gate_m, double noise_m, double min_noise_m) {
  FitScore score;
  if (source.empty()) return score;
  const Eigen::Matrix3f rotation = pose.linear().cast<float>();
  const Eigen::Vector3f translation = pose.translation().cast<float>();
  const auto gate_sq = static_cast<float>(gate_m * gate_m);
  std::vector<float> residuals;
  std::vector<bool> wall;
  residuals.reserve(source.size());
  wall.reserve(source.size());
  Eigen::Vector3f partner, normal;
  for (const Eigen::Vector3f& p : source) {
    const Eigen::Vector3f q = rotation * p + translation;
    if (!target.match(q, gate_sq, partner, normal)) continue;
    residuals.push_back(std::abs(normal.dot(q - partner)));
    wall.push_back(std::abs(normal.z()) < 0.7071f);
  }
  const auto n = static_cast<double>(source.size());
  score.points = source.size();
  score.partner_share = static_cast<double>(residuals.size()) / n;
  if (residuals.empty()) return score;
  std::vector<float> sorted = residuals;
  const auto middle = sorted.begin() + static_cast<long>(sorted.size() / 2);
  std::nth_element(sorted.begin(), middle, sorted.end());
  score.residual_sigma_m = 1.4826 * static_cast<double>(*middle);
  const double noise = std::max(noise_m > 0.0 ? noise_m : score.residual_sigma_m, min_noise_m);
  const auto tight = static_cast<float>(std::min(gate_m, 3.0 * noise));
  std::size_t tight_count = 0, wall_count = 0;
  for (std::size_t i = 0; i < residuals.size(); ++i) {
    if (residuals[i] > tight) continue;
    ++tight_count;
    if (wall[i]) ++wall_count;
  }
  score.tight_share = static_cast<double>(tight_count) / n;
  score.wall_share = static_cast<double>(wall_count) / n;
  return score;
}

void FitHistory::add(const FitScore& score) {
  if (!score.valid()) return;
  tight_.push_back(score.tight_share);
  wall_.push_back(score.wall_share);
  sigma_.push_back(score.residual_sigma_m);
  if (tight_.size() > window_) {
    tight_.erase(tight_.begin());
    wall_.erase(wall_.begin());
    sigma_.erase(sigma_.begin());
  }
}

double FitHistory::tight_share() const {
  return median_of(tight_);
}

double FitHistory::wall_share() const {
  return median_of(wall_);
}

double FitHistory::residual_sigma_m() const {
  return median_of(sigma_);
}

FitVerdict judge_fit(const FitScore& score, const FitHistory& history,
                     const FitCheckConfig& config) {
  if (!score.valid()) return FitVerdict::kPoorOverlap;
  if (history.size() < config.min_history) return FitVerdict::kGood;
  if (score.tight_share < config.min_share_ratio * history.tight_share()) {
    return FitVerdict::kPoorOverlap;
  }

  if (score.residual_sigma_m > config.max_sigma_ratio * history.residual_sigma_m()) {
    return FitVerdict::kSuspect;
  }
  // Few points on walls only makes the frame suspect: along a street the
  // share on facades swings with every gap between buildings (the
  // simulated urban loop judged 53 of 446 right frames slid on it), while
  // floor and ground keep the total share of a wrong heading high.
  const double walls = history.wall_share();
  if (walls >= config.min_wall_share && score.wall_share < config.min_share_ratio * walls) {
    return FitVerdict::kSuspect;
  }
  return FitVerdict::kGood;
}

namespace {

// A scored point counts 0 (off a surface), 1 (tight on one) or 2 (tight on
// a wall): the score is their mean, its variance the points' over n.
double fit_of(const FitScore& s) {
  return s.tight_share + s.wall_share;
}

double fit_variance(const FitScore& s) {
  const double mean = fit_of(s);
  const double second_moment = s.tight_share + 3.0 * s.wall_share;  // 1 * t + (4 - 1) * w
  return std::max(second_moment - mean * mean, 0.0) / static_cast<double>(s.points);
}

double sigma_variance(const FitScore& s) {
  const double partners = std::max(s.partner_share * static_cast<double>(s.points), 1.0);
  const double spread = 1.17 * s.residual_sigma_m;  // MAD's asymptotic efficiency
  return spread * spread / partners;
}

}  // namespace

bool fits_clearly_better(const FitScore& a, const FitScore& b, double z) {
  if (!b.valid()) return a.valid();
  if (!a.valid()) return false;
  const double margin = z * std::sqrt(fit_variance(a) + fit_variance(b));
  const double gain = fit_of(a) - fit_of(b);
  if (gain > margin) return true;
  if (gain < -margin) return false;
  const double sigma_margin = z * std::sqrt(sigma_variance(a) + sigma_variance(b));
  return b.residual_sigma_m - a.residual_sigma_m > sigma_margin;
}

}  // namespace waymark::odometry
