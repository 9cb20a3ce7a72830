#include "registration/register.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>

#include "common/enum_names.hpp"
#include "common/error.hpp"
#include "registration/alignment.hpp"
#include "registration/bev.hpp"
#include "registration/pcl_methods.hpp"
#include "registration/plane_icp.hpp"
#include "registration/point_grid.hpp"
#include "registration/rigid.hpp"

namespace waymark::registration {

namespace {

constexpr EnumNames<Method, 6> kMethodNames{{{{Method::kAuto, "auto"},
                                              {Method::kLink3d, "link3d"},
                                              {Method::kBev, "bev"},
                                              {Method::kFpfh, "fpfh"},
                                              {Method::kIcp, "icp"},
                                              {Method::kGicp, "gicp"}}}};

}  // namespace

const char* method_name(Method method) {
  return kMethodNames.to_name(method, "auto").data();
}

std::optional<Method> method_from_name(std::string_view name) {
  return kMethodNames.from_name(name);
}

namespace {

using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

Eigen::Matrix4d translation(const Eigen::Vector3d& t) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topRightCorner<3, 1>() = t;
  return m;
}

std::string fixed(double value, int decimals) {
  char buffer[48];
  std::snprintf(buffer, sizeof(buffer), "%.*f", decimals, value);
  return buffer;
}

std::string scientific(double value) {
  char buffer[48];
  std::snprintf(buffer, sizeof(buffer), "%.2g", value);
  return buffer;
}

// Typical size of a cloud: median distance of its points from their
// coordinate-wise median (robust to a few far returns), on a sparse sample.
double typical_extent(const PointCloud& cloud) {
  const std::size_t stride = std::max<std::size_t>(1, cloud.size() / 4000);
  std::vector<float> xs, ys, zs;
  for (std::size_t i = 0; i < cloud.size(); i += stride) {
    if (!cloud.xyz[i].allFinite()) continue;
    xs.push_back(cloud.xyz[i].x());
    ys.push_back(cloud.xyz[i].y());
    zs.push_back(cloud.xyz[i].z());
  }
  if (xs.empty()) return 0.0;
  const auto median = [](std::vector<float> v) {
    auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
    std::nth_element(v.begin(), mid, v.end());
    return *mid;
  };
  const Eigen::Vector3f centre(median(xs), median(ys), median(zs));
  std::vector<float> distances(xs.size());
  for (std::size_t k = 0; k < xs.size(); ++k) {
    distances[k] = (Eigen::Vector3f(xs[k], ys[k], zs[k]) - centre).norm();
  }
  return median(distances);
}

// Scales, in voxels (RegisterOptions::voxel_m), tuned on the KITTI and
// HDL-32 pairs: normals from a 4-voxel radius, ICP and the check on one
// sample per 5-voxel cube, ICP from 5 voxels down to 1.5, inliers within 1.5,
// FPFH on 5-voxel downsampling.
constexpr double kNormalVoxels = 4.0;
constexpr double kSampleVoxels = 5.0;
constexpr double kIcpFirstVoxels = 5.0;
constexpr double kIcpLastVoxels = 1.5;
constexpr double kInlierVoxels = 1.5;
constexpr double kFpfhVoxels = 5.0;

// Both clouds in their own relative frames (cloud.xyz), with the structures
// every method shares: thinned grids, the source samples, frame changes.
struct Workspace {
  Workspace(const PointCloud& s, const PointCloud& t, const RegisterOptions& options)
      : source(s), target(t) {
    voxel = options.voxel_m > 0.0
                ? options.voxel_m
                : std::clamp(0.02 * std::max(typical_extent(s), typical_extent(t)), 0.02, 1.0);
    PointGridOptions grid;
    grid.voxel_m = static_cast<float>(voxel);
    grid.normal_radius_m = static_cast<float>(kNormalVoxels * voxel);
    source_grid = PointGrid(s.xyz, grid);
    target_grid = PointGrid(t.xyz, grid);
    samples = source_grid.sample(static_cast<float>(kSampleVoxels * voxel));
    sample_points.reserve(samples.size());
    for (std::uint32_t i : samples) sample_points.push_back(source_grid.point(i));
  }

  // T_target_source between absolute frames <-> between the relative frames.
  Eigen::Matrix4d to_work(const Eigen::Matrix4d& absolute) const {
    return translation(-target.origin) * absolute * translation(source.origin);
  }
  Eigen::Matrix4d to_absolute(const Eigen::Matrix4d& work) const {
    return translation(target.origin) * work * translation(-source.origin);
  }

  const PointCloud& source;
  const PointCloud& target;
  double voxel = 0.2;
  PointGrid source_grid;
  PointGrid target_grid;
  std::vector<std::uint32_t> samples;
  std::vector<Eigen::Vector3f> sample_points;
};

// A pose in the working frames plus how it was found.
struct Candidate {
  bool found = false;
  Eigen::Matrix4d transform = Eigen::Matrix4d::Identity();
  std::string method;
  std::string problem;
};

// The refinement's ICP, the same both ways (forward and the reverse check)
// so that the two directions are comparable.
PlaneIcpOptions refinement_icp(double voxel) {
  PlaneIcpOptions icp;
  icp.max_correspondence_m = static_cast<float>(kIcpFirstVoxels * voxel);
  icp.min_correspondence_m = static_cast<float>(kIcpLastVoxels * voxel);
  // Settled once a step moves less than half a percent of a voxel and 0.006
  // degrees: finer steps are correspondence noise (they wander, not converge).
  icp.translation_epsilon_m = 0.005 * voxel;
  icp.rotation_epsilon_rad = 1e-4;
  icp.max_iterations = 30;
  return icp;
}

Eigen::Matrix4d refine(const Workspace& ws, const Eigen::Matrix4d& start, RegisterResult& result) {
  const auto t0 = Clock::now();
  const PlaneIcpOptions icp = refinement_icp(ws.voxel);
  const PlaneIcpResult refined = plane_icp(ws.sample_points, ws.target_grid, start, icp);
  result.refine_ms += ms_since(t0);
  result.refine_iterations += refined.iterations;
  return refined.degenerate ? start : refined.transform;
}

// Fills the result from the alignment check of a working-frame pose, with
// `min_fitness` as the fitness floor.
void judge(const Workspace& ws, const Candidate& candidate, const RegisterOptions& options,
           double min_fitness, RegisterResult& result) {
  AlignmentCheckOptions check;
  check.inlier_distance_m = static_cast<float>(kInlierVoxels * ws.voxel);
  const AlignmentQuality q =
      check_alignment(ws.source_grid, ws.samples, ws.target_grid, candidate.transform, check);
  result.transform = ws.to_absolute(candidate.transform);
  result.method = candidate.method;
  result.fitness = q.fitness;
  result.overlap = q.overlap;
  result.rmse_m = q.rmse_m;
  result.inliers = q.inliers;
  result.samples = q.samples;
  result.constraint = q.constraint;
  for (int k = 0; k < 2; ++k) {
    result.axis_fitness[k] = q.axis_fitness[k];
    result.axis_samples[k] = q.axis_samples[k];
  }
  result.converged = false;
  if (!candidate.found) {
    result.reason = candidate.problem;
  } else if (std::min(q.axis_samples[0], q.axis_samples[1]) < options.min_structure_samples) {
    result.reason = "not enough structure to align: " + std::to_string(q.axis_samples[0]) +
                    " and " + std::to_string(q.axis_samples[1]) +
                    " samples off the dominant plane along its two axes (need " +
                    std::to_string(options.min_structure_samples) +
                    " each); the clouds are flat, featureless or a single wall";
  } else if (q.constraint < options.min_constraint) {
    result.reason = "the matched surfaces leave the pose unconstrained (constraint " +
                    scientific(q.constraint) + " < " + scientific(options.min_constraint) +
                    "): flat, one wall or a corridor";
  } else if (q.fitness < min_fitness) {
    result.reason = "low fitness " + fixed(q.fitness, 3) + " < " + fixed(min_fitness, 3) +
                    ": the clouds do not overlap at this pose";
  } else {
    result.converged = true;
    result.reason.clear();
  }
}

std::vector<Eigen::Vector3f> to_work_points(const std::vector<Eigen::Vector3f>& absolute,
                                            const Eigen::Vector3d& origin) {
  std::vector<Eigen::Vector3f> out(absolute.size());
  const Eigen::Vector3f o = origin.cast<float>();
  for (std::size_t i = 0; i < absolute.size(); ++i) out[i] = absolute[i] - o;
  return out;
}

// LinK3D: keypoint matches -> RANSAC -> re-fit with the matched edge points
// of the inlier keypoints, shrinking the inlier distance.
Candidate link3d_candidate(const Workspace& ws, const features::Link3dFeatures& src,
                           const features::Link3dFeatures& tgt, const RegisterOptions& options,
                           RegisterResult& result) {
  Candidate c;
  c.method = "link3d";
  auto t0 = Clock::now();
  const std::vector<features::KeypointMatch> matches = match_link3d(src, tgt, options.link3d);
  result.matching_ms += ms_since(t0);
  result.keypoint_matches = matches.size();
  if (matches.size() < 3) {
    c.problem = "too few LinK3D matches (" + std::to_string(matches.size()) + " from " +
                std::to_string(src.keypoints.size()) + " and " +
                std::to_string(tgt.keypoints.size()) + " keypoints)";
    return c;
  }
  t0 = Clock::now();
  const std::vector<Eigen::Vector3f> src_kp = to_work_points(src.keypoints, ws.source.origin);
  const std::vector<Eigen::Vector3f> tgt_kp = to_work_points(tgt.keypoints, ws.target.origin);
  std::vector<Eigen::Vector3f> ms, mt;
  for (const auto& m : matches) {
    ms.push_back(src_kp[m.source]);
    mt.push_back(tgt_kp[m.target]);
  }
  RansacOptions ransac;
  ransac.inlier_threshold_m = options.ransac_threshold_m;
  ransac.length_tolerance_m = options.ransac_threshold_m;
  ransac.max_iterations = options.ransac_iterations;
  ransac.seed = options.seed;
  const RansacResult consensus = ransac_rigid(ms, mt, ransac);
  result.ransac_inliers = consensus.inliers.size();
  if (!consensus.found) {
    result.ransac_ms += ms_since(t0);
    c.problem = "RANSAC found no consistent LinK3D matches (" + std::to_string(matches.size()) +
                " matches)";
    return c;
  }
  std::vector<features::KeypointMatch> kept;
  for (std::uint32_t i : consensus.inliers) kept.push_back(matches[i]);
  const std::vector<features::PointPair> edges = match_ring_edges(src, tgt, kept);
  result.edge_pairs = edges.size();
  std::vector<Eigen::Vector3f> ps, pt;
  for (std::uint32_t i : consensus.inliers) {
    ps.push_back(ms[i]);
    pt.push_back(mt[i]);
  }
  const Eigen::Vector3f so = ws.source.origin.cast<float>();
  const Eigen::Vector3f to = ws.target.origin.cast<float>();
  for (const auto& e : edges) {
    ps.push_back(e.source - so);
    pt.push_back(e.target - to);
  }
  Eigen::Matrix4d pose = consensus.transform;
  for (double threshold : {options.ransac_threshold_m, 0.7 * options.ransac_threshold_m,
                           0.5 * options.ransac_threshold_m}) {
    const std::vector<std::uint32_t> inliers = inliers_of(ps, pt, pose, threshold);
    Eigen::Matrix4d refit = pose;
    if (inliers.size() < 3 || !kabsch(ps, pt, &inliers, refit)) break;
    pose = refit;
  }
  result.ransac_ms += ms_since(t0);
  c.found = true;
  c.transform = pose;
  return c;
}

FpfhOptions fpfh_options(const Workspace& ws, const RegisterOptions& options) {
  FpfhOptions fpfh;
  fpfh.voxel_m = options.fpfh_voxel_m > 0.0 ? options.fpfh_voxel_m : kFpfhVoxels * ws.voxel;
  fpfh.iterations = options.fpfh_iterations;
  fpfh.threads = options.threads;
  fpfh.seed = options.seed;
  return fpfh;
}

// FPFH (PCL) correspondences -> RANSAC (Kabsch) as for LinK3D keypoints,
// with distances in FPFH voxels.
Candidate fpfh_candidate(const Workspace& ws, const RegisterOptions& options,
                         RegisterResult& result) {
  Candidate c;
  c.method = "fpfh";
  auto t0 = Clock::now();
  const FpfhOptions fpfh = fpfh_options(ws, options);
  const FeatureMatches matches = pcl_fpfh_matches(ws.source.xyz, ws.target.xyz, fpfh);
  result.features_ms += ms_since(t0);
  result.keypoint_matches = matches.source.size();
  result.source_keypoints = matches.source_points;
  result.target_keypoints = matches.target_points;
  t0 = Clock::now();
  RansacOptions ransac;
  ransac.inlier_threshold_m = 1.5 * fpfh.voxel_m;
  ransac.length_tolerance_m = 1.5 * fpfh.voxel_m;
  ransac.max_iterations = options.fpfh_iterations;
  ransac.seed = options.seed;
  const RansacResult consensus = ransac_rigid(matches.source, matches.target, ransac);
  result.ransac_ms += ms_since(t0);
  result.ransac_inliers = consensus.inliers.size();
  c.found = consensus.found && consensus.inliers.size() >= 6;
  c.transform = consensus.transform;
  if (!c.found) {
    c.problem = "RANSAC found no consistent FPFH matches (" +
                std::to_string(matches.source.size()) + " matches)";
  }
  return c;
}

Candidate pcl_local_candidate(const Workspace& ws, const Eigen::Matrix4d& start, bool generalized,
                              RegisterResult& result) {
  Candidate c;
  c.method = generalized ? "gicp" : "icp";
  const auto t0 = Clock::now();
  PclIcpOptions icp;
  icp.voxel_m = 2.5 * ws.voxel;
  icp.max_correspondence_m = 5.0 * ws.voxel;
  icp.generalized = generalized;
  const PclOutcome outcome = pcl_icp(ws.source.xyz, ws.target.xyz, start, icp);
  result.refine_ms += ms_since(t0);
  c.found = outcome.ok;
  c.transform = outcome.ok ? outcome.transform : start;
  c.problem = outcome.problem;
  return c;
}

// Point-to-plane refinement is biased where one cloud samples a surface
// sparsely (16-beam ground rings metres apart hold roll and pitch weakly), and
// the bias follows which cloud supplies the planes. So a converged pose is
// refined again the other way round (target samples onto source planes): the
// two must agree (a pose they disagree on is refused, not returned as
// converged). Where they agree their midpoint is kept, as it draws on the
// planes of both clouds.
struct ReverseCheck {
  bool solved = false;  // the reverse refinement had enough correspondences
  bool agree = false;
  double rotation_deg = 0.0;
  double translation_m = 0.0;
  Eigen::Matrix4d midpoint = Eigen::Matrix4d::Identity();
};

Eigen::Matrix4d halfway(const Eigen::Matrix4d& a, const Eigen::Matrix4d& b) {
  const Eigen::Matrix4d delta = a.inverse() * b;
  const Eigen::AngleAxisd turn(Eigen::Matrix3d(delta.topLeftCorner<3, 3>()));
  Eigen::Matrix4d half = Eigen::Matrix4d::Identity();
  half.topLeftCorner<3, 3>() =
      Eigen::AngleAxisd(0.5 * turn.angle(), turn.axis()).toRotationMatrix();
  half.topRightCorner<3, 1>() = 0.5 * delta.topRightCorner<3, 1>();
  return a * half;
}

// Largest disagreement still taken as one answer: half the success bar the
// benchmarks hold registration to (1 degree, 0.2 m), so that each direction
// alone is within it.
constexpr double kMaxDisagreementDeg = 0.5;
constexpr double kMaxDisagreementVoxels = 0.5;

ReverseCheck reverse_check(const Workspace& ws, const Eigen::Matrix4d& forward,
                           RegisterResult& result) {
  const auto t0 = Clock::now();
  std::vector<Eigen::Vector3f> target_samples;
  for (std::uint32_t i : ws.target_grid.sample(static_cast<float>(kSampleVoxels * ws.voxel))) {
    target_samples.push_back(ws.target_grid.point(i));
  }
  const PlaneIcpOptions icp = refinement_icp(ws.voxel);
  const PlaneIcpResult back = plane_icp(target_samples, ws.source_grid, forward.inverse(), icp);
  result.refine_ms += ms_since(t0);
  result.refine_iterations += back.iterations;
  ReverseCheck check;
  if (back.degenerate) return check;
  check.solved = true;
  const Eigen::Matrix4d backward = back.transform.inverse();
  const Eigen::Matrix4d delta = forward.inverse() * backward;
  const double c = std::clamp((delta.topLeftCorner<3, 3>().trace() - 1.0) / 2.0, -1.0, 1.0);
  check.rotation_deg = std::acos(c) * 180.0 / M_PI;
  check.translation_m = delta.topRightCorner<3, 1>().norm();
  check.agree = check.rotation_deg <= kMaxDisagreementDeg &&
                check.translation_m <= kMaxDisagreementVoxels * ws.voxel;
  check.midpoint = halfway(forward, backward);
  return check;
}

// Judges a refined candidate; a converged one must also pass the reverse check.
void judge_refined(const Workspace& ws, Candidate candidate, const RegisterOptions& options,
                   RegisterResult& result, std::optional<double> two_way_floor = std::nullopt) {
  // The lower floor is only reached through the reverse check below.
  const double floor =
      std::min(options.min_fitness, two_way_floor.value_or(options.min_fitness_two_way));
  judge(ws, candidate, options, floor, result);
  if (!result.converged) return;
  const ReverseCheck check = reverse_check(ws, candidate.transform, result);
  if (!check.solved) {
    result.converged = false;
    result.reason = "inconsistent refinement: target->source found too few correspondences";
    return;
  }
  if (!check.agree) {
    result.converged = false;
    result.reason = "inconsistent refinement: source->target and target->source disagree by " +
                    fixed(check.rotation_deg, 2) + " deg and " + fixed(check.translation_m, 2) +
                    " m (sparse surfaces, such as 16-beam ground rings, hold the pose weakly)";
    return;
  }
  candidate.transform = check.midpoint;
  const RegisterResult forward = result;
  judge(ws, candidate, options, floor, result);
  if (!result.converged) result = forward;  // keep the forward pose if the midpoint fails
}

// Runs a global candidate through refinement and the check.
RegisterResult finish_global(const Workspace& ws, Candidate candidate,
                             const RegisterOptions& options, RegisterResult result) {
  if (candidate.found) {
    result.has_coarse = true;
    result.coarse_transform = ws.to_absolute(candidate.transform);
    candidate.transform = refine(ws, candidate.transform, result);
    judge_refined(ws, std::move(candidate), options, result);
    return result;
  }
  judge(ws, candidate, options, options.min_fitness, result);
  return result;
}

void add_note(RegisterResult& result, const std::string& note) {
  if (!result.notes.empty()) result.notes += "; ";
  result.notes += note;
}

// The better of two attempts: a converged one, else the higher fitness.
RegisterResult better(RegisterResult a, RegisterResult b) {
  if (a.converged != b.converged) return a.converged ? a : b;
  return a.fitness >= b.fitness ? a : b;
}

RegisterResult run_link3d(const Workspace& ws, const RegisterOptions& options,
                          RegisterResult result, bool* sensor_frames) {
  const auto t0 = Clock::now();
  const features::Link3dFeatures src = features::extract_link3d(ws.source, options.link3d);
  const features::Link3dFeatures tgt = features::extract_link3d(ws.target, options.link3d);
  result.features_ms += ms_since(t0);
  result.source_keypoints = src.keypoints.size();
  result.target_keypoints = tgt.keypoints.size();
  const bool both = src.sensor_frame && tgt.sensor_frame;
  if (sensor_frames) *sensor_frames = both;
  if (!src.sensor_frame) add_note(result, "source not a sensor-frame scan: " + src.problem);
  if (!tgt.sensor_frame) add_note(result, "target not a sensor-frame scan: " + tgt.problem);
  if (!both && sensor_frames) return result;  // auto moves on without matching
  Candidate candidate = link3d_candidate(ws, src, tgt, options, result);
  return finish_global(ws, std::move(candidate), options, std::move(result));
}

// Wide point-to-plane ICP from a BEV pose: half-metre cells and one-degree
// yaw bins leave up to a metre and a couple of degrees (more at 40 m range),
// beyond refine()'s first stage. Wide searches are costly, so this stage
// runs on every other sample and only until the pose is within refine()'s reach.
constexpr double kBevIcpFirstVoxels = 10.0;

Eigen::Matrix4d pull_in(const Workspace& ws, const Eigen::Matrix4d& start, RegisterResult& result) {
  const auto t0 = Clock::now();
  std::vector<Eigen::Vector3f> half;
  half.reserve(ws.sample_points.size() / 2 + 1);
  for (std::size_t i = 0; i < ws.sample_points.size(); i += 2) half.push_back(ws.sample_points[i]);
  PlaneIcpOptions icp;
  icp.max_correspondence_m = static_cast<float>(kBevIcpFirstVoxels * ws.voxel);
  icp.min_correspondence_m = static_cast<float>(kIcpFirstVoxels * ws.voxel);
  icp.translation_epsilon_m = 0.05 * ws.voxel;
  icp.rotation_epsilon_rad = 1e-3;
  icp.max_iterations = 10;
  const PlaneIcpResult pulled = plane_icp(half, ws.target_grid, start, icp);
  result.refine_ms += ms_since(t0);
  result.refine_iterations += pulled.iterations;
  return pulled.degenerate ? start : pulled.transform;
}

// BEV distances are set for street scans (0.2 m working voxel); other scales
// keep the same sizes in voxels.
BevOptions scaled_bev(const Workspace& ws, const RegisterOptions& options) {
  BevOptions bev = options.bev;
  const float scale = static_cast<float>(ws.voxel / 0.2);
  bev.cell_m *= scale;
  bev.crop_m *= scale;
  bev.max_shift_m *= scale;
  return bev;
}

// Stage timings and keypoint counts go on from one attempt to the next, so
// the result auto returns accounts for everything it ran.
void carry_costs(const RegisterResult& from, RegisterResult& to) {
  to.features_ms = from.features_ms;
  to.matching_ms = from.matching_ms;
  to.ransac_ms = from.ransac_ms;
  to.refine_ms = from.refine_ms;
  to.refine_iterations = from.refine_iterations;
  to.notes = from.notes;
}

constexpr double kBevSharpnessShare = 0.6;

// Every BEV candidate (sharpest first) is pulled in, refined and judged; the
// converged one with the highest fitness is kept (a wrong yaw that happens to
// pass scores below the right one, which lines up more structure).
RegisterResult run_bev(const Workspace& ws, const RegisterOptions& options, RegisterResult base) {
  auto t0 = Clock::now();
  const std::vector<std::uint32_t> target_samples =
      ws.target_grid.sample(static_cast<float>(kSampleVoxels * ws.voxel));
  const std::vector<BevCandidate> found = bev_candidates(ws.source_grid, ws.samples, ws.target_grid,
                                                         target_samples, scaled_bev(ws, options));
  base.features_ms += ms_since(t0);
  if (found.empty()) {
    Candidate none;
    none.method = "bev";
    none.problem = "no vertical structure (walls, poles) for a bird's-eye view";
    judge(ws, none, options, options.min_fitness, base);
    return base;
  }
  const double runner_up = found.size() > 1 ? found[1].sharpness : 0.0;
  RegisterResult running = base;
  RegisterResult best;
  bool have = false;
  for (const BevCandidate& bev : found) {
    const bool sure = &bev == &found.front() && bev.sharpness >= options.bev_sure_sharpness &&
                      bev.sharpness >= options.bev_sure_ratio * runner_up;
    // A correlation peak much flatter than the sharpest is a side lobe or a
    // repeated facade: not worth a refinement, and a chance for a wrong pose
    // to pass where the right one (the sharp peak) was refused.
    if (bev.sharpness < kBevSharpnessShare * found.front().sharpness) continue;
    RegisterResult attempt = running;
    Candidate c;
    c.found = true;
    c.method = "bev";
    attempt.has_coarse = true;
    attempt.coarse_transform = ws.to_absolute(bev.transform);
    c.transform = refine(ws, pull_in(ws, bev.transform, attempt), attempt);
    // Without a sure peak the rasters vouch for nothing: a straight street
    // turned by 180 degrees and shifted passed the two-way check at 0.186 on
    // the bench (sharpness 10.1), so such a pose is held to min_fitness.
    judge_refined(ws, c, options, attempt,
                  sure ? std::min(options.min_fitness_bev_sure, options.min_fitness_two_way)
                       : options.min_fitness);
    add_note(attempt, std::string(sure ? "sure " : "") + "bev yaw " +
                          fixed(bev.yaw_rad * 180.0 / M_PI, 1) + " sharpness " +
                          fixed(bev.sharpness, 1) + " fitness " + fixed(attempt.fitness, 3) +
                          (attempt.converged ? " passed" : " refused: " + attempt.reason));
    carry_costs(attempt, running);
    best = have ? better(best, attempt) : attempt;
    have = true;
  }
  carry_costs(running, best);
  return best;
}

// auto without a guess: link3d, then bev, then fpfh, each only when the
// previous one is refused; the first converged result wins, else the best.
RegisterResult run_global(const Workspace& ws, const RegisterOptions& options,
                          RegisterResult base) {
  bool sensor_frames = false;
  RegisterResult link3d = run_link3d(ws, options, base, &sensor_frames);
  if (sensor_frames && link3d.converged) return link3d;
  RegisterResult next = base;
  carry_costs(link3d, next);
  next.source_keypoints = link3d.source_keypoints;
  next.target_keypoints = link3d.target_keypoints;
  if (sensor_frames) add_note(next, "link3d failed: " + link3d.reason);
  std::optional<RegisterResult> best;
  if (sensor_frames) best = link3d;
  if (options.auto_bev) {
    RegisterResult bev = run_bev(ws, options, next);
    if (bev.converged) return bev;
    carry_costs(bev, next);
    add_note(next, "bev failed: " + bev.reason);
    best = best ? better(*best, bev) : bev;
  }
  Candidate candidate = fpfh_candidate(ws, options, next);
  RegisterResult fpfh = finish_global(ws, std::move(candidate), options, next);
  if (!best) return fpfh;
  RegisterResult chosen = better(*best, fpfh);
  carry_costs(fpfh, chosen);
  return chosen;
}

}  // namespace

RegisterResult evaluate_registration(const PointCloud& source, const PointCloud& target,
                                     const Eigen::Matrix4d& transform,
                                     const RegisterOptions& options) {
  const auto start = Clock::now();
  const Workspace ws(source, target, options);
  RegisterResult result;
  result.voxel_m = ws.voxel;
  Candidate given;
  given.found = true;
  given.method = "given";
  given.transform = ws.to_work(transform);
  judge(ws, given, options, options.min_fitness, result);
  result.ms = ms_since(start);
  return result;
}

RegisterResult register_clouds(const PointCloud& source, const PointCloud& target,
                               const RegisterOptions& options) {
  const auto start = Clock::now();
  if (source.empty()) throw InputError("register", "the source cloud has no points");
  if (target.empty()) throw InputError("register", "the target cloud has no points");
  if (options.initial && !options.initial->allFinite()) {
    throw InputError("register", "the initial transform has non-finite entries");
  }
  const Workspace ws(source, target, options);
  RegisterResult base;
  base.voxel_m = ws.voxel;
  const Eigen::Matrix4d initial = ws.to_work(options.initial.value_or(Eigen::Matrix4d::Identity()));

  RegisterResult result;
  switch (options.method) {
    case Method::kLink3d:
      result = run_link3d(ws, options, base, nullptr);
      break;
    case Method::kBev:
      result = run_bev(ws, options, base);
      break;
    case Method::kFpfh: {
      Candidate candidate = fpfh_candidate(ws, options, base);
      result = finish_global(ws, std::move(candidate), options, base);
      break;
    }
    case Method::kIcp:
    case Method::kGicp: {
      const Candidate c = pcl_local_candidate(ws, initial, options.method == Method::kGicp, base);
      result = base;
      judge(ws, c, options, options.min_fitness, result);
      break;
    }
    case Method::kAuto: {
      if (options.initial) {
        Candidate local;
        local.found = true;
        local.method = "icp-plane";
        local.transform = refine(ws, initial, base);
        result = base;
        judge_refined(ws, local, options, result);
        if (result.converged || !options.allow_global_fallback) break;
        RegisterResult global = base;
        global.refine_ms = result.refine_ms;
        add_note(global, "refinement from the initial guess failed: " + result.reason);
        result = better(result, run_global(ws, options, global));
      } else {
        result = run_global(ws, options, base);
      }
      break;
    }
  }
  result.ms = ms_since(start);
  return result;
}

}  // namespace waymark::registration
