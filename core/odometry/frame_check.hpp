#pragma once
// Self-assessment of one scan-to-map registration (issue 14): how well the
// scan fits the map at a pose, scored the same way whatever start the pose
// came from, and judged against what the session's own accepted frames
// showed (their share of points on a surface and their residual noise), so
// the thresholds follow the sensor and the scene rather than one data set.
//
// A registration that slid (a 40 degree turn predicted by constant velocity
// when the hand stopped, a scan of another place) still "converges" with
// enough partners inside a wide gate; what gives it away is that far fewer
// of its points lie on a map surface within the session's noise, and that
// those which do scatter more.
#include <Eigen/Core>
#include <cstddef>
#include <vector>

#include "odometry/scan_to_map_icp.hpp"
#include "odometry/se3.hpp"

namespace waymark::odometry {

struct FitScore {
  std::size_t points = 0;      // source points scored
  double partner_share = 0.0;  // with a map partner within the gate
  double tight_share = 0.0;    // ... and |point-to-plane residual| <= the tight bound
  // ... of them on a surface that is not floor or ceiling (map normal more
  // than 45 degrees from the world's z, the first scan's up): floor and
  // ceiling fit a wrong heading or a horizontal slide as well as the right
  // one, and in a hall they are most of the scan.
  double wall_share = 0.0;
  double residual_sigma_m = 0.0;  // 1.4826 median |residual| over the partners
  bool valid() const { return points > 0; }
};

// Scores `source` (sensor frame) at `pose` against `target`: partners
// within gate_m, residuals tight within 3 noise sigmas (noise_m, or when it
// is not positive this fit's own robust sigma; at least min_noise_m; at
// most the gate). One association pass.
FitScore score_fit(const std::vector<Eigen::Vector3f>& source, const PlaneTarget& target,
                   const Pose& pose, double gate_m, double noise_m, double min_noise_m);

// What the session's accepted registrations looked like: medians over the
// last frames, the reference a new registration is judged against.
class FitHistory {
 public:
  explicit FitHistory(std::size_t window = 15) : window_(window) {}
  void add(const FitScore& score);
  void clear() {
    tight_.clear();
    wall_.clear();
    sigma_.clear();
  }
  std::size_t size() const { return tight_.size(); }
  // Medians (0 when empty).
  double tight_share() const;
  double wall_share() const;
  double residual_sigma_m() const;

 private:
  std::size_t window_;
  std::vector<double> tight_;
  std::vector<double> wall_;
  std::vector<double> sigma_;
};

struct FitCheckConfig {
  // Accepted frames the session needs before a frame can fail the relative
  // checks (until then only the absolute floor applies).
  std::size_t min_history = 1;
  // A registration fails when its share of points tight on a surface falls
  // below this fraction of the session's median (suspect when only its
  // share on walls does, where the session's walls hold min_wall_share) ...
  double min_share_ratio = 0.7;
  // ... and is suspect when its residual sigma rises above this multiple of
  // the session's.
  double max_sigma_ratio = 2.0;
  double min_wall_share = 0.05;
};

// kPoorOverlap: the frame slid. kSuspect: noisier residuals than the
// session's, or fewer points on walls: worth registering from other starts,
// not enough to call it slid.
enum class FitVerdict { kGood, kPoorOverlap, kSuspect };

FitVerdict judge_fit(const FitScore& score, const FitHistory& history,
                     const FitCheckConfig& config);

// Whether `a` fits clearly better than `b`: more points tight on a surface
// (walls counted twice) by more than `z` standard errors of the difference,
// or, when the two are equal within that noise, a residual sigma lower by
// more than `z` of its standard errors. Both errors are the scores' own
// sampling noise over the points they scored (each point's tight / wall
// outcome a draw; the MAD sigma's 1.17 sigma / sqrt(n)), taken as
// independent, which overstates the noise of two fits of the same points:
// a start that only fits "a hair better" (one that lands half a voxel from
// the first registration on a street) does not replace it.
bool fits_clearly_better(const FitScore& a, const FitScore& b, double z = 2.0);

}  // namespace waymark::odometry
