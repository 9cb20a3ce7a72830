#pragma once
// 7-parameter similarity transforms (scale, rotation, translation): the
// closed-form least-squares solve from point pairs (Umeyama 1991), its
// gravity-aligned variant (scale, heading and shift only), and a RANSAC over
// putative correspondences built on them.
#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "common/similarity.hpp"

namespace waymark::aerial {

// p_target = scale * rotation * p_source + translation.
using waymark::Similarity;

// Least-squares similarity mapping source[i] onto target[i] over the listed
// indices (all when `subset` is empty). False for fewer than 3 pairs or a
// degenerate (collinear or coincident) set; `out` is then unchanged.
bool umeyama(const std::vector<Eigen::Vector3d>& source, const std::vector<Eigen::Vector3d>& target,
             const std::vector<int>& subset, Similarity& out);

// The same with the up axis kept: scale, heading and horizontal shift from
// the xy coordinates (2D Umeyama), the vertical shift from the mean height
// difference. Needs 2 pairs with distinct xy.
bool umeyama_level(const std::vector<Eigen::Vector3d>& source,
                   const std::vector<Eigen::Vector3d>& target, const std::vector<int>& subset,
                   Similarity& out);

// A putative correspondence.
struct PointPair {
  Eigen::Vector3d source = Eigen::Vector3d::Zero();
  Eigen::Vector3d target = Eigen::Vector3d::Zero();
  int source_key = -1;  // feature ids: one feature counts once per model (-1: unique)
  int target_key = -1;
  double tolerance = 0.0;   // residual allowed beyond the threshold (coarse features), target units
  double scale_hint = 0.0;  // target/source size of the matched features; 0 when unknown
};

struct SimilarityRansacOptions {
  // 3: samples of three pairs solved by Umeyama. 2: samples of two pairs
  // solved with the up axis kept (gravity known), which needs far fewer
  // samples when few pairs are right; every model is then re-fitted in 3D.
  int sample_size = 3;
  double inlier_threshold = 1.0;  // target units
  int max_iterations = 40000;
  int min_iterations = 2000;  // cheap; guards against an early lucky stop
  double confidence = 0.9999;
  double min_scale = 0.05;  // accepted scale of the model
  double max_scale = 20.0;
  // Largest angle between the source's up axis mapped into the target and the
  // target's up axis: both clouds have gravity roughly known.
  double max_tilt_rad = 0.17;
  double max_scale_hint_ratio = 1.6;  // pairs whose scale_hint disagrees more are outliers
  int max_alternatives = 6;           // distinct runner-up models kept for verification
  std::uint64_t seed = 1;
};

struct Hypothesis {
  Similarity model;
  std::vector<int> inliers;
  int score = 0;  // distinct features agreeing
};

struct SimilarityRansacResult {
  bool found = false;
  Similarity model;
  std::vector<int> inliers;
  int score = 0;
  int iterations = 0;
  double inlier_rms = 0.0;
  // The best models that differ from each other, best first (the first is
  // `model`): a caller with an independent check can pick among them.
  std::vector<Hypothesis> alternatives;
};

SimilarityRansacResult ransac_similarity(const std::vector<PointPair>& pairs,
                                         const SimilarityRansacOptions& options);

// Convenience for plain pairs (source[i] <-> target[i]).
SimilarityRansacResult ransac_similarity(const std::vector<Eigen::Vector3d>& source,
                                         const std::vector<Eigen::Vector3d>& target,
                                         const SimilarityRansacOptions& options);

}  // namespace waymark::aerial
