#include "aerial/similarity_ransac.hpp"

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <random>

#include "common/point_fit.hpp"
#include "common/ransac.hpp"

namespace waymark::aerial {

bool umeyama(const std::vector<Eigen::Vector3d>& source, const std::vector<Eigen::Vector3d>& target,
             const std::vector<int>& subset, Similarity& out) {
  PointFit fit;
  if (subset.empty()) {
    for (std::size_t i = 0; i < std::min(source.size(), target.size()); ++i) {
      fit.add(source[i], target[i]);
    }
  } else {
    for (const int i : subset) {
      fit.add(source[static_cast<std::size_t>(i)], target[static_cast<std::size_t>(i)]);
    }
  }
  return fit.similarity(out);
}

bool umeyama_level(const std::vector<Eigen::Vector3d>& source,
                   const std::vector<Eigen::Vector3d>& target, const std::vector<int>& subset,
                   Similarity& out) {
  const std::size_t n = subset.empty() ? std::min(source.size(), target.size()) : subset.size();
  if (n < 2) return false;
  auto index = [&](std::size_t k) {
    return subset.empty() ? k : static_cast<std::size_t>(subset[k]);
  };
  Eigen::Vector3d mean_s = Eigen::Vector3d::Zero(), mean_t = Eigen::Vector3d::Zero();
  for (std::size_t k = 0; k < n; ++k) {
    mean_s += source[index(k)];
    mean_t += target[index(k)];
  }
  mean_s /= static_cast<double>(n);
  mean_t /= static_cast<double>(n);
  // In complex form the 2D similarity is t = a * s with a = scale * e^(i heading).
  double re = 0.0, im = 0.0, spread = 0.0;
  for (std::size_t k = 0; k < n; ++k) {
    const Eigen::Vector2d ds = (source[index(k)] - mean_s).head<2>();
    const Eigen::Vector2d dt = (target[index(k)] - mean_t).head<2>();
    re += ds.x() * dt.x() + ds.y() * dt.y();
    im += ds.x() * dt.y() - ds.y() * dt.x();
    spread += ds.squaredNorm();
  }
  if (!(spread > 0.0)) return false;
  const double scale = std::hypot(re, im) / spread;
  if (!(scale > 0.0) || !std::isfinite(scale)) return false;
  const double heading = std::atan2(im, re);
  Similarity s;
  s.scale = scale;
  s.rotation << std::cos(heading), -std::sin(heading), 0.0, std::sin(heading), std::cos(heading),
      0.0, 0.0, 0.0, 1.0;
  s.translation = mean_t - scale * (s.rotation * mean_s);
  out = s;
  return true;
}

namespace {

struct Score {
  int inliers = 0;
  double cost = 0.0;  // truncated, normalised squared residuals (MSAC)
  bool better_than(const Score& other) const {
    return inliers > other.inliers || (inliers == other.inliers && cost < other.cost);
  }
};

// Scores models against the pairs, counting each feature once.
class Scorer {
 public:
  Scorer(const std::vector<PointPair>& pairs, const SimilarityRansacOptions& options)
      : pairs_(pairs), options_(options) {
    int max_source = 0, max_target = 0;
    for (const auto& p : pairs) {
      max_source = std::max(max_source, p.source_key);
      max_target = std::max(max_target, p.target_key);
    }
    source_seen_.assign(static_cast<std::size_t>(max_source) + 1, 0);
    target_seen_.assign(static_cast<std::size_t>(max_target) + 1, 0);
  }

  // Horizontal residuals for models fitted with the up axis kept (their
  // heights are off by the unknown tilt); full 3D residuals otherwise.
  Score score(const Similarity& model, bool horizontal, std::vector<int>* inliers) {
    ++stamp_;
    Score score;
    if (inliers) inliers->clear();
    for (std::size_t i = 0; i < pairs_.size(); ++i) {
      const PointPair& p = pairs_[i];
      const double threshold = options_.inlier_threshold + p.tolerance;
      const Eigen::Vector3d d = model.apply(p.source) - p.target;
      const double r2 =
          (horizontal ? d.head<2>().squaredNorm() : d.squaredNorm()) / (threshold * threshold);
      if (r2 >= 1.0 || !scale_agrees(p, model.scale)) {
        score.cost += 1.0;
        continue;
      }
      score.cost += r2;
      if (!first_use(p)) continue;
      ++score.inliers;
      if (inliers) inliers->push_back(static_cast<int>(i));
    }
    return score;
  }

  bool scale_agrees(const PointPair& p, double scale) const {
    if (!(p.scale_hint > 0.0)) return true;
    const double ratio = p.scale_hint / scale;
    return ratio < options_.max_scale_hint_ratio && ratio * options_.max_scale_hint_ratio > 1.0;
  }

 private:
  bool first_use(const PointPair& p) {
    if (p.source_key >= 0) {
      if (source_seen_[static_cast<std::size_t>(p.source_key)] == stamp_) return false;
    }
    if (p.target_key >= 0) {
      if (target_seen_[static_cast<std::size_t>(p.target_key)] == stamp_) return false;
    }
    if (p.source_key >= 0) source_seen_[static_cast<std::size_t>(p.source_key)] = stamp_;
    if (p.target_key >= 0) target_seen_[static_cast<std::size_t>(p.target_key)] = stamp_;
    return true;
  }

  const std::vector<PointPair>& pairs_;
  const SimilarityRansacOptions& options_;
  std::vector<int> source_seen_, target_seen_;
  int stamp_ = 0;
};

bool plausible(const Similarity& model, const SimilarityRansacOptions& options) {
  return model.scale >= options.min_scale && model.scale <= options.max_scale &&
         model.tilt() <= options.max_tilt_rad;
}

// Rejects a sample before solving. Three pairs: the three edge-length
// ratios of a similarity agree. Two pairs: the horizontal length ratio is a
// plausible scale. Either way the points must be spread out enough to fix
// the model, and scale hints must agree with the ratio.
bool sample_consistent(const std::vector<PointPair>& pairs, const int* idx, int k,
                       const SimilarityRansacOptions& options, const Scorer& scorer) {
  double lo = 1e300, hi = 0.0;
  for (int e = 0; e < (k == 2 ? 1 : k); ++e) {
    const PointPair& a = pairs[static_cast<std::size_t>(idx[e])];
    const PointPair& b = pairs[static_cast<std::size_t>(idx[(e + 1) % k])];
    if ((a.source_key >= 0 && a.source_key == b.source_key) ||
        (a.target_key >= 0 && a.target_key == b.target_key))
      return false;
    const Eigen::Vector3d ds = a.source - b.source, dt = a.target - b.target;
    const double ls = k == 2 ? ds.head<2>().norm() : ds.norm();
    const double lt = k == 2 ? dt.head<2>().norm() : dt.norm();
    const double reach = 2.0 * options.inlier_threshold + a.tolerance + b.tolerance;
    if (lt < 2.0 * reach || !(ls > 0.0)) return false;
    lo = std::min(lo, lt / ls);
    hi = std::max(hi, lt / ls);
  }
  if (hi > 1.25 * lo) return false;
  if (hi < options.min_scale || lo > options.max_scale) return false;
  for (int e = 0; e < k; ++e)
    if (!scorer.scale_agrees(pairs[static_cast<std::size_t>(idx[e])], std::sqrt(lo * hi)))
      return false;
  return true;
}

struct Model {
  Similarity similarity;
  bool level = false;        // fitted with the up axis kept
  std::vector<int> inliers;  // filled by the scoring
};

bool fit_3d(const std::vector<Eigen::Vector3d>& source, const std::vector<Eigen::Vector3d>& target,
            const std::vector<int>& subset, const SimilarityRansacOptions& options, Model& out) {
  Similarity s;
  if (subset.size() < 3 || !umeyama(source, target, subset, s) || !plausible(s, options))
    return false;
  out.similarity = s;
  out.level = false;
  return true;
}

bool fit_level(const std::vector<Eigen::Vector3d>& source,
               const std::vector<Eigen::Vector3d>& target, const std::vector<int>& subset,
               const SimilarityRansacOptions& options, Model& out) {
  Similarity s;
  if (!umeyama_level(source, target, subset, s) || !plausible(s, options)) return false;
  out.similarity = s;
  out.level = true;
  return true;
}

// Local optimisation: re-fit on the inliers until they stop improving. A
// level model is promoted to 3D as soon as a 3D fit keeps its support (the
// 3D fit then also solves the small tilt).
Score refit(const std::vector<Eigen::Vector3d>& source, const std::vector<Eigen::Vector3d>& target,
            const SimilarityRansacOptions& options, Scorer& scorer, Model& model,
            std::vector<int>& inliers, Score score) {
  for (int round = 0; round < 10; ++round) {
    Model candidate;
    std::vector<int> candidate_inliers;
    bool accepted = false;
    if (fit_3d(source, target, inliers, options, candidate)) {
      const Score s = scorer.score(candidate.similarity, false, &candidate_inliers);
      if (model.level ? s.inliers >= score.inliers : s.better_than(score)) {
        score = s;
        accepted = true;
      }
    }
    if (!accepted && model.level && fit_level(source, target, inliers, options, candidate)) {
      const Score s = scorer.score(candidate.similarity, true, &candidate_inliers);
      if (s.better_than(score)) {
        score = s;
        accepted = true;
      }
    }
    if (!accepted) break;
    model = candidate;
    inliers.swap(candidate_inliers);
  }
  return score;
}

bool same_model(const Similarity& a, const Similarity& b, const Eigen::Vector3d& probe,
                double distance) {
  return (a.apply(probe) - b.apply(probe)).norm() < distance &&
         std::abs(std::log(a.scale / b.scale)) < 0.05;
}

void keep_alternative(std::vector<Hypothesis>& list, Hypothesis h, const Eigen::Vector3d& probe,
                      double distance, std::size_t max_size) {
  for (auto& other : list) {
    if (!same_model(other.model, h.model, probe, distance)) continue;
    if (h.score > other.score) other = std::move(h);
    std::sort(list.begin(), list.end(),
              [](const Hypothesis& x, const Hypothesis& y) { return x.score > y.score; });
    return;
  }
  list.push_back(std::move(h));
  std::sort(list.begin(), list.end(),
            [](const Hypothesis& x, const Hypothesis& y) { return x.score > y.score; });
  if (list.size() > max_size) list.resize(max_size);
}

// The 7-DoF similarity as a problem of the shared RANSAC loop
// (common/ransac.hpp): two- or three-pair samples, feature-aware MSAC
// scores, local optimisation of every competitive model, and the distinct
// runner-up models kept for the caller's verification.
class SimilarityProblem {
 public:
  using Score = aerial::Score;

  SimilarityProblem(const std::vector<PointPair>& pairs, const std::vector<Eigen::Vector3d>& source,
                    const std::vector<Eigen::Vector3d>& target, const Eigen::Vector3d& probe,
                    const SimilarityRansacOptions& options)
      : pairs_(pairs),
        source_(source),
        target_(target),
        probe_(probe),
        options_(options),
        scorer_(pairs, options) {}

  bool consistent(const int* idx, int k) const {
    return sample_consistent(pairs_, idx, k, options_, scorer_);
  }

  bool solve(const int* idx, int k, Model& model) const {
    const std::vector<int> sample(idx, idx + k);
    return k == 3 ? fit_3d(source_, target_, sample, options_, model)
                  : fit_level(source_, target_, sample, options_, model);
  }

  Score score(Model& model) { return scorer_.score(model.similarity, model.level, &model.inliers); }

  bool improve(Model& model, Score& score, const Score& best) {
    const int k = options_.sample_size == 2 ? 2 : 3;
    if (score.inliers < k) return false;
    const bool competitive = score.better_than(best) ||
                             static_cast<int>(alternatives_.size()) < options_.max_alternatives ||
                             score.inliers > alternatives_.back().score;
    if (!competitive) return false;
    score = refit(source_, target_, options_, scorer_, model, model.inliers, score);
    keep_alternative(alternatives_, {model.similarity, model.inliers, score.inliers}, probe_,
                     10.0 * options_.inlier_threshold,
                     static_cast<std::size_t>(std::max(1, options_.max_alternatives)));
    return true;
  }

  std::vector<Hypothesis>& alternatives() { return alternatives_; }

 private:
  const std::vector<PointPair>& pairs_;
  const std::vector<Eigen::Vector3d>& source_;
  const std::vector<Eigen::Vector3d>& target_;
  Eigen::Vector3d probe_;
  const SimilarityRansacOptions& options_;
  Scorer scorer_;
  std::vector<Hypothesis> alternatives_;
};

}  // namespace

SimilarityRansacResult ransac_similarity(const std::vector<PointPair>& pairs,
                                         const SimilarityRansacOptions& options) {
  SimilarityRansacResult result;
  const int n = static_cast<int>(pairs.size());
  const int k = options.sample_size == 2 ? 2 : 3;
  if (n < k) return result;
  std::vector<Eigen::Vector3d> source(pairs.size()), target(pairs.size());
  Eigen::Vector3d probe = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    source[i] = pairs[i].source;
    target[i] = pairs[i].target;
    probe += source[i];
  }
  probe /= static_cast<double>(n);
  SimilarityProblem problem(pairs, source, target, probe, options);
  ransac::UniformSampler<std::mt19937_64, int> sampler(pairs.size(), options.seed);
  ransac::Termination termination;
  termination.max_iterations = options.max_iterations;
  termination.min_iterations = options.min_iterations;
  termination.confidence = options.confidence;
  termination.sample_size = k;
  auto best = ransac::run<Model, Score, decltype(sampler), SimilarityProblem, int>(
      sampler, problem, termination, pairs.size());
  result.iterations = best.iterations;
  if (best.score.inliers < k) return result;
  result.found = true;
  result.model = best.model.similarity;
  result.inliers = std::move(best.model.inliers);
  result.score = best.score.inliers;
  result.alternatives = std::move(problem.alternatives());
  double sum = 0.0;
  for (int i : result.inliers)
    sum += (result.model.apply(source[static_cast<std::size_t>(i)]) -
            target[static_cast<std::size_t>(i)])
               .squaredNorm();
  result.inlier_rms = std::sqrt(sum / std::max<std::size_t>(1, result.inliers.size()));
  return result;
}

SimilarityRansacResult ransac_similarity(const std::vector<Eigen::Vector3d>& source,
                                         const std::vector<Eigen::Vector3d>& target,
                                         const SimilarityRansacOptions& options) {
  std::vector<PointPair> pairs(std::min(source.size(), target.size()));
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    pairs[i].source = source[i];
    pairs[i].target = target[i];
  }
  return ransac_similarity(pairs, options);
}

}  // namespace waymark::aerial
