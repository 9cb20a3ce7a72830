#pragma once
// Bidirectional descriptor matching: a pair is kept only when each side is
// the other's nearest neighbour (among keypoints of the same polarity) and
// the nearest is clearly closer than the second nearest.
#include <vector>

namespace waymark::aerial {

struct DescriptorSet {
  int size = 0;               // floats per descriptor
  std::vector<float> values;  // count() * size
  std::vector<int> polarity;  // one per descriptor
  std::size_t count() const { return polarity.size(); }
  const float* at(std::size_t i) const {
    return values.data() + i * static_cast<std::size_t>(size);
  }
};

struct Match {
  int source = 0;
  int target = 0;
  float distance = 0.0f;  // Euclidean, descriptor space
  float ratio = 0.0f;     // nearest / second nearest (source side)
};

// max_ratio: the nearest-neighbour distance ratio test (Lowe); 1 disables it.
std::vector<Match> match_bidirectional(const DescriptorSet& source, const DescriptorSet& target,
                                       float max_ratio);

// Candidate pairs for a RANSAC that can afford many outliers: each source
// descriptor's k nearest target descriptors and each target descriptor's k
// nearest source descriptors (same polarity), without duplicates, closest
// first. Where descriptors are weak (sparse clouds) the right partner is
// often second or third, not first.
std::vector<Match> match_candidates(const DescriptorSet& source, const DescriptorSet& target,
                                    int k);

}  // namespace waymark::aerial
