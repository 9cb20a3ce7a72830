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
// length). A loop between sessions not yet joined is a re-localisation: no
// prior can check it, and a street that looks like another one verifies as
// well as the right one, so it is held until `relocalise_agree` matches of
// different keyframes (within `relocalise_window` keyframes of the querying
// session) put the two sessions' frames within gate_m and
// `relocalise_deg` of each other; then they all join the graph. The
// graph's robust kernel (GNC) is the last word on every loop.
//
// Proximity: appearance alone misses most revisits on the other lane or the
// other way round, and every shared place left without a loop lets the two
// sessions drift apart there. Within a joined part of the graph, keyframes
// near the query's estimate are verified too, from the pose the graph
// implies; when a re-localisation joins a session, its keyframes before the
// join are searched that way once.
//
// One map's worker owns the stage (KeyframeStage's rule).
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>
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
  // Once the graph joins the query's session with others (or a session
  // with its own past), keyframes within `proximity_m` of the query's
  // current estimate are candidates too, verified by ICP from the pose the
  // graph implies: a revisit on the other lane or the other way round
  // whose appearance differs too much for the descriptor is still closed.
  // Same-session keyframes within PlaceOptions::exclude_recent_s are skipped.
  double proximity_m = 8.0;
  int proximity_verifications = 2;  // nearest first, after the appearance candidates
  // When a session joins another, this many of its earlier keyframes
  // without a loop (most recent first) look for loops by proximity.
  int rejoin_keyframes = 60;
  int relocalise_agree = 2;
  int relocalise_window = 30;
  double relocalise_deg = 5.0;
};

class LoopClosureStage final : public KeyframeStage {
 public:
  LoopClosureStage(map::MapId map, const LoopClosureOptions& options = {});
  ~LoopClosureStage() override;

  bool counts_loops() const override { return true; }
  StageResult on_keyframe(map::MapStore& store, const KeyframeCommitted& keyframe) override;

  const graph::PoseGraph& graph() const { return graph_; }
  // Input the graph refused (bad fixes, loops to keyframes it does not
  // hold), each with its reason; the graph stays as it was without them.
  const std::vector<std::string>& refusals() const { return refusals_; }

 private:
  // A verified match between sessions not yet joined, waiting for another
  // that agrees on where the one session's frame lies in the other's.
  struct PendingMatch {
    map::KeyframeId candidate = 0, query = 0;
    map::SessionId query_component = 0, candidate_component = 0;
    Eigen::Isometry3d from_T_to = Eigen::Isometry3d::Identity();
    graph::Matrix6d information = graph::Matrix6d::Identity();
    Eigen::Isometry3d candidate_frame_T_query_frame = Eigen::Isometry3d::Identity();
    std::size_t query_index = 0;  // nodes of the query session when it was found
  };

  struct Node {
    map::SessionId session = 0;
    double time = 0.0;
    double travelled_m = 0.0;  // along its session, from the session's first keyframe
    double speed_mps = 0.0;    // mean over the odometry step into it (0: none)
  };

  // Loads the stored graph; true when it holds loops or fixes, whose
  // optimisation the caller runs again (a kill may have come between the
  // stored loop and the stored poses).
  bool load_map(map::MapStore& store, map::KeyframeId except);
  // `at_stored_pose`: the node starts at the keyframe's stored pose (a
  // loaded map, whose stored poses are the optimiser's); else where its
  // odometry edge puts it from its predecessor.
  void add_keyframe(const map::Keyframe& keyframe, const std::optional<map::Edge>& odometry,
                    bool at_stored_pose = false);
  // The doubt about where along the odometry step into a node the sensor
  // was at `alpha` of the step's duration `span` (node frame, m^2).
  Eigen::Matrix3d along_track_covariance(const map::Edge& odometry, double span,
                                         double alpha) const;
  void add_fixes(const map::Keyframe& keyframe, const std::optional<map::Edge>& odometry);
  // Stored loops whose two keyframes are both in the graph now join it.
  void add_waiting_loops();
  void check_event(map::MapStore& store, const KeyframeCommitted& event) const;
  // Keyframes near the query's current estimate in the same connected part
  // of the graph, nearest first, with the pose the graph implies; none that
  // is in `skip`.
  std::vector<place::PlaceCandidate> proximity_candidates(
      const map::Keyframe& keyframe, const std::set<map::KeyframeId>& skip) const;
  bool gate(map::KeyframeId query, map::KeyframeId candidate,
            const Eigen::Matrix4d& T_candidate_query) const;
  map::SessionId component(map::SessionId session) const;
  void join(map::SessionId a, map::SessionId b);
  StageResult optimise(map::MapStore& store);
  // Holds a re-localisation; returns the matches to add (all agreeing ones,
  // this one included) once enough agree, none before.
  std::vector<PendingMatch> relocalise(const PendingMatch& match);
  bool add_loop(map::MapStore& store, const PendingMatch& match);
  struct Attempt {
    bool added = false;   // a loop (or a held re-localisation's loops) joined the graph
    bool joined = false;  // and it joined the query's session to another
  };
  // Verifies `candidates` for `keyframe` in order; the first that passes
  // the gate (and, between sessions not yet joined, the re-localisation
  // agreement) joins the graph.
  Attempt close_loop(map::MapStore& store, const map::Keyframe& keyframe,
                     const std::vector<place::PlaceCandidate>& candidates, StageResult& result);
  // Proximity loops for the session's keyframes without one (see
  // rejoin_keyframes); optimises when any joined. True when any did.
  bool close_session_by_proximity(map::MapStore& store, map::SessionId session,
                                  StageResult& result);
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
  std::set<map::KeyframeId> looped_;      // keyframes at either end of a loop this stage added
  std::vector<map::EdgeId> loop_edges_;   // stored ids, in add_loop order
  std::vector<map::Edge> waiting_loops_;  // stored, to a keyframe not yet in the graph
  std::set<std::size_t> rejected_;        // loop indices the graph refused
  int keyframes_with_fixes_ = 0;
  std::vector<std::string> refusals_;
  std::vector<PendingMatch> pending_;
  std::map<map::SessionId, std::size_t> session_nodes_;
};

}  // namespace waymark::mapping
