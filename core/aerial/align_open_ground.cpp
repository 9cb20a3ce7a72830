// The open-ground route of align_aerial (docs/aerial.md, "Open-ground path"):
// a street-LiDAR map matched to a UAV cloud by where their ground is open.
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "aerial/align_common.hpp"
#include "aerial/height_map.hpp"
#include "aerial/open_ground.hpp"
#include "aerial/refine.hpp"
#include "common/point_fit.hpp"

namespace waymark::aerial::detail {

namespace {

PointCloud pseudo_cloud(const std::vector<Eigen::Vector3d>& points) {
  PointCloud cloud;
  cloud.xyz.reserve(points.size());
  for (const auto& p : points) cloud.xyz.push_back(p.cast<float>());
  return cloud;
}

// Raster cell: two point spacings, coarser when the extent would need more
// than 500 cells across (bounds the morphological ground's cost).
double ground_cell(const LocalCloud& cloud, double at_least) {
  Eigen::Vector2d lo = cloud.points.front().head<2>(), hi = lo;
  for (const auto& p : cloud.points) {
    lo = lo.cwiseMin(p.head<2>());
    hi = hi.cwiseMax(p.head<2>());
  }
  return std::max({at_least, 2.0 * point_spacing(cloud.points), (hi - lo).maxCoeff() / 500.0});
}

std::string boundary_problem(const GroundRaster& r, const char* which) {
  const std::size_t open = r.count(GroundCell::kOpen), closed = r.count(GroundCell::kClosed);
  if (open >= 100 && closed >= 100) return {};
  return std::string(which) + " has " + std::to_string(open) + " open and " +
         std::to_string(closed) + " closed ground cells: no street outline to match";
}

// Heading, scale and horizontal shift from aligning the two distance fields
// with the height-map method itself; false with the reason.
bool open_ground_plan(const GroundRaster& rs, const GroundRaster& rt, const AerialOptions& options,
                      Similarity& plan, AerialResult& result) {
  AerialOptions inner = options;
  inner.method = AerialMethod::kHeightMap;
  inner.open_ground_fallback = false;
  inner.initial.reset();
  inner.point_stage = false;  // the fields' ramps are no surfaces to fit planes on
  inner.min_correlation = options.open_ground.min_field_correlation;
  const AerialResult r =
      align_aerial(pseudo_cloud(rs.distance_points()), pseudo_cloud(rt.distance_points()), inner);
  result.source_keypoints = r.source_keypoints;
  result.target_keypoints = r.target_keypoints;
  result.candidate_matches = r.candidate_matches;
  result.matches = r.matches;
  result.coarse_correlation = r.coarse_correlation;
  result.correlation = r.correlation;
  result.overlap_cells = r.overlap_cells;
  if (!r.converged) {
    result.reason = "open ground: " + r.reason;
    return false;
  }
  // The fields carry no tilt: keep the heading only, the ground gives the rest.
  const double yaw = std::atan2(r.rotation(1, 0), r.rotation(0, 0));
  plan.scale = r.scale;
  plan.rotation = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  plan.translation = Eigen::Vector3d(r.translation.x(), r.translation.y(), 0.0);
  return true;
}

// Vertical shift and tilt: the 3D similarity that puts the source's ground
// on the target's under the horizontal plan.
bool fit_ground(const GroundRaster& rs, const GroundRaster& rt, const Similarity& plan,
                Similarity& model, AerialResult& result) {
  std::vector<Eigen::Vector3d> from, to;
  ground_pairs(rs, rt, plan, from, to);
  PointFit fit;
  for (std::size_t i = 0; i < from.size(); ++i) fit.add(from[i], to[i]);
  if (from.size() < 50 || !fit.similarity(model)) {
    result.reason = "open ground: only " + std::to_string(from.size()) +
                    " ground cells shared under the horizontal solution";
    return false;
  }
  return true;
}

// Points within `above` of their own cloud's ground: what both clouds share
// (ground, wall feet), for the point-to-plane refinement.
// At most `limit` of them, evenly strided (a street map holds millions).
std::vector<Eigen::Vector3d> near_ground(const LocalCloud& cloud, const GroundRaster& r,
                                         double above, std::size_t limit) {
  std::vector<Eigen::Vector3d> out;
  const std::size_t stride = std::max<std::size_t>(1, cloud.points.size() / limit);
  for (std::size_t i = 0; i < cloud.points.size(); i += stride) {
    const Eigen::Vector3d& p = cloud.points[i];
    const long k = r.cell_at(p.head<2>());
    if (k < 0) continue;
    const float g = r.ground[static_cast<std::size_t>(k)];
    if (!std::isnan(g) && p.z() - static_cast<double>(g) < above) out.push_back(p);
  }
  return out;
}

// The scale-aware point-to-plane refinement on the shared structure; the
// model is replaced only when the refinement is trustworthy and stays near.
void refine_on_ground(const LocalCloud& source, const LocalCloud& target, const GroundRaster& rs,
                      const GroundRaster& rt, const AerialOptions& options, Similarity& model,
                      AerialResult& result) {
  const auto start = Clock::now();
  const std::vector<Eigen::Vector3d> src = near_ground(source, rs, 3.0 / model.scale, 200000);
  const std::vector<Eigen::Vector3d> tgt = near_ground(target, rt, 3.0, 200000);
  if (src.size() < options.min_points || tgt.size() < options.min_points) return;
  const SurfaceIndex surface(tgt);
  RefineOptions ro;
  ro.end_distance = 1.5 * rt.cell;
  ro.start_distance = 3.0 * rt.cell;
  ro.blend_width = rt.cell;
  // The horizontal position rests on a few wall feet and car sides against
  // thousands of ground points: accelerated steps (see RefineOptions).
  ro.max_gain = 8.0;
  ro.seed = options.seed;
  const RefineResult refined = refine_similarity(src, surface, model, ro);
  result.refine_ms = elapsed_ms(start);
  result.refine_iterations = refined.iterations;
  result.fitness = refined.fitness;
  result.rms = refined.rms;
  result.observability = refined.observability;
  if (refined.degenerate || !stays_near(refined.model, model, options) ||
      refined.observability < options.min_observability)
    return;
  model = refined.model;
}

// The UAV raster with the thresholds in its units for an assumed scale, and
// the horizontal solution against the street raster; false with the reason.
bool plan_at_scale(const LocalCloud& source, const GroundRaster& rt, double assumed_scale,
                   const AerialOptions& options, GroundRaster& rs, Similarity& plan,
                   AerialResult& result) {
  rs = aerial_ground_raster(source.points, ground_cell(source, 0.0),
                            in_source_units(options.open_ground, assumed_scale));
  if (const std::string problem = boundary_problem(rs, "source"); !problem.empty()) {
    result.reason = "open ground: " + problem;
    return false;
  }
  return open_ground_plan(rs, rt, options, plan, result);
}

// The source's units are unknown: its thresholds are tried at each assumed
// scale in turn, and once the outlines align, set again from the scale found
// when that differs from the assumption by more than the thresholds tolerate.
bool plan_any_scale(const LocalCloud& source, const GroundRaster& rt, const AerialOptions& options,
                    GroundRaster& rs, Similarity& plan, AerialResult& result) {
  std::string reasons;
  for (const double assumed : options.open_ground.assumed_scales) {
    if (!plan_at_scale(source, rt, assumed, options, rs, plan, result)) {
      reasons +=
          (reasons.empty() ? "" : "; ") + ("at scale " + number(assumed) + ", ") + result.reason;
      continue;
    }
    result.reason.clear();
    if (std::abs(std::log(plan.scale / assumed)) < std::log(1.25)) return true;
    GroundRaster again;
    Similarity replanned;
    // Thresholds far off give a raster that can align by accident (roofs
    // taken for ground): the answer counts only if it holds with them right.
    if (!plan_at_scale(source, rt, plan.scale, options, again, replanned, result)) {
      reasons += (reasons.empty() ? "" : "; ") +
                 ("at scale " + number(assumed) + ", not confirmed at its own scale: ") +
                 result.reason;
      continue;
    }
    rs = std::move(again);
    plan = replanned;
    return true;
  }
  result.reason = reasons;
  return false;
}

// The street outline must fit here and nowhere else within reach: a grid of
// identical blocks, or a map of one straight street, leaves the placement
// open however well it agrees.
bool unique_placement(const GroundRaster& rs, const GroundRaster& rt, const Similarity& model,
                      const OpenGroundOptions& og, AerialResult& result) {
  // Reach: half the UAV raster's diagonal in map units (shifts beyond keep
  // little of the map on it).
  const double diagonal = model.scale * rs.cell * std::hypot(rs.width, rs.height);
  const double step = std::max(og.ambiguity_step, rt.cell);
  const double reach = std::min(0.5 * diagonal, 80.0 * step);
  const PlacementAmbiguity p = placement_ambiguity(rs, rt, model, step, reach);
  result.runner_up = p.best > 0.0 ? p.runner_up / p.best : 1.0;
  if (p.best > 0.0 && result.runner_up < og.max_runner_up) return true;
  result.reason = "open ground: the street outline fits elsewhere as well (" +
                  number(result.runner_up) + " of the answer's evidence " +
                  number(p.offset.norm()) + " m away, " + std::to_string(90 * p.quarter_turns) +
                  " deg turned): a repeating or featureless street pattern";
  return false;
}

}  // namespace

void align_open_ground(const LocalCloud& source, const LocalCloud& target,
                       const AerialOptions& options, AerialResult& result) {
  const auto coarse_start = Clock::now();
  const GroundRaster rt =
      street_ground_raster(target.points, ground_cell(target, 1.0), options.open_ground);
  result.target_cell = rt.cell;
  if (const std::string problem = boundary_problem(rt, "target"); !problem.empty()) {
    result.reason = "open ground: " + problem;
    return;
  }
  GroundRaster rs;
  Similarity plan, model;
  const bool planned = plan_any_scale(source, rt, options, rs, plan, result);
  result.source_cell = rs.cell;
  if (!planned) return;
  if (!fit_ground(rs, rt, plan, model, result)) return;
  result.coarse_ms = elapsed_ms(coarse_start);
  result.coarse = to_absolute(model, source, target).matrix();
  if (!stays_near(model, plan, options)) {
    result.reason = "open ground: the ground fit left the horizontal solution";
    return;
  }
  if (options.refine) refine_on_ground(source, target, rs, rt, options, model, result);
  result.after_surface = result.coarse;
  set_model(result, to_absolute(model, source, target));
  const OpenAgreement a = open_agreement(rs, rt, model);
  result.open_agreement = a.open;
  const OpenGroundOptions& og = options.open_ground;
  if (a.open < og.min_open_agreement || a.open < a.chance + og.min_margin) {
    result.reason = "open ground: the street map's open cells fall on open UAV cells " +
                    number(a.open) + " of the time (chance " + number(a.chance) + ", over " +
                    std::to_string(a.compared) + " cells)";
    return;
  }
  if (!unique_placement(rs, rt, model, og, result)) return;
  result.converged = true;
}

}  // namespace waymark::aerial::detail
