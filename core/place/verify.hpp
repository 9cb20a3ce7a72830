#pragma once
// Geometric verification of a place candidate with the registration already
// built (registration/register.hpp): a candidate becomes a loop only when
// the two keyframe clouds align.
//
//   1. with a full pose hypothesis (PlaceCandidate::has_pose, e.g. from a
//      pose graph): point-to-plane ICP from it, no global fallback; with the
//      candidate's rough yaw (scan context): `auto` from that guess
//      (point-to-plane ICP, then the global chain link3d -> bev -> fpfh if the
//      check refuses it); without a yaw (a BoW-only candidate): `auto`
//      without a guess;
//   2. the result must pass registration's own check (structure fitness,
//      constraint, and for global poses the two-way refinement agreement),
//      and reach `min_fitness`;
//   3. the two-way check: the reverse registration (candidate onto query,
//      from the inverse of the found pose) must come back to the same pose
//      within `two_way_tolerance_m` / `two_way_tolerance_deg`.
// Calls share no state: verifications may run on several threads.
#include <Eigen/Geometry>
#include <string>

#include "cloud/point_cloud.hpp"
#include "place/place_database.hpp"
#include "registration/register.hpp"

namespace waymark::place {

struct VerifyOptions {
  registration::RegisterOptions registration;  // method is overridden to auto
  double min_fitness = 0.25;
  bool two_way = true;
  double two_way_tolerance_m = 0.3;
  double two_way_tolerance_deg = 1.5;
  // The loop edge's information: diag(1/sigma_t^2 x3, 1/sigma_r^2 x3) with
  // sigma_t = max(min_sigma_m, rmse) and sigma_r = sigma_t / lever_m radians.
  double min_sigma_m = 0.05;
  double lever_m = 10.0;
};

struct Verification {
  bool accepted = false;
  std::string reason;  // why not, when refused
  Eigen::Matrix4d T_candidate_query = Eigen::Matrix4d::Identity();
  double fitness = 0.0;
  double rmse_m = 0.0;
  std::string method;                         // registration method that produced the pose
  double two_way_m = 0.0, two_way_deg = 0.0;  // reverse-check disagreement
  Eigen::Matrix<double, 6, 6> information = Eigen::Matrix<double, 6, 6>::Identity();
  double ms = 0.0;
};

// How far a verified loop puts the query from where the current estimates
// have it: |translation of (map_T_candidate T_candidate_query)^-1 map_T_query|.
// The caller's drift gate (same session, or sessions already joined): a
// loop is plausible when this is within what odometry can have drifted over
// the distance travelled between the two keyframes (e.g. 2 m + 5 % of it).
// Search itself never uses the estimate (place_database.hpp), only this gate.
double loop_discrepancy_m(const Eigen::Isometry3d& map_T_query,
                          const Eigen::Isometry3d& map_T_candidate,
                          const Eigen::Matrix4d& T_candidate_query);

// `query` and `candidate` are the keyframe clouds in their own (sensor)
// frames. Throws InputError only for unusable input (an empty cloud).
Verification verify_candidate(const PointCloud& query, const PointCloud& candidate,
                              const PlaceCandidate& hypothesis, const VerifyOptions& options = {});

}  // namespace waymark::place
