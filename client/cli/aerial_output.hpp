#pragma once
// The JSON `align-aerial` prints for an alignment, the same whether it ran
// here (UAV against a LiDAR cloud) or on a server (UAV against a map's tiles,
// whose points then stand for the LiDAR cloud): scripts read one layout.
#include <cstddef>

#include "aerial/align_aerial.hpp"
#include "output.hpp"

namespace waymark::cli {

// A matrix as one JSON array, row after row.
template <typename Matrix>
Json row_major(const Matrix& m) {
  Json out = Json::array();
  for (int r = 0; r < m.rows(); ++r)
    for (int c = 0; c < m.cols(); ++c) out.push_back(m(r, c));
  return out;
}

inline Json aerial_result_json(const aerial::AerialResult& r, std::size_t uav_points,
                               std::size_t lidar_points) {
  Json j;
  j["scale"] = r.scale;
  j["transform"] = row_major(r.transform);
  j["rotation"] = row_major(r.rotation);
  j["translation"] = row_major(r.translation);
  j["matches"] = r.matches;
  j["ms"] = r.ms;
  j["converged"] = r.converged;
  j["reason"] = r.reason;
  j["method"] = r.method;
  j["candidate_matches"] = r.candidate_matches;
  j["keypoints"] = {r.source_keypoints, r.target_keypoints};
  j["correlation"] = r.correlation;
  j["rms"] = r.rms;
  j["fitness"] = r.fitness;
  j["observability"] = r.observability;
  j["uav_points"] = uav_points;
  j["lidar_points"] = lidar_points;
  return j;
}

}  // namespace waymark::cli
