#pragma once
// The map's pose graph: keyframe poses T_map_node, optimised over odometry
// edges, loop edges and GNSS fixes (Ceres, linked privately; no Ceres type
// appears here).
//
// Nodes are SE(3): a position and a unit quaternion on Ceres' quaternion
// manifold. A relative edge measures from_T_to; its residual is
// [R_from^T (p_to - p_from) - t; 2 vec(q_meas^-1 q_from^-1 q_to)] (metres;
// radians for small angles), whitened by the edge's 6x6 information in the
// order (translation; rotation), as odometry and registration report it.
//
// Wrong loops (perceptual aliasing that passed verification) are handled by
// graduated non-convexity with the Geman-McClure kernel (GNC, Yang et al.
// 2020), applied to loop edges and GNSS fixes together:
//   rho_mu(s) = mu c^2 s / (mu c^2 + s),  s = the whitened squared residual,
// starting from mu large enough that every residual sits in the kernel's
// convex part (the problem is then almost least squares, so a right loop
// pulls from any drift), dividing mu by `gnc_factor` after each warm-started
// solve until mu = 1; then an edge whose s exceeds its chi-square gate is
// rejected (reported, left out of the final solve). Why GNC and not:
//   - switchable constraints: one extra variable and a switch prior per loop,
//     whose weight needs tuning, and switches that end half on;
//   - DCS: the closed form of switchable constraints, but a fixed kernel: when
//     odometry has drifted by metres against a loop of decimetre sigma, the
//     loop's residual starts deep in the flat tail and a right loop hardly
//     pulls (its weight is (2 phi / (phi + s))^2, ~1e-5 at s = 900, phi = 1);
//   - a plain Cauchy/Huber loss: down-weights but never decides, and one wrong
//     loop with a small residual still bends the map.
// GNC costs a dozen or two warm-started solves, which the map worker (not a
// real-time loop) can afford; the gates make the accept/reject decision
// explicit for the caller.
//
// GNSS: fixes are turned into the map's local ENU frame (geo::GeoFrame),
// anchored at the first good fix (horizontal sigma within
// `anchor_max_sigma_m`). Once fixes span `gnss_min_span_m`, the graph is
// moved rigidly onto them once (Kabsch over node positions and fixes) and
// GNSS edges join the optimisation: p_node + R_node lever_arm = fix,
// whitened by the fix's own sigma and the doubt of its tie to the node
// (GnssObservation::tie_covariance), with each session's odometry scale
// estimated beside the poses; multipath outliers go through the same GNC
// and gate. Without GNSS the first node of every connected part of
// the graph is held fixed (the gauge).
//
// Bad input is refused with a reason (Status), the graph unchanged.
//
// Threads: not thread-safe; one thread at a time (the map's worker) adds and
// optimises. optimize() may use `threads` threads internally.
#include <Eigen/Geometry>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "geo/geo_frame.hpp"

namespace waymark::graph {

using NodeId = std::int64_t;
using Matrix6d = Eigen::Matrix<double, 6, 6>;

struct Status {
  bool ok = true;
  std::string reason;  // why refused
  explicit operator bool() const { return ok; }
  static Status refuse(std::string why) { return Status{false, std::move(why)}; }
};

struct PoseGraphOptions {
  // Chi-square gates (99 %): 6 degrees of freedom for a loop, 3 for a fix.
  double loop_gate_chi2 = 16.81;
  double gnss_gate_chi2 = 11.34;
  double gnc_factor = 1.4;
  int gnc_max_steps = 40;
  int solver_iterations = 15;  // per GNC step
  int final_iterations = 50;
  // A node "moved" when optimize() changes it by more than this.
  double moved_m = 0.05;
  double moved_deg = 0.5;
  // GNSS.
  Eigen::Vector3d lever_arm_m = Eigen::Vector3d::Zero();  // antenna in the node (sensor) frame
  double anchor_max_sigma_m = 2.0;  // horizontal sigma a fix needs to anchor the map frame
  double gnss_min_sigma_m = 0.005;  // a claimed sigma below this is raised to it
  double gnss_max_sigma_m = 50.0;   // fixes claiming worse are refused
  double gnss_min_span_m = 20.0;    // horizontal spread of fixes before GNSS is used
  std::size_t gnss_min_fixes = 3;
  // With GNSS, each session's odometry translations are scaled by a factor
  // of its own, estimated within 1 +- max_odometry_scale_error: a stretch of
  // a few per mille is systematic (every step alike), which the odometry
  // information (noise) does not describe; fixes pull it out.
  bool estimate_odometry_scale = true;
  double max_odometry_scale_error = 0.02;
  int threads = 1;
};

struct GnssObservation {
  NodeId node = 0;    // the keyframe the fix belongs to (its time, or interpolated to it)
  double time = 0.0;  // seconds; fixes must come in non-decreasing time
  geo::Geodetic position;
  Eigen::Vector3d sigma_enu_m{1.0, 1.0, 1.0};
  // Where the sensor was at the fix's time, in the node's frame: a fix taken
  // between two keyframes (1 Hz fixes, a keyframe every metre or two) is tied
  // to its node through the odometry between them, not at the node itself.
  // The antenna is node_T_sensor * lever_arm_m. Refused when not rigid.
  Eigen::Isometry3d node_T_sensor = Eigen::Isometry3d::Identity();
  // How uncertain that tie is (covariance of node_T_sensor's position, m^2,
  // in the node's frame): added to the fix's own covariance, turned into the
  // map frame at the node's orientation when optimize() starts. Zero for a
  // fix at its node. Refused when not symmetric positive semi-definite.
  Eigen::Matrix3d tie_covariance = Eigen::Matrix3d::Zero();
};

struct RejectedEdge {
  std::size_t index = 0;    // loop index (add_loop order) or GNSS index (add_gnss order)
  NodeId from = 0, to = 0;  // for a fix: from = to = its node
  double chi2 = 0.0;        // whitened squared residual at the end
};

struct OptimizeReport {
  bool ok = false;
  std::string reason;         // when not ok (e.g. an empty graph, or Ceres failed)
  std::vector<NodeId> moved;  // nodes changed by more than moved_m / moved_deg, sorted
  std::vector<RejectedEdge> rejected_loops;
  std::vector<RejectedEdge> rejected_gnss;
  std::size_t loops_used = 0;
  std::size_t gnss_used = 0;
  bool gnss_aligned = false;  // the graph is in the GNSS ENU frame
  int gnc_steps = 0;
  int solver_iterations = 0;
  double initial_cost = 0.0, final_cost = 0.0;
  double ms = 0.0;
};

class PoseGraph {
 public:
  explicit PoseGraph(const PoseGraphOptions& options = {});
  ~PoseGraph();
  PoseGraph(PoseGraph&&) noexcept;
  PoseGraph& operator=(PoseGraph&&) noexcept;

  const PoseGraphOptions& options() const { return options_; }

  // A keyframe with its initial pose (T_map_node) and time. Refused: a
  // duplicate id, a non-finite or non-rigid pose, a non-finite time, a time
  // before the session's last node.
  Status add_node(NodeId id, const Eigen::Isometry3d& T_map_node, double time,
                  std::int64_t session = 0);
  // Relative measurements from_T_to. Refused: an unknown node, from == to, a
  // non-finite or non-rigid transform, an information that is not symmetric
  // positive definite.
  Status add_odometry(NodeId from, NodeId to, const Eigen::Isometry3d& from_T_to,
                      const Matrix6d& information);
  Status add_loop(NodeId from, NodeId to, const Eigen::Isometry3d& from_T_to,
                  const Matrix6d& information);
  // Refused: an unknown node, NaN or out-of-range latitude/longitude/height,
  // a sigma that is not finite and positive (or above gnss_max_sigma_m), a
  // time going backwards.
  Status add_gnss(const GnssObservation& fix);

  // Optimises everything added so far, from the current estimate.
  OptimizeReport optimize();

  std::optional<Eigen::Isometry3d> pose(NodeId id) const;
  std::map<NodeId, Eigen::Isometry3d> poses() const;
  // The map frame's geodetic origin, once a good fix anchored it.
  std::optional<geo::Geodetic> origin() const;
  bool gnss_aligned() const;

  std::size_t nodes() const;
  std::size_t odometry_edges() const;
  std::size_t loop_edges() const;
  std::size_t gnss_fixes() const;

 private:
  struct State;
  PoseGraphOptions options_;
  std::unique_ptr<State> state_;
};

}  // namespace waymark::graph
