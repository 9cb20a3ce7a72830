#include "aerial/align_aerial.hpp"

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <sstream>

#include "aerial/align_common.hpp"
#include "aerial/fpfh.hpp"
#include "aerial/refine.hpp"
#include "aerial/similarity_ransac.hpp"
#include "aerial/surface_refine.hpp"
#include "aerial/tin_refine.hpp"
#include "common/enum_names.hpp"

namespace waymark::aerial {

namespace {

using namespace detail;

LocalCloud to_local(const PointCloud& cloud) {
  LocalCloud local;
  local.points.reserve(cloud.size());
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  for (const Eigen::Vector3f& p : cloud.xyz) {
    if (!p.allFinite()) continue;
    local.points.push_back(p.cast<double>());
    sum += local.points.back();
  }
  if (local.points.empty()) return local;
  const Eigen::Vector3d mean_offset = sum / static_cast<double>(local.points.size());
  for (auto& p : local.points) p -= mean_offset;
  local.centre = cloud.origin + mean_offset;
  return local;
}

SimilarityRansacOptions ransac_options(const AerialOptions& options, double threshold,
                                       int sample_size) {
  SimilarityRansacOptions ro;
  ro.sample_size = sample_size;
  ro.inlier_threshold = threshold;
  ro.max_iterations = options.ransac_iterations;
  ro.min_scale = options.min_scale;
  ro.max_scale = options.max_scale;
  ro.max_tilt_rad = options.max_tilt_deg * M_PI / 180.0;
  ro.seed = options.seed;
  return ro;
}

// What the coarse stage hands on: both surfaces (for the checks) and the
// chosen similarity between the local frames.
struct Coarse {
  bool ok = false;
  Similarity model;
  double inlier_rms = 0.0;
  HeightMapFeatures source, target;
};

// Picks among the RANSAC's distinct hypotheses the one whose surfaces agree
// best: feature consensus alone can be fooled by repeated structure or by
// chance, the dense comparison rarely.
void choose_hypothesis(const SimilarityRansacResult& ransac, const std::vector<PointPair>& pairs,
                       const AerialOptions& options, const std::string& what, Coarse& coarse,
                       AerialResult& result) {
  result.matches = ransac.found ? static_cast<std::size_t>(ransac.score) : 0;
  if (!ransac.found || ransac.score < options.min_inliers) {
    result.reason = "only " + std::to_string(result.matches) + " of " +
                    std::to_string(pairs.size()) + " " + what + " agree on a similarity (need " +
                    std::to_string(options.min_inliers) + "): no overlap or too little structure";
    return;
  }
  double best = -1.0;
  for (const Hypothesis& h : ransac.alternatives) {
    if (h.score < options.min_inliers) continue;
    std::size_t overlap = 0;
    const double r = surface_correlation(coarse.source, coarse.target, h.model, overlap);
    if (r <= best) continue;
    if (!options.verify_surfaces && best > -1.0) break;  // the consensus order decides
    best = r;
    coarse.model = h.model;
    result.matches = static_cast<std::size_t>(h.score);
    double sum = 0.0;
    for (int i : h.inliers) {
      const PointPair& p = pairs[static_cast<std::size_t>(i)];
      sum += (h.model.apply(p.source) - p.target).squaredNorm();
    }
    coarse.inlier_rms =
        std::sqrt(sum / static_cast<double>(std::max<std::size_t>(1, h.inliers.size())));
  }
  result.coarse_correlation = std::max(best, 0.0);
  if (options.verify_surfaces && best < options.min_correlation) {
    result.reason = "no hypothesis makes the surfaces agree (best correlation " +
                    number(std::max(best, 0.0)) + "): no overlap or too little structure";
    return;
  }
  coarse.ok = true;
}

// Height-map path: keypoints, descriptors, bidirectional candidates, RANSAC
// with gravity-aligned two-pair samples.
Coarse coarse_height_map(const LocalCloud& source, const LocalCloud& target,
                         const AerialOptions& options, AerialResult& result) {
  Coarse coarse;
  coarse.source = extract_features(source.points, options.features);
  coarse.target = extract_features(target.points, options.features);
  const HeightMapFeatures& fs = coarse.source;
  const HeightMapFeatures& ft = coarse.target;
  result.source_cell = fs.map.cell;
  result.target_cell = ft.map.cell;
  result.source_keypoints = fs.keypoints.size();
  result.target_keypoints = ft.keypoints.size();
  if (fs.keypoints.size() < 3 || ft.keypoints.size() < 3) {
    result.reason = "too few height-map keypoints (source " + std::to_string(fs.keypoints.size()) +
                    ", target " + std::to_string(ft.keypoints.size()) +
                    "): the area is flat or featureless";
    return coarse;
  }
  const std::vector<Match> matches =
      match_candidates(fs.descriptors, ft.descriptors, options.candidates_per_keypoint);
  result.candidate_matches = matches.size();
  std::vector<PointPair> pairs;
  pairs.reserve(matches.size());
  for (const Match& m : matches) {
    const auto i = static_cast<std::size_t>(m.source), j = static_cast<std::size_t>(m.target);
    PointPair p;
    p.source = fs.position(i);
    p.target = ft.position(j);
    p.source_key = m.source;
    p.target_key = m.target;
    p.tolerance = options.scale_tolerance * ft.scale(j);  // large blobs sit less precisely
    p.scale_hint = ft.scale(j) / fs.scale(i);
    pairs.push_back(p);
  }
  const SimilarityRansacResult ransac =
      ransac_similarity(pairs, ransac_options(options, options.inlier_cells * ft.map.cell, 2));
  choose_hypothesis(ransac, pairs, options, "keypoint matches", coarse, result);
  return coarse;
}

// 3D path: FPFH matches, the same RANSAC (three-pair samples: FPFH needs no
// gravity) and the same checks.
Coarse coarse_fpfh(const LocalCloud& source, const LocalCloud& target, const AerialOptions& options,
                   AerialResult& result) {
  Coarse coarse;
  coarse.source = build_surface(source.points, options.features);
  coarse.target = build_surface(target.points, options.features);
  const PointMatches pm =
      fpfh_matches(source.points, coarse.source.spacing, target.points, coarse.target.spacing);
  result.source_cell = pm.source_voxel;
  result.target_cell = pm.target_voxel;
  result.source_keypoints = pm.source_keypoints;
  result.target_keypoints = pm.target_keypoints;
  result.candidate_matches = pm.source.size();
  std::vector<PointPair> pairs(pm.source.size());
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    pairs[i].source = pm.source[i];
    pairs[i].target = pm.target[i];
  }
  const SimilarityRansacResult ransac =
      ransac_similarity(pairs, ransac_options(options, 1.5 * pm.target_voxel, 3));
  choose_hypothesis(ransac, pairs, options, "FPFH matches", coarse, result);
  return coarse;
}

// The caller's estimate in place of the coarse stage (see AerialOptions::initial).
Coarse coarse_given(const LocalCloud& source, const LocalCloud& target,
                    const AerialOptions& options, AerialResult& result) {
  Coarse coarse;
  coarse.source = build_surface(source.points, options.features);
  coarse.target = build_surface(target.points, options.features);
  result.source_cell = coarse.source.map.cell;
  result.target_cell = coarse.target.map.cell;
  const Eigen::Matrix4d& m = *options.initial;
  Similarity absolute;
  absolute.scale = std::cbrt(m.topLeftCorner<3, 3>().determinant());
  if (!(absolute.scale > 0.0)) {
    result.reason = "the initial transform is not a similarity";
    return coarse;
  }
  absolute.rotation = m.topLeftCorner<3, 3>() / absolute.scale;
  absolute.translation = m.topRightCorner<3, 1>();
  // Between the local frames: p_t - c_t = s R (p_s - c_s) + (s R c_s + t - c_t).
  coarse.model = absolute;
  coarse.model.translation =
      absolute.translation + absolute.scale * (absolute.rotation * source.centre) - target.centre;
  coarse.ok = true;
  return coarse;
}

// The TIN stage for sparse clouds (AerialOptions::tin_stage): replaces the
// model only when it solved and stayed near it, within two point spacings
// at the source centroid (the local frames' origin) as well: it refines,
// it does not search.
void refine_on_tin(const LocalCloud& source, const LocalCloud& target, double target_spacing,
                   const AerialOptions& options, Similarity& model, AerialResult& result) {
  if (!options.tin_stage || target_spacing < options.tin_min_spacing) return;
  TinRefineOptions to;
  to.planar_tolerance = options.tin_planar_tolerance;
  const TinRefineResult tr = refine_on_tins(source.points, target.points, model, to);
  const double moved = (tr.model.translation - model.translation).norm();
  if (!tr.ok || !stays_near(tr.model, model, options) || moved > 2.0 * target_spacing) return;
  model = tr.model;
  result.tin_residuals = tr.residuals;
}

// Scale-aware point-to-plane refinement; false (with the reason) when it
// cannot be trusted.
bool refine(const LocalCloud& source, const LocalCloud& target, const Coarse& coarse,
            const AerialOptions& options, Similarity& model, AerialResult& result) {
  const auto start = Clock::now();
  if (options.surface_stage) {
    const SurfaceRefineResult sr = refine_surfaces(coarse.source, coarse.target, model);
    // A stage that runs off (sparse surfaces give it little grip) is dropped,
    // not trusted: the point stage and the checks then start from the coarse model.
    if (sr.ok && stays_near(sr.model, model, options)) model = sr.model;
    result.after_surface = to_absolute(model, source, target).matrix();
    if (!options.point_stage) {
      result.refine_ms = elapsed_ms(start);
      return sr.ok;
    }
  }
  const double spacing = coarse.target.spacing;
  const SurfaceIndex surface(target.points);
  RefineOptions ro;
  ro.end_distance = 1.5 * spacing;
  ro.start_distance = std::max({3.0 * coarse.inlier_rms, 3.0 * spacing, ro.end_distance});
  ro.blend_width = spacing;
  ro.seed = options.seed;
  const RefineResult refined = refine_similarity(source.points, surface, model, ro);
  result.refine_ms = elapsed_ms(start);
  result.refine_iterations = refined.iterations;
  result.fitness = refined.fitness;
  result.rms = refined.rms;
  result.observability = refined.observability;
  if (refined.degenerate) {
    result.reason = "refinement found only " + std::to_string(refined.correspondences) +
                    " surface correspondences";
    return false;
  }
  const double moved_scale = std::abs(std::log(refined.model.scale / model.scale));
  const double moved_angle = angle_between(refined.model.rotation, model.rotation);
  if (moved_scale > 0.1 || moved_angle > options.max_tilt_deg * M_PI / 180.0) {
    result.reason = "refinement left the coarse estimate (scale x" + number(std::exp(moved_scale)) +
                    ", rotation " + number(moved_angle * 180.0 / M_PI) + " deg)";
    return false;
  }
  model = refined.model;
  refine_on_tin(source, target, spacing, options, model, result);
  result.refine_ms = elapsed_ms(start);
  if (refined.observability < options.min_observability) {
    result.reason = "the overlapping surfaces do not constrain " + refined.weakest +
                    " (observability " + number(refined.observability) + ")";
    return false;
  }
  return true;
}

void align(const PointCloud& source_cloud, const PointCloud& target_cloud,
           const AerialOptions& options, AerialResult& result) {
  result.method = aerial_method_name(options.method);
  const LocalCloud source = to_local(source_cloud);
  const LocalCloud target = to_local(target_cloud);
  for (const LocalCloud* cloud : {&source, &target}) {
    if (cloud->points.size() >= options.min_points) continue;
    result.reason = std::string(cloud == &source ? "source" : "target") + " has " +
                    std::to_string(cloud->points.size()) + " valid points; at least " +
                    std::to_string(options.min_points) + " are needed";
    return;
  }

  if (options.method == AerialMethod::kOpenGround && !options.initial) {
    align_open_ground(source, target, options, result);
    return;
  }
  const auto coarse_start = Clock::now();
  const Coarse coarse = options.initial ? coarse_given(source, target, options, result)
                        : options.method == AerialMethod::kFpfh
                            ? coarse_fpfh(source, target, options, result)
                            : coarse_height_map(source, target, options, result);
  result.coarse_ms = elapsed_ms(coarse_start);
  if (!coarse.ok) return;
  result.coarse = to_absolute(coarse.model, source, target).matrix();
  Similarity model = coarse.model;
  const bool refined = !options.refine || refine(source, target, coarse, options, model, result);
  set_model(result, to_absolute(model, source, target));
  if (!refined) return;

  result.correlation =
      surface_correlation(coarse.source, coarse.target, model, result.overlap_cells);
  if (options.verify_surfaces && result.correlation < options.min_correlation) {
    result.reason = "aligned surfaces disagree (correlation " + number(result.correlation) +
                    " over " + std::to_string(result.overlap_cells) + " samples)";
    return;
  }
  result.converged = true;
}

constexpr EnumNames<AerialMethod, 7> kAerialMethodNames{
    {{{AerialMethod::kHeightMap, "height_map"},
      {AerialMethod::kFpfh, "fpfh"},
      {AerialMethod::kOpenGround, "open_ground"},
      {AerialMethod::kHeightMap, "heightmap"},
      {AerialMethod::kHeightMap, "height-map"},
      {AerialMethod::kOpenGround, "open-ground"},
      {AerialMethod::kOpenGround, "openground"}}}};

}  // namespace

const char* aerial_method_name(AerialMethod method) {
  return kAerialMethodNames.to_name(method, "height_map").data();
}

std::optional<AerialMethod> aerial_method_from_name(std::string_view name) {
  return kAerialMethodNames.from_name(name);
}

AerialResult align_aerial(const PointCloud& source_uav, const PointCloud& target_lidar,
                          const AerialOptions& options) {
  const auto start = Clock::now();
  AerialResult result;
  align(source_uav, target_lidar, options, result);
  if (!result.converged && options.open_ground_fallback &&
      options.method == AerialMethod::kHeightMap && !options.initial &&
      result.reason.find("valid points") == std::string::npos) {
    AerialOptions fallback = options;
    fallback.method = AerialMethod::kOpenGround;
    AerialResult second;
    align(source_uav, target_lidar, fallback, second);
    if (second.converged)
      result = second;
    else
      result.reason += "; " + second.reason;
  }
  result.ms = elapsed_ms(start);
  return result;
}

}  // namespace waymark::aerial
