#pragma once
// The map-level stage that makes many drives one map: every committed
// keyframe is looked up in the map's place database (core/place), the best
// candidates are verified by registration, verified loops join the pose
// graph (core/graph) with the odometry edges and GNSS fixes, and the graph
// is optimised; the keyframes it moves are handed back for re-tiling.
//
// Drift gate: a verified loop within one session, or between sessions the
// graph already joins, must put the keyframe within what odometry can have
// drifted (gate_m + gate_fraction x the distance travelled between the two
// keyframes; between sessions, gate_m + gate_fraction x the shorter one's
// length). A loop between sessions not yet joined is a re-localisation and
// is taken on its verification alone; the graph's robust kernel (GNC) is
// the last word on every loop.
//
// One map's worker owns the stage (KeyframeStage's rule).
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <vector>

#include "graph/pose_graph.hpp"
#include "mapping/map_work.hpp"
#include "place/place_database.hpp"
#include "place/verify.hpp"

namespace waymark::mapping {

struct LoopClosureOptions {
  place::PlaceOptions place;
  place::ScanContextOptions context;
  place::VerifyOptions verify;
  graph::PoseGraphOptions graph;
  int max_verifications = 3;  // candidates verified per keyframe, best first
  double gate_m = 2.0;
  double gate_fraction = 0.05;
  int gnss_optimize_every = 10;  // keyframes with new fixes between optimisations
};

class LoopClosureStage final : public KeyframeStage {
 public:
  LoopClosureStage(map::MapId map, const LoopClosureOptions& options = {});
  ~LoopClosureStage() override;

  bool counts_loops() const override { return true; }
  StageResult on_keyframe(map::MapStore& store, const KeyframeCommitted& keyframe) override;

  const graph::PoseGraph& graph() const { return graph_; }

 private:
  struct Node {
    map::SessionId session = 0;
    double travelled_m = 0.0;  // along its session, from the session's first keyframe
  };

  void load_map(map::MapStore& store, map::KeyframeId except);
  void add_keyframe(const map::Keyframe& keyframe, const std::optional<map::Edge>& odometry);
  bool gate(map::KeyframeId query, map::KeyframeId candidate,
            const Eigen::Matrix4d& T_candidate_query) const;
  map::SessionId component(map::SessionId session) const;
  void join(map::SessionId a, map::SessionId b);
  StageResult optimise(map::MapStore& store);
  std::vector<std::pair<map::KeyframeId, Eigen::Isometry3d>> unstored_poses();

  map::MapId map_;
  LoopClosureOptions options_;
  place::PlaceDatabase places_;
  graph::PoseGraph graph_;
  bool loaded_ = false;
  std::map<map::KeyframeId, Node> nodes_;
  std::map<map::KeyframeId, Eigen::Isometry3d> stored_;  // each node's pose in the store
  std::map<map::SessionId, map::KeyframeId> last_of_session_;
  std::map<map::SessionId, double> session_length_m_;
  mutable std::map<map::SessionId, map::SessionId> joined_;  // union-find parents
  std::vector<map::EdgeId> loop_edges_;                      // stored ids, in add_loop order
  std::set<std::size_t> rejected_;                           // loop indices the graph refused
  int keyframes_with_fixes_ = 0;
};

}  // namespace waymark::mapping
