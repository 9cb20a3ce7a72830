#include "mapping/place_index.hpp"

#include <algorithm>
#include <limits>
#include <map>

namespace waymark::mapping {

PlaceIndex::PlaceIndex(map::MapId map, const PlaceIndexOptions& options)
    : map_(map), options_(options), places_(options.place, options.context) {}

void PlaceIndex::refresh(map::MapStore& store) {
  for (const map::KeyframeMeta& meta : store.list_keyframes(map_)) {
    if (meta.id <= last_added_) continue;
    const map::Keyframe keyframe = store.get_keyframe(meta.id);
    place::PlaceEntry entry;
    entry.id = keyframe.id;
    entry.session = keyframe.session;
    entry.time = keyframe.timestamp;
    entry.context = place::make_scan_context(keyframe.cloud, options_.context);
    places_.add(entry);
    last_added_ = meta.id;
  }
}

std::vector<PlaceMatch> PlaceIndex::query(map::MapStore& store, const PointCloud& scan, int top_k) {
  refresh(store);
  std::vector<PlaceMatch> matches;
  if (places_.size() == 0 || top_k <= 0) return matches;
  place::PlaceQuery query;
  query.session = -1;  // no session of the map: nothing is excluded as recent
  query.time = std::numeric_limits<double>::max();
  query.contexts = {place::make_scan_context(scan, options_.context)};
  const std::vector<place::PlaceCandidate> candidates = places_.query(query);
  std::map<map::KeyframeId, Eigen::Isometry3d> poses;
  for (const map::KeyframeMeta& k : store.list_keyframes(map_)) poses[k.id] = k.pose;
  int verified = 0;
  for (const place::PlaceCandidate& candidate : candidates) {
    if (verified++ >= options_.verify_at_most) break;
    const map::Keyframe keyframe = store.get_keyframe(candidate.id);
    const place::Verification v =
        place::verify_candidate(scan, keyframe.cloud, candidate, options_.verify);
    if (!v.accepted) continue;
    PlaceMatch m;
    m.session = keyframe.session;
    m.keyframe = keyframe.id;
    m.score = std::max(0.0, 1.0 - candidate.distance);
    m.fitness = v.fitness;
    m.rmse_m = v.rmse_m;
    m.method = v.method;
    m.T_map_scan = poses[keyframe.id] * Eigen::Isometry3d(v.T_candidate_query);
    matches.push_back(m);
  }
  std::stable_sort(matches.begin(), matches.end(),
                   [](const PlaceMatch& a, const PlaceMatch& b) { return a.fitness > b.fitness; });
  if (matches.size() > static_cast<std::size_t>(top_k))
    matches.resize(static_cast<std::size_t>(top_k));
  return matches;
}

}  // namespace waymark::mapping
