#pragma once
// Refinement of a similarity against triangulated surfaces (tin.hpp), for
// sparse clouds (a point every 10-25 m) that sample the same surfaces at
// different places. Nearest neighbours and local planes are then a point
// spacing off on every roof edge; a TIN instead interpolates each surface
// exactly where it is planar, so a source point on a roof face or a terrain
// slope fits the target's triangle there to within the noise. Triangles
// that are not part of a larger plane (guesses across building edges,
// vegetation) are left out: their error is the spacing, not the noise.
//
// Symmetric: the source's points against the target's TIN and the target's
// points against the source's TIN moved by the model, so neither cloud's
// sampling pattern biases the answer. Gauss-Newton on the seven parameters
// with a Geman-McClure weight (gauss_newton.hpp).
#include <Eigen/Core>
#include <string>
#include <vector>

#include "aerial/similarity_ransac.hpp"
#include "aerial/tin.hpp"

namespace waymark::aerial {

struct TinRefineOptions {
  bool symmetric = true;           // also the target's points against the source's TIN
  bool vertical = false;           // height differences (gravity known) instead of normal distances
  bool planar_only = true;         // only triangles inside larger planes
  double max_edge_spacings = 3.0;  // longest triangle side, in the cloud's point spacings
  double planar_tolerance = 0.25;  // target units (scaled into the source's for its TIN)
  double max_slope_deg = 60.0;
  int max_iterations = 30;
  std::size_t min_residuals = 50;
};

struct TinRefineResult {
  Similarity model;
  bool ok = false;  // enough residuals in every iteration
  int iterations = 0;
  std::size_t residuals = 0;                         // in the last iteration
  std::size_t source_planar = 0, target_planar = 0;  // triangles
  double rms = 0.0;            // of the residuals within 3 robust widths, target units
  double observability = 0.0;  // as RefineResult::observability
  // Standard deviation of the horizontal position the residuals predict
  // (their weighted scatter through the inverse normal equations), along
  // the worst direction, target units: what the data can pin down.
  double horizontal_sigma = 0.0;
  std::string weakest;
};

// Points relative to nearby origins; `initial` maps source to target.
TinRefineResult refine_on_tins(const std::vector<Eigen::Vector3d>& source,
                               const std::vector<Eigen::Vector3d>& target,
                               const Similarity& initial, const TinRefineOptions& options = {});

}  // namespace waymark::aerial
