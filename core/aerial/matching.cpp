#include "aerial/matching.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <utility>

namespace waymark::aerial {

namespace {

float squared_distance(const float* a, const float* b, int n) {
  float sum = 0.0f;
  for (int k = 0; k < n; ++k) {
    const float d = a[k] - b[k];
    sum += d * d;
  }
  return sum;
}

struct Nearest {
  int index = -1;
  float best = std::numeric_limits<float>::max();
  float second = std::numeric_limits<float>::max();
  void offer(int i, float d) {
    if (d < best) {
      second = best;
      best = d;
      index = i;
    } else if (d < second) {
      second = d;
    }
  }
};

}  // namespace

std::vector<Match> match_bidirectional(const DescriptorSet& source, const DescriptorSet& target,
                                       float max_ratio) {
  std::vector<Match> matches;
  if (source.size != target.size || source.size <= 0) return matches;
  const std::size_t ns = source.count(), nt = target.count();
  std::vector<Nearest> forward(ns), backward(nt);
  for (std::size_t i = 0; i < ns; ++i) {
    for (std::size_t j = 0; j < nt; ++j) {
      if (source.polarity[i] != target.polarity[j]) continue;
      const float d = squared_distance(source.at(i), target.at(j), source.size);
      forward[i].offer(static_cast<int>(j), d);
      backward[j].offer(static_cast<int>(i), d);
    }
  }
  for (std::size_t i = 0; i < ns; ++i) {
    const Nearest& f = forward[i];
    if (f.index < 0 || backward[static_cast<std::size_t>(f.index)].index != static_cast<int>(i))
      continue;
    const float ratio = f.second > 0.0f && f.second < std::numeric_limits<float>::max()
                            ? std::sqrt(f.best / f.second)
                            : 0.0f;
    if (ratio > max_ratio) continue;
    matches.push_back({static_cast<int>(i), f.index, std::sqrt(f.best), ratio});
  }
  return matches;
}

std::vector<Match> match_candidates(const DescriptorSet& source, const DescriptorSet& target,
                                    int k) {
  std::vector<Match> out;
  if (source.size != target.size || source.size <= 0 || k <= 0) return out;
  const std::size_t ns = source.count(), nt = target.count();
  std::vector<float> d(ns * nt, std::numeric_limits<float>::max());
  for (std::size_t i = 0; i < ns; ++i)
    for (std::size_t j = 0; j < nt; ++j)
      if (source.polarity[i] == target.polarity[j])
        d[i * nt + j] = std::sqrt(squared_distance(source.at(i), target.at(j), source.size));
  std::set<std::pair<int, int>> chosen;
  std::vector<std::pair<float, int>> row;
  for (std::size_t i = 0; i < ns; ++i) {
    row.clear();
    for (std::size_t j = 0; j < nt; ++j)
      if (d[i * nt + j] < std::numeric_limits<float>::max())
        row.emplace_back(d[i * nt + j], static_cast<int>(j));
    const std::size_t take = std::min<std::size_t>(static_cast<std::size_t>(k), row.size());
    std::partial_sort(row.begin(), row.begin() + static_cast<std::ptrdiff_t>(take), row.end());
    for (std::size_t r = 0; r < take; ++r) chosen.emplace(static_cast<int>(i), row[r].second);
  }
  for (std::size_t j = 0; j < nt; ++j) {
    row.clear();
    for (std::size_t i = 0; i < ns; ++i)
      if (d[i * nt + j] < std::numeric_limits<float>::max())
        row.emplace_back(d[i * nt + j], static_cast<int>(i));
    const std::size_t take = std::min<std::size_t>(static_cast<std::size_t>(k), row.size());
    std::partial_sort(row.begin(), row.begin() + static_cast<std::ptrdiff_t>(take), row.end());
    for (std::size_t r = 0; r < take; ++r) chosen.emplace(row[r].second, static_cast<int>(j));
  }
  for (const auto& [i, j] : chosen)
    out.push_back({i, j, d[static_cast<std::size_t>(i) * nt + static_cast<std::size_t>(j)], 0.0f});
  std::sort(out.begin(), out.end(),
            [](const Match& a, const Match& b) { return a.distance < b.distance; });
  return out;
}

}  // namespace waymark::aerial
