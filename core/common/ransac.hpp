#pragma once
// The one RANSAC loop, in small policy pieces (after small_gicp's style):
//
//   sampler      draws a minimal sample of indices (UniformSampler);
//   problem      the model: consistent(sample) rejects a sample before
//                solving, solve(sample, model) fits it, score(model) scores
//                it, improve(model, score) is the local optimisation (return
//                false to drop the model);
//   Score        inliers and better_than(other);
//   termination  the adaptive iteration count for a confidence of having
//                drawn one all-inlier sample (Termination).
//
// The rigid 3-point RANSAC (registration/rigid.hpp), odometry's FPFH
// initialisation (odometry/global_init.hpp) and the 7-DoF similarity RANSAC
// (aerial/similarity_ransac.hpp) are problems of this loop; only their
// models, scores and local optimisations differ.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <random>

namespace waymark::ransac {

// Uniform indices in [0, n) from `Engine`, `Index` typed (both part of a
// caller's fixed, repeatable sequence). A sample with a repeated index is
// refused, and the iteration still counts.
template <typename Engine, typename Index>
class UniformSampler {
 public:
  UniformSampler(std::size_t n, typename Engine::result_type seed)
      : rng_(seed), pick_(Index{0}, static_cast<Index>(n - 1)) {}

  bool draw(Index* sample, int k) {
    for (int j = 0; j < k; ++j) sample[j] = pick_(rng_);
    for (int a = 0; a < k; ++a)
      for (int b = a + 1; b < k; ++b)
        if (sample[a] == sample[b]) return false;
    return true;
  }

 private:
  Engine rng_;
  std::uniform_int_distribution<Index> pick_;
};

// Iterations needed for `confidence` of one all-inlier sample of
// `sample_size` at the best inlier share so far, within [min, max]. A
// confidence of 1 or more never stops early.
struct Termination {
  int max_iterations = 1000;
  int min_iterations = 0;
  double confidence = 0.999;
  int sample_size = 3;

  int needed_after(double inlier_share, int iteration, int needed) const {
    if (!(confidence < 1.0)) return needed;
    const double all_inlier = std::pow(inlier_share, sample_size);
    if (all_inlier > 1.0 - 1e-12) return std::max(min_iterations, iteration + 1);
    if (!(all_inlier > 0.0)) return needed;
    const double k = std::log(1.0 - confidence) / std::log(1.0 - all_inlier);
    return std::max(min_iterations,
                    static_cast<int>(std::min<double>(max_iterations, std::ceil(k))));
  }
};

template <typename Model, typename Score>
struct Outcome {
  bool found = false;  // some sample gave a model better than Score{}
  Model model{};
  Score score{};
  int iterations = 0;
};

// Runs the loop over `n` correspondences. Problem provides consistent,
// solve, score and improve as above; its Score a default (nothing found),
// `inliers` and better_than.
template <typename Model, typename Score, typename Sampler, typename Problem, typename Index>
Outcome<Model, Score> run(Sampler& sampler, Problem& problem, const Termination& termination,
                          std::size_t n) {
  Outcome<Model, Score> out;
  Index sample[8];
  const int k = std::clamp(termination.sample_size, 1, 8);
  int needed = termination.max_iterations;
  int it = 0;
  for (; it < needed && it < termination.max_iterations; ++it) {
    if (!sampler.draw(sample, k)) continue;
    if (!problem.consistent(sample, k)) continue;
    Model model{};
    if (!problem.solve(sample, k, model)) continue;
    Score score = problem.score(model);
    if (!problem.improve(model, score, out.score)) continue;
    if (!score.better_than(out.score)) continue;
    out.found = true;
    out.model = std::move(model);
    out.score = score;
    needed = termination.needed_after(static_cast<double>(score.inliers) / static_cast<double>(n),
                                      it, needed);
  }
  out.iterations = it;
  return out;
}

}  // namespace waymark::ransac
