#include "graph/pose_graph.hpp"

#include <ceres/ceres.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>

#include "common/error.hpp"
#include "common/point_fit.hpp"

namespace waymark::graph {

namespace {

struct Node {
  double p[3];
  double q[4];  // x y z w (Eigen's order, EigenQuaternionManifold)
  double time = 0.0;
  std::int64_t session = 0;
  Eigen::Isometry3d last = Eigen::Isometry3d::Identity();  // after the last optimize (or initial)

  Eigen::Isometry3d pose() const {
    Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
    t.linear() = Eigen::Quaterniond(q[3], q[0], q[1], q[2]).normalized().toRotationMatrix();
    t.translation() = Eigen::Vector3d(p[0], p[1], p[2]);
    return t;
  }
  void set(const Eigen::Isometry3d& t) {
    const Eigen::Quaterniond r(t.linear());
    q[0] = r.x();
    q[1] = r.y();
    q[2] = r.z();
    q[3] = r.w();
    p[0] = t.translation().x();
    p[1] = t.translation().y();
    p[2] = t.translation().z();
  }
};

struct RelEdge {
  NodeId from = 0, to = 0;
  Eigen::Vector3d t;
  Eigen::Quaterniond q;
  Matrix6d sqrt_information;  // L^T with information = L L^T
};

struct Fix {
  NodeId node = 0;
  double time = 0.0;
  geo::Geodetic position;
  Eigen::Vector3d sigma;
  Eigen::Vector3d antenna;                                   // in the node's frame
  Eigen::Matrix3d tie_covariance = Eigen::Matrix3d::Zero();  // node frame
};

// [R_a^T (p_b - p_a) - t; 2 vec(q_m^-1 q_a^-1 q_b)], whitened.
struct RelativePoseCost {
  Eigen::Vector3d t;
  Eigen::Quaterniond q;
  Matrix6d sqrt_information;

  template <typename T>
  bool operator()(const T* pa, const T* qa, const T* pb, const T* qb, T* out) const {
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> position_a(pa), position_b(pb);
    const Eigen::Map<const Eigen::Quaternion<T>> rotation_a(qa), rotation_b(qb);
    const Eigen::Quaternion<T> a_inv = rotation_a.conjugate();
    const Eigen::Matrix<T, 3, 1> t_est = a_inv * (position_b - position_a);
    Eigen::Quaternion<T> dq = q.cast<T>().conjugate() * (a_inv * rotation_b);
    if (dq.w() < T(0)) dq.coeffs() = -dq.coeffs();
    Eigen::Matrix<T, 6, 1> r;
    r.template head<3>() = t_est - t.cast<T>();
    r.template tail<3>() = T(2.0) * dq.vec();
    Eigen::Map<Eigen::Matrix<T, 6, 1>> residual(out);
    residual = sqrt_information.cast<T>() * r;
    return true;
  }
};

// As RelativePoseCost, the measured translation times the session's
// odometry scale (a parameter of its own): with GNSS the graph can tell a
// systematic stretch of the odometry from noise.
struct ScaledRelativePoseCost {
  RelativePoseCost unscaled;

  template <typename T>
  bool operator()(const T* pa, const T* qa, const T* pb, const T* qb, const T* scale,
                  T* out) const {
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> position_a(pa), position_b(pb);
    const Eigen::Map<const Eigen::Quaternion<T>> rotation_a(qa), rotation_b(qb);
    const Eigen::Quaternion<T> a_inv = rotation_a.conjugate();
    const Eigen::Matrix<T, 3, 1> t_est = a_inv * (position_b - position_a);
    Eigen::Quaternion<T> dq = unscaled.q.cast<T>().conjugate() * (a_inv * rotation_b);
    if (dq.w() < T(0)) dq.coeffs() = -dq.coeffs();
    Eigen::Matrix<T, 6, 1> r;
    r.template head<3>() = t_est - scale[0] * unscaled.t.cast<T>();
    r.template tail<3>() = T(2.0) * dq.vec();
    Eigen::Map<Eigen::Matrix<T, 6, 1>> residual(out);
    residual = unscaled.sqrt_information.cast<T>() * r;
    return true;
  }
};

// p + R lever - fix, whitened by the fix's covariance (with its tie's).
struct GnssCost {
  Eigen::Vector3d enu;
  Eigen::Matrix3d sqrt_information;
  Eigen::Vector3d lever;

  template <typename T>
  bool operator()(const T* p, const T* q, T* out) const {
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> position(p);
    const Eigen::Map<const Eigen::Quaternion<T>> rotation(q);
    const Eigen::Matrix<T, 3, 1> antenna = position + rotation * lever.cast<T>();
    Eigen::Map<Eigen::Matrix<T, 3, 1>> residual(out);
    residual = sqrt_information.cast<T>() * (antenna - enu.cast<T>());
    return true;
  }
};

// L^T with L L^T = the inverse of the fix's covariance in the map frame.
Eigen::Matrix3d gnss_sqrt_information(const Eigen::Vector3d& sigma, const Eigen::Matrix3d& tie,
                                      const Eigen::Matrix3d& map_R_node) {
  Eigen::Matrix3d covariance = sigma.cwiseAbs2().asDiagonal();
  covariance += map_R_node * tie * map_R_node.transpose();
  const Eigen::LLT<Eigen::Matrix3d> llt(covariance.inverse());
  return llt.matrixL().transpose();
}

// Geman-McClure with the GNC control parameter: rho(s) = m s / (m + s),
// m = mu c^2 (mu read at every evaluation).
class GncLoss : public ceres::LossFunction {
 public:
  GncLoss(const double* mu, double c2) : mu_(mu), c2_(c2) {}
  void Evaluate(double s, double rho[3]) const override {
    const double m = *mu_ * c2_;
    const double d = m + s;
    rho[0] = m * s / d;
    rho[1] = (m * m) / (d * d);
    rho[2] = -2.0 * m * m / (d * d * d);
  }

 private:
  const double* mu_;
  double c2_;
};

Status check_rigid(const Eigen::Isometry3d& t, const char* what) {
  if (!t.matrix().allFinite()) return Status::refuse(std::string(what) + " is not finite");
  const Eigen::Matrix3d r = t.linear();
  if ((r.transpose() * r - Eigen::Matrix3d::Identity()).norm() > 1e-4 || r.determinant() < 0.0)
    return Status::refuse(std::string(what) + " is not a rotation and translation");
  return {};
}

double rotation_deg(const Eigen::Matrix3d& r) {
  return std::acos(std::clamp((r.trace() - 1.0) / 2.0, -1.0, 1.0)) * 180.0 / M_PI;
}

}  // namespace

struct PoseGraph::State {
  std::map<NodeId, Node> nodes;
  std::map<std::int64_t, double> session_last_time;
  std::vector<RelEdge> odometry;
  std::vector<RelEdge> loops;
  std::vector<Fix> fixes;
  std::optional<geo::GeoFrame> frame;
  bool aligned = false;
  // Rejected by the last optimize(): their residuals do not set the start of
  // the next GNC (they would pull the map away from its optimum first), but
  // they stay in, at the kernel's weight, and come back when they fit.
  std::vector<char> loop_rejected, gnss_rejected;
  // Each session's odometry scale, once GNSS can see it (stable addresses:
  // Ceres holds them as parameter blocks).
  std::map<std::int64_t, double> odometry_scale;
};

PoseGraph::PoseGraph(const PoseGraphOptions& options)
    : options_(options), state_(std::make_unique<State>()) {}
PoseGraph::~PoseGraph() = default;
PoseGraph::PoseGraph(PoseGraph&&) noexcept = default;
PoseGraph& PoseGraph::operator=(PoseGraph&&) noexcept = default;

std::size_t PoseGraph::nodes() const {
  return state_->nodes.size();
}
std::size_t PoseGraph::odometry_edges() const {
  return state_->odometry.size();
}
std::size_t PoseGraph::loop_edges() const {
  return state_->loops.size();
}
std::size_t PoseGraph::gnss_fixes() const {
  return state_->fixes.size();
}
bool PoseGraph::gnss_aligned() const {
  return state_->aligned;
}

std::optional<geo::Geodetic> PoseGraph::origin() const {
  if (!state_->frame) return std::nullopt;
  return state_->frame->origin();
}

std::optional<Eigen::Isometry3d> PoseGraph::pose(NodeId id) const {
  const auto it = state_->nodes.find(id);
  if (it == state_->nodes.end()) return std::nullopt;
  return it->second.pose();
}

std::map<NodeId, Eigen::Isometry3d> PoseGraph::poses() const {
  std::map<NodeId, Eigen::Isometry3d> out;
  for (const auto& [id, n] : state_->nodes) out.emplace(id, n.pose());
  return out;
}

Status PoseGraph::add_node(NodeId id, const Eigen::Isometry3d& T_map_node, double time,
                           std::int64_t session) {
  const std::string name = "node " + std::to_string(id);
  if (state_->nodes.count(id)) return Status::refuse(name + " already exists");
  if (Status s = check_rigid(T_map_node, "its pose"); !s)
    return Status::refuse(name + ": " + s.reason);
  if (!std::isfinite(time)) return Status::refuse(name + ": time is not finite");
  const auto last = state_->session_last_time.find(session);
  if (last != state_->session_last_time.end() && time < last->second) {
    return Status::refuse(name + ": time " + std::to_string(time) + " goes back before " +
                          std::to_string(last->second) + " in session " + std::to_string(session));
  }
  Node n;
  n.set(T_map_node);
  n.time = time;
  n.session = session;
  n.last = n.pose();
  state_->nodes.emplace(id, n);
  state_->session_last_time[session] = time;
  return {};
}

namespace {

Status make_edge(const std::map<NodeId, Node>& nodes, NodeId from, NodeId to,
                 const Eigen::Isometry3d& from_T_to, const Matrix6d& information, const char* kind,
                 RelEdge* out) {
  const std::string name =
      std::string(kind) + " " + std::to_string(from) + " -> " + std::to_string(to);
  if (!nodes.count(from))
    return Status::refuse(name + ": node " + std::to_string(from) + " does not exist");
  if (!nodes.count(to))
    return Status::refuse(name + ": node " + std::to_string(to) + " does not exist");
  if (from == to) return Status::refuse(name + ": an edge needs two nodes");
  if (Status s = check_rigid(from_T_to, "the transform"); !s)
    return Status::refuse(name + ": " + s.reason);
  if (!information.allFinite() ||
      (information - information.transpose()).norm() > 1e-9 * std::max(1.0, information.norm())) {
    return Status::refuse(name + ": the information is not a finite symmetric matrix");
  }
  const Eigen::LLT<Matrix6d> llt(information);
  if (llt.info() != Eigen::Success || llt.matrixL().toDenseMatrix().diagonal().minCoeff() <= 0.0)
    return Status::refuse(name + ": the information is not positive definite");
  out->from = from;
  out->to = to;
  out->t = from_T_to.translation();
  out->q = Eigen::Quaterniond(from_T_to.linear()).normalized();
  out->sqrt_information = llt.matrixL().transpose();
  return {};
}

}  // namespace

Status PoseGraph::add_odometry(NodeId from, NodeId to, const Eigen::Isometry3d& from_T_to,
                               const Matrix6d& information) {
  RelEdge e;
  if (Status s = make_edge(state_->nodes, from, to, from_T_to, information, "odometry", &e); !s)
    return s;
  state_->odometry.push_back(e);
  return {};
}

Status PoseGraph::add_loop(NodeId from, NodeId to, const Eigen::Isometry3d& from_T_to,
                           const Matrix6d& information) {
  RelEdge e;
  if (Status s = make_edge(state_->nodes, from, to, from_T_to, information, "loop", &e); !s)
    return s;
  // A keyframe searched again (after a restart, or a join) finds the loops it
  // found before: counted twice, one measurement would outweigh the rest.
  for (const RelEdge& loop : state_->loops) {
    if ((loop.from == from && loop.to == to) || (loop.from == to && loop.to == from)) {
      return Status::refuse("loop " + std::to_string(from) + " -> " + std::to_string(to) +
                            ": these keyframes already have a loop");
    }
  }
  state_->loops.push_back(e);
  return {};
}

Status PoseGraph::add_gnss(const GnssObservation& fix) {
  const std::string name = "gnss fix at " + std::to_string(fix.time) + " s";
  if (!state_->nodes.count(fix.node))
    return Status::refuse(name + ": node " + std::to_string(fix.node) + " does not exist");
  if (!std::isfinite(fix.time)) return Status::refuse("gnss fix: time is not finite");
  try {
    geo::check_geodetic(fix.position, name);
  } catch (const InputError& e) {
    return Status::refuse(e.what());
  }
  if (!fix.sigma_enu_m.allFinite() || fix.sigma_enu_m.minCoeff() <= 0.0)
    return Status::refuse(name + ": sigma must be finite and positive");
  if (fix.sigma_enu_m.maxCoeff() > options_.gnss_max_sigma_m)
    return Status::refuse(name + ": sigma above " + std::to_string(options_.gnss_max_sigma_m) +
                          " m");
  if (Status s = check_rigid(fix.node_T_sensor, "gnss fix: node_T_sensor"); !s) return s;
  if (!fix.tie_covariance.allFinite() ||
      (fix.tie_covariance - fix.tie_covariance.transpose()).norm() > 1e-9 ||
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(fix.tie_covariance).eigenvalues().minCoeff() <
          -1e-12)
    return Status::refuse(name + ": tie covariance is not symmetric positive semi-definite");
  if (!state_->fixes.empty() && fix.time < state_->fixes.back().time) {
    return Status::refuse(name + ": time goes back before the previous fix (" +
                          std::to_string(state_->fixes.back().time) + " s)");
  }
  Fix f;
  f.node = fix.node;
  f.time = fix.time;
  f.position = fix.position;
  f.sigma = fix.sigma_enu_m.cwiseMax(options_.gnss_min_sigma_m);
  f.antenna = fix.node_T_sensor * options_.lever_arm_m;
  f.tie_covariance = fix.tie_covariance;
  if (!state_->frame && std::max(f.sigma.x(), f.sigma.y()) <= options_.anchor_max_sigma_m) {
    state_->frame.emplace(fix.position);
  }
  state_->fixes.push_back(f);
  return {};
}

OptimizeReport PoseGraph::optimize() {
  const auto start = std::chrono::steady_clock::now();
  OptimizeReport report;
  State& st = *state_;
  const auto finish = [&]() {
    report.ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    return report;
  };
  if (st.nodes.empty()) {
    report.reason = "the graph has no nodes";
    return finish();
  }

  // GNSS in the map frame, once anchored.
  std::vector<Eigen::Vector3d> fix_enu(st.fixes.size());
  if (st.frame) {
    for (std::size_t i = 0; i < st.fixes.size(); ++i)
      fix_enu[i] = st.frame->to_enu(st.fixes[i].position);
  }
  // One rigid move of the whole graph onto the fixes, when they are spread enough.
  if (st.frame && !st.aligned && st.fixes.size() >= options_.gnss_min_fixes) {
    Eigen::Vector2d lo = fix_enu[0].head<2>(), hi = lo;
    for (const auto& e : fix_enu) {
      lo = lo.cwiseMin(e.head<2>());
      hi = hi.cwiseMax(e.head<2>());
    }
    if ((hi - lo).norm() >= options_.gnss_min_span_m) {
      // Robust start: a median-residual trim after a first fit.
      PointFit fit;
      for (std::size_t i = 0; i < st.fixes.size(); ++i) {
        const Node& n = st.nodes.at(st.fixes[i].node);
        const Eigen::Vector3d antenna = n.pose() * st.fixes[i].antenna;
        fit.add(antenna, fix_enu[i], 1.0 / st.fixes[i].sigma.head<2>().squaredNorm());
      }
      Eigen::Matrix3d r;
      Eigen::Vector3d t;
      if (fit.rigid(r, t)) {
        std::vector<double> residual(st.fixes.size());
        for (std::size_t i = 0; i < st.fixes.size(); ++i) {
          const Eigen::Vector3d antenna =
              st.nodes.at(st.fixes[i].node).pose() * st.fixes[i].antenna;
          residual[i] = (r * antenna + t - fix_enu[i]).norm();
        }
        std::vector<double> sorted = residual;
        std::nth_element(sorted.begin(),
                         sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() / 2),
                         sorted.end());
        const double gate = 3.0 * std::max(1.0, sorted[sorted.size() / 2]);
        PointFit trimmed;
        for (std::size_t i = 0; i < st.fixes.size(); ++i) {
          if (residual[i] > gate) continue;
          const Eigen::Vector3d antenna =
              st.nodes.at(st.fixes[i].node).pose() * st.fixes[i].antenna;
          trimmed.add(antenna, fix_enu[i], 1.0 / st.fixes[i].sigma.head<2>().squaredNorm());
        }
        if (trimmed.count() >= 3) trimmed.rigid(r, t);
        Eigen::Isometry3d move = Eigen::Isometry3d::Identity();
        move.linear() = r;
        move.translation() = t;
        for (auto& [id, n] : st.nodes) n.set(move * n.pose());
        st.aligned = true;
      }
    }
  }
  report.gnss_aligned = st.aligned;

  ceres::Problem::Options problem_options;
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(problem_options);
  ceres::EigenQuaternionManifold quaternion_manifold;
  for (auto& [id, n] : st.nodes) {
    problem.AddParameterBlock(n.p, 3);
    problem.AddParameterBlock(n.q, 4, &quaternion_manifold);
  }
  const bool scaled = st.aligned && options_.estimate_odometry_scale;
  for (const RelEdge& e : st.odometry) {
    Node& a = st.nodes.at(e.from);
    Node& b = st.nodes.at(e.to);
    if (scaled) {
      double* scale = &st.odometry_scale.try_emplace(a.session, 1.0).first->second;
      problem.AddResidualBlock(
          new ceres::AutoDiffCostFunction<ScaledRelativePoseCost, 6, 3, 4, 3, 4, 1>(
              new ScaledRelativePoseCost{{e.t, e.q, e.sqrt_information}}),
          nullptr, a.p, a.q, b.p, b.q, scale);
      continue;
    }
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<RelativePoseCost, 6, 3, 4, 3, 4>(
                                 new RelativePoseCost{e.t, e.q, e.sqrt_information}),
                             nullptr, a.p, a.q, b.p, b.q);
  }
  for (auto& [session, scale] : st.odometry_scale) {
    if (!problem.HasParameterBlock(&scale)) continue;
    problem.SetParameterLowerBound(&scale, 0, 1.0 - options_.max_odometry_scale_error);
    problem.SetParameterUpperBound(&scale, 0, 1.0 + options_.max_odometry_scale_error);
  }
  double mu = 1.0;
  GncLoss loop_loss(&mu, options_.loop_gate_chi2);
  GncLoss gnss_loss(&mu, options_.gnss_gate_chi2);
  std::vector<ceres::ResidualBlockId> loop_blocks, gnss_blocks;
  for (const RelEdge& e : st.loops) {
    Node& a = st.nodes.at(e.from);
    Node& b = st.nodes.at(e.to);
    loop_blocks.push_back(
        problem.AddResidualBlock(new ceres::AutoDiffCostFunction<RelativePoseCost, 6, 3, 4, 3, 4>(
                                     new RelativePoseCost{e.t, e.q, e.sqrt_information}),
                                 &loop_loss, a.p, a.q, b.p, b.q));
  }
  const bool use_gnss = st.aligned;
  if (use_gnss) {
    for (std::size_t i = 0; i < st.fixes.size(); ++i) {
      Node& n = st.nodes.at(st.fixes[i].node);
      const Eigen::Matrix3d whiten =
          gnss_sqrt_information(st.fixes[i].sigma, st.fixes[i].tie_covariance, n.pose().linear());
      gnss_blocks.push_back(
          problem.AddResidualBlock(new ceres::AutoDiffCostFunction<GnssCost, 3, 3, 4>(
                                       new GnssCost{fix_enu[i], whiten, st.fixes[i].antenna}),
                                   &gnss_loss, n.p, n.q));
    }
  }

  // The gauge without GNSS: the first node of each connected part held fixed.
  if (!use_gnss) {
    std::map<NodeId, NodeId> parent;
    for (const auto& [id, n] : st.nodes) parent[id] = id;
    const auto find = [&](NodeId x) {
      while (parent[x] != x) x = parent[x] = parent[parent[x]];
      return x;
    };
    const auto join = [&](NodeId a, NodeId b) {
      a = find(a);
      b = find(b);
      if (a != b) parent[std::max(a, b)] = std::min(a, b);
    };
    for (const RelEdge& e : st.odometry) join(e.from, e.to);
    for (const RelEdge& e : st.loops) join(e.from, e.to);
    for (auto& [id, n] : st.nodes) {
      if (find(id) == id) {
        problem.SetParameterBlockConstant(n.p);
        problem.SetParameterBlockConstant(n.q);
      }
    }
  }

  // Squared whitened residual of a block at the current estimate.
  const auto chi2 = [&](ceres::ResidualBlockId block) {
    double cost = 0.0;
    problem.EvaluateResidualBlock(block, false, &cost, nullptr, nullptr);
    return 2.0 * cost;  // Ceres cost is 1/2 |r|^2 (loss not applied here)
  };

  ceres::Solver::Options solver;
  solver.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  if (!ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE) &&
      !ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::EIGEN_SPARSE)) {
    solver.linear_solver_type = ceres::DENSE_QR;
  }
  solver.num_threads = std::max(1, options_.threads);
  solver.max_num_iterations = options_.solver_iterations;
  solver.minimizer_progress_to_stdout = false;
  solver.logging_type = ceres::SILENT;

  // GNC: mu from the largest residual relative to its gate.
  st.loop_rejected.resize(st.loops.size(), 0);
  st.gnss_rejected.resize(st.fixes.size(), 0);
  double worst = 0.0;
  for (std::size_t i = 0; i < loop_blocks.size(); ++i) {
    if (!st.loop_rejected[i])
      worst = std::max(worst, chi2(loop_blocks[i]) / options_.loop_gate_chi2);
  }
  for (std::size_t i = 0; i < gnss_blocks.size(); ++i) {
    if (!st.gnss_rejected[i])
      worst = std::max(worst, chi2(gnss_blocks[i]) / options_.gnss_gate_chi2);
  }
  mu = std::max(1.0, 2.0 * worst);
  // Reach mu = 1 within the step budget.
  const double factor =
      std::max(options_.gnc_factor, std::pow(mu, 1.0 / std::max(1, options_.gnc_max_steps - 1)));
  bool first = true;
  while (true) {
    ceres::Solver::Summary summary;
    ceres::Solve(solver, &problem, &summary);
    if (summary.termination_type == ceres::FAILURE) {
      report.reason = "ceres: " + summary.message;
      return finish();
    }
    if (first) report.initial_cost = summary.initial_cost;
    first = false;
    report.solver_iterations += static_cast<int>(summary.iterations.size());
    ++report.gnc_steps;
    if (mu <= 1.0 || report.gnc_steps >= options_.gnc_max_steps) break;
    mu = std::max(1.0, mu / factor);
  }

  // Decide, then the final solve without the rejected edges.
  for (std::size_t i = 0; i < loop_blocks.size(); ++i) {
    const double s = chi2(loop_blocks[i]);
    st.loop_rejected[i] = s > options_.loop_gate_chi2 ? 1 : 0;
    if (s > options_.loop_gate_chi2) {
      report.rejected_loops.push_back({i, st.loops[i].from, st.loops[i].to, s});
      problem.RemoveResidualBlock(loop_blocks[i]);
    }
  }
  for (std::size_t i = 0; i < gnss_blocks.size(); ++i) {
    const double s = chi2(gnss_blocks[i]);
    st.gnss_rejected[i] = s > options_.gnss_gate_chi2 ? 1 : 0;
    if (s > options_.gnss_gate_chi2) {
      report.rejected_gnss.push_back({i, st.fixes[i].node, st.fixes[i].node, s});
      problem.RemoveResidualBlock(gnss_blocks[i]);
    }
  }
  report.loops_used = loop_blocks.size() - report.rejected_loops.size();
  report.gnss_used = gnss_blocks.size() - report.rejected_gnss.size();
  if (!report.rejected_loops.empty() || !report.rejected_gnss.empty()) {
    solver.max_num_iterations = options_.final_iterations;
    ceres::Solver::Summary summary;
    ceres::Solve(solver, &problem, &summary);
    report.solver_iterations += static_cast<int>(summary.iterations.size());
    report.final_cost = summary.final_cost;
  } else {
    double cost = 0.0;
    problem.Evaluate(ceres::Problem::EvaluateOptions(), &cost, nullptr, nullptr, nullptr);
    report.final_cost = cost;
  }

  for (auto& [id, n] : st.nodes) {
    const Eigen::Isometry3d now = n.pose();
    const Eigen::Isometry3d delta = n.last.inverse() * now;
    if (delta.translation().norm() > options_.moved_m ||
        rotation_deg(delta.linear()) > options_.moved_deg) {
      report.moved.push_back(id);
    }
    n.last = now;
  }
  report.ok = true;
  return finish();
}

}  // namespace waymark::graph
