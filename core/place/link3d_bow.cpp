#include "place/link3d_bow.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>

namespace waymark::place {

std::vector<std::uint32_t> Link3dBow::words_of(const features::Link3dDescriptor& d,
                                               bool query) const {
  const int levels = static_cast<int>(std::ceil(options_.max_distance_m / options_.quantum_m));
  // The nearest non-empty bins.
  std::array<std::pair<float, int>, features::kDescriptorBins> bins;
  int n = 0;
  for (int b = 0; b < features::kDescriptorBins; ++b) {
    const float v = d[static_cast<std::size_t>(b)];
    if (v > 0.0f && v < options_.max_distance_m && std::isfinite(v))
      bins[static_cast<std::size_t>(n++)] = {v, b};
  }
  const int keep = std::min(n, std::max(1, options_.words_per_descriptor));
  std::partial_sort(bins.begin(), bins.begin() + keep, bins.begin() + n);
  std::vector<std::uint32_t> words;
  words.reserve(static_cast<std::size_t>(query ? 2 * keep : keep));
  for (int i = 0; i < keep; ++i) {
    const float scaled = bins[static_cast<std::size_t>(i)].first / options_.quantum_m;
    const int q = std::min(levels - 1, static_cast<int>(scaled));
    const auto word = [&](int level) {
      return static_cast<std::uint32_t>(bins[static_cast<std::size_t>(i)].second * levels + level);
    };
    words.push_back(word(q));
    if (query) {
      const int other = scaled - static_cast<float>(q) < 0.5f ? q - 1 : q + 1;
      if (other >= 0 && other < levels) words.push_back(word(other));
    }
  }
  return words;
}

void Link3dBow::add(std::size_t entry, const std::vector<features::Link3dDescriptor>& descriptors) {
  if (entry != entries_) throw std::logic_error("Link3dBow::add: entries must be added in order");
  for (const auto& d : descriptors) {
    const auto id = static_cast<std::uint32_t>(owner_.size());
    for (std::uint32_t w : words_of(d, false)) postings_[w].push_back(id);
    owner_.push_back(static_cast<std::uint32_t>(entry));
  }
  ++entries_;
}

std::vector<BowHit> Link3dBow::query(const std::vector<features::Link3dDescriptor>& descriptors,
                                     int min_votes, std::size_t top_k,
                                     const std::function<bool(std::size_t)>& skip) const {
  std::vector<BowHit> hits;
  if (owner_.empty() || descriptors.empty()) return hits;
  const bool stop_words = owner_.size() >= options_.stop_min_descriptors;
  const std::size_t stop_length =
      static_cast<std::size_t>(options_.stop_share * static_cast<double>(owner_.size()));
  std::vector<std::uint8_t> count(owner_.size(), 0);
  std::vector<std::uint32_t> touched;
  std::vector<int> votes(entries_, 0);
  std::vector<std::int32_t> voted_by(entries_, -1);  // last query descriptor that voted
  std::vector<char> skipped(entries_, 0);
  for (std::size_t e = 0; e < entries_; ++e) skipped[e] = skip && skip(e) ? 1 : 0;
  for (std::size_t qi = 0; qi < descriptors.size(); ++qi) {
    touched.clear();
    for (std::uint32_t w : words_of(descriptors[qi], true)) {
      const auto it = postings_.find(w);
      if (it == postings_.end()) continue;
      if (stop_words && it->second.size() > stop_length) continue;
      for (std::uint32_t id : it->second) {
        if (count[id] == 0) touched.push_back(id);
        if (count[id] < 255) ++count[id];
      }
    }
    for (std::uint32_t id : touched) {
      const std::uint32_t e = owner_[id];
      if (count[id] >= options_.min_shared && !skipped[e] &&
          voted_by[e] != static_cast<std::int32_t>(qi)) {
        voted_by[e] = static_cast<std::int32_t>(qi);
        ++votes[e];
      }
      count[id] = 0;
    }
  }
  for (std::size_t e = 0; e < entries_; ++e) {
    if (votes[e] >= min_votes) hits.push_back({e, votes[e]});
  }
  std::sort(hits.begin(), hits.end(), [](const BowHit& a, const BowHit& b) {
    return a.votes != b.votes ? a.votes > b.votes : a.entry < b.entry;
  });
  if (hits.size() > top_k) hits.resize(top_k);
  return hits;
}

}  // namespace waymark::place
