#pragma once
// Bag of words over LinK3D descriptors: the second candidate source of the
// place database (after the BoW3D idea of Cui et al.: a word is a
// descriptor bin together with its value, and an inverted index from words
// to the keyframes that hold them).
//
// Vocabulary: structural, nothing shipped or trained offline. A word is
// (bin index, distance quantised to `quantum_m`); LinK3D bins are already
// relative to each keypoint's main direction, so words are rotation
// invariant, and the same quantisation holds for every map and sensor, so
// there is no training set to match. What is learned from the map itself is
// which words say nothing: a word held by more than `stop_share` of all
// stored descriptors (ground-level clutter, the kerb line of every street)
// is a stop word and is not counted. An offline k-means vocabulary (DBoW
// style) would need representative training scans per sensor and
// environment and cannot follow a growing map; the tolerance of LinK3D
// matching (|d1 - d2| < 0.2 m) is already a fixed quantisation.
//
// Only each descriptor's `words_per_descriptor` nearest non-empty bins are
// indexed: the nearest neighbours are the ones a revisit sees again, and
// the posting lists stay short. A stored descriptor matches a query
// descriptor when they share >= min_shared words (LinK3D's score >= 3); an
// entry's votes are the query descriptors that match at least one of its
// descriptors. The query looks up each value's bucket and the neighbouring
// bucket on the side of the value (so |d1 - d2| < quantum / 2 always meets).
//
// Threads: add() not concurrent with anything; query() calls may run together.
#include <cstdint>
#include <functional>
#include <unordered_map>
#include <vector>

#include "features/link3d.hpp"

namespace waymark::place {

struct BowOptions {
  float quantum_m = 0.25f;
  float max_distance_m = 40.0f;  // bins farther than this are not words
  int words_per_descriptor = 10;
  int min_shared = 3;
  double stop_share = 0.02;
  std::size_t stop_min_descriptors = 2000;  // stop words only once the map is this large
};

struct BowHit {
  std::size_t entry = 0;  // index given to add()
  int votes = 0;
};

class Link3dBow {
 public:
  explicit Link3dBow(const BowOptions& options = {}) : options_(options) {}

  // Adds the descriptors of entry `entry` (indices must grow by one per call
  // starting at 0; an entry may have no descriptors).
  void add(std::size_t entry, const std::vector<features::Link3dDescriptor>& descriptors);

  // Entries with at least `min_votes`, most votes first; `skip(entry)` true
  // leaves an entry out.
  std::vector<BowHit> query(const std::vector<features::Link3dDescriptor>& descriptors,
                            int min_votes, std::size_t top_k,
                            const std::function<bool(std::size_t)>& skip) const;

  std::size_t descriptors() const { return owner_.size(); }
  std::size_t words() const { return postings_.size(); }

 private:
  std::vector<std::uint32_t> words_of(const features::Link3dDescriptor& d, bool query) const;

  BowOptions options_;
  std::unordered_map<std::uint32_t, std::vector<std::uint32_t>> postings_;  // word -> descriptors
  std::vector<std::uint32_t> owner_;                                        // descriptor -> entry
  std::size_t entries_ = 0;
};

}  // namespace waymark::place
