#pragma once
// A map's keyframes as places, for re-localisation: where in the map was a
// scan taken? Candidates come from the place database (core/place), each is
// verified by registration against the keyframe's cloud, and a verified one
// gives the scan's pose in the map frame. Behind `waymark map query` and the
// QueryPlace RPC.
//
// Not thread-safe: the MapBuilder holds one per map behind its lock.
#include <Eigen/Geometry>
#include <cstdint>
#include <string>
#include <vector>

#include "map/map_store.hpp"
#include "place/place_database.hpp"
#include "place/verify.hpp"

namespace waymark::mapping {

struct PlaceMatch {
  map::SessionId session = 0;
  map::KeyframeId keyframe = 0;
  double score = 0.0;    // 1 - scan-context distance (1: identical structure)
  double fitness = 0.0;  // the verifying registration's
  double rmse_m = 0.0;
  std::string method;  // registration method that verified it
  Eigen::Isometry3d T_map_scan = Eigen::Isometry3d::Identity();
};

struct PlaceIndexOptions {
  place::PlaceOptions place;
  place::ScanContextOptions context;
  place::VerifyOptions verify;
  int verify_at_most = 8;  // candidates verified per query, best first
};

class PlaceIndex {
 public:
  explicit PlaceIndex(map::MapId map, const PlaceIndexOptions& options = {});

  // Takes in the keyframes stored since the last refresh (their poses are
  // read again at every query, so moved keyframes are followed).
  void refresh(map::MapStore& store);
  // Verified matches, best first (at most top_k); empty when none verifies.
  std::vector<PlaceMatch> query(map::MapStore& store, const PointCloud& scan, int top_k);

  std::size_t size() const { return places_.size(); }

 private:
  map::MapId map_;
  PlaceIndexOptions options_;
  place::PlaceDatabase places_;
  map::KeyframeId last_added_ = 0;
};

}  // namespace waymark::mapping
