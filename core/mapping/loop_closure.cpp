#include "mapping/loop_closure.hpp"

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>

#include "common/error.hpp"
#include "odometry/se3.hpp"

namespace waymark::mapping {

LoopClosureStage::LoopClosureStage(map::MapId map, const LoopClosureOptions& options)
    : map_(map),
      options_(options),
      places_(options.place, options.context),
      graph_(options.graph) {}

LoopClosureStage::~LoopClosureStage() = default;

map::SessionId LoopClosureStage::component(map::SessionId session) const {
  auto it = joined_.find(session);
  if (it == joined_.end()) return session;
  map::SessionId root = it->second;
  while (true) {
    const auto next = joined_.find(root);
    if (next == joined_.end() || next->second == root) break;
    root = next->second;
  }
  joined_[session] = root;  // path compression
  return root;
}

void LoopClosureStage::join(map::SessionId a, map::SessionId b) {
  const map::SessionId ra = component(a), rb = component(b);
  if (ra != rb) joined_[std::max(ra, rb)] = std::min(ra, rb);
}

void LoopClosureStage::add_keyframe(const map::Keyframe& keyframe,
                                    const std::optional<map::Edge>& odometry, bool at_stored_pose) {
  Node node{keyframe.session, keyframe.timestamp, 0.0};
  if (const auto last = last_of_session_.find(keyframe.session); last != last_of_session_.end()) {
    // The step from the odometry edge (or both stored poses, in the
    // session's odometry frame): the predecessor's graph pose may be in
    // another frame since an optimisation moved it.
    const Node& before = nodes_[last->second];
    const bool chained = odometry && odometry->from == last->second;
    const auto stored_before = stored_.find(last->second);
    const double step =
        chained ? odometry->from_T_to.translation().norm()
        : stored_before != stored_.end()
            ? (keyframe.pose.translation() - stored_before->second.translation()).norm()
            : 0.0;
    node.travelled_m = before.travelled_m + step;
    if (chained && keyframe.timestamp > before.time + 1e-6)
      node.speed_mps = step / (keyframe.timestamp - before.time);
  }
  // A new node starts where its odometry edge puts it from the predecessor's
  // optimised pose: its stored pose is still the drifted one when the
  // optimiser moved the predecessor since.
  Eigen::Isometry3d initial = keyframe.pose;
  if (odometry && !at_stored_pose) {
    if (const auto from = graph_.pose(odometry->from)) initial = *from * odometry->from_T_to;
  }
  if (const graph::Status s =
          graph_.add_node(keyframe.id, initial, keyframe.timestamp, keyframe.session);
      !s) {
    refusals_.push_back(s.reason);
    return;
  }
  if (odometry) {
    const graph::Status s = graph_.add_odometry(odometry->from, odometry->to, odometry->from_T_to,
                                                odometry->information);
    if (!s) refusals_.push_back(s.reason);
  }
  nodes_[keyframe.id] = node;
  ++session_nodes_[keyframe.session];
  add_fixes(keyframe, odometry);
  stored_[keyframe.id] = keyframe.pose;
  last_of_session_[keyframe.session] = keyframe.id;
  if (!waiting_loops_.empty()) add_waiting_loops();
  session_length_m_[keyframe.session] = node.travelled_m;

  place::PlaceEntry entry;
  entry.id = keyframe.id;
  entry.session = keyframe.session;
  entry.time = keyframe.timestamp;
  entry.context = place::make_scan_context(keyframe.cloud, options_.context);
  places_.add(entry);
}

// Constant speed through a step is what the tie assumes; where the speed
// changes from the step before to this one (braking into a corner, speeding
// out of it) the sensor was somewhere else along the step at the fix's time.
// That doubt lies along the step, so the fix keeps its weight across it:
// sigma along = |speed change| x the step's duration x 4 alpha (1 - alpha)
// / 2, zero at either keyframe (measured on the sim's urban loop, 10 m
// keyframes: up to 0.65 m off half way, 0.53-1.06 m by this).
Eigen::Matrix3d LoopClosureStage::along_track_covariance(const map::Edge& odometry, double span,
                                                         double alpha) const {
  const Eigen::Vector3d chord = odometry.from_T_to.translation();
  const auto from = nodes_.find(odometry.from);
  if (from == nodes_.end() || !(from->second.speed_mps > 0.0) || chord.norm() < 1e-3 ||
      alpha <= 0.0 || alpha >= 1.0)
    return Eigen::Matrix3d::Zero();
  const double change = std::abs(chord.norm() / span - from->second.speed_mps);
  const double sigma = 0.5 * change * span * 4.0 * alpha * (1.0 - alpha);
  const Eigen::Vector3d along = odometry.from_T_to.linear().transpose() * chord.normalized();
  return sigma * sigma * along * along.transpose();
}

// A keyframe's fixes were taken between the previous keyframe and this one
// (or just after it): each is tied to the node through the odometry step,
// interpolated along its screw to the fix's time (at 10 m/s a fix
// 0.5 s off its keyframe is 5 m off, far above an RTK sigma).
void LoopClosureStage::add_fixes(const map::Keyframe& keyframe,
                                 const std::optional<map::Edge>& odometry) {
  std::optional<double> previous_time;
  if (odometry) {
    if (const auto from = nodes_.find(odometry->from); from != nodes_.end())
      previous_time = from->second.time;
  }
  for (const map::GnssFix& fix : keyframe.gnss) {
    graph::GnssObservation observation{keyframe.id, fix.time, fix.position, fix.sigma_enu_m};
    const double span = previous_time ? keyframe.timestamp - *previous_time : 0.0;
    if (odometry && span > 1e-6 && std::isfinite(fix.time)) {
      // 0 at the previous keyframe, 1 at this one; a little extrapolation
      // either side, no more. Constant speed: where a car brakes into or
      // speeds out of a corner within the step, a fix half way in time is
      // up to 0.6 m from this (10 m keyframes, the sim's urban loop), and
      // the graph's kernel rejects it.
      const double alpha = std::clamp((fix.time - *previous_time) / span, -1.0, 2.0);
      // Along the step's screw (constant velocity and turn rate in the
      // sensor's frame), not its chord: half way round a 10 m corner of 65
      // degrees the chord's middle is 1.5 m inside the arc driven.
      const Eigen::Isometry3d& step = odometry->from_T_to;  // previous_T_this
      const Eigen::Isometry3d previous_T_sensor = odometry::scale_motion(step, alpha);
      observation.node_T_sensor = step.inverse() * previous_T_sensor;
      observation.tie_covariance = along_track_covariance(*odometry, span, alpha);
    }
    if (const graph::Status s = graph_.add_gnss(observation); !s)
      refusals_.push_back("keyframe " + std::to_string(keyframe.id) + ": " + s.reason);
  }
}

// Refuses work that is not this map's: a keyframe of another map's session
// would join two maps' graphs.
void LoopClosureStage::check_event(map::MapStore& store, const KeyframeCommitted& event) const {
  const std::string what = "keyframe " + std::to_string(event.keyframe);
  if (event.map != map_) {
    throw InputError(what, "belongs to map " + std::to_string(event.map) + ", not to the map " +
                               std::to_string(map_) + " this stage serves");
  }
  const map::SessionInfo session = store.get_session(event.session);
  if (session.map != map_) {
    throw InputError(what, "its session " + std::to_string(event.session) + " is of map " +
                               std::to_string(session.map) + ", not of map " +
                               std::to_string(map_));
  }
  if (nodes_.count(event.keyframe)) throw InputError(what, "is already in the graph");
}

// The map as stored (a resumed session, another session of an existing map):
// its keyframes join the database and the graph with the stored edges.
bool LoopClosureStage::load_map(map::MapStore& store, map::KeyframeId except) {
  loaded_ = true;
  std::map<map::KeyframeId, map::Edge> odometry_into;
  std::vector<map::Edge> loops;
  for (const map::Edge& e : store.list_edges(map_)) {
    if (e.kind == map::EdgeKind::kOdometry) {
      odometry_into[e.to] = e;
    } else {
      loops.push_back(e);
    }
  }
  // Keyframes whose map-level work no run has committed are left out: they
  // come through on_keyframe (the map's worker catches up on them: a new
  // owner, or the next start after a drain), which queries them for loops.
  // The keyframes are listed before the unworked ones: a session of the map
  // may commit one between the two reads, and listed after it would join
  // the graph here and again through on_keyframe ("already in the graph").
  // Listed first, a keyframe the list holds is in the unworked read unless
  // its work was done, which only this stage's worker does now.
  const std::vector<map::KeyframeMeta> keyframes = store.list_keyframes(map_);
  std::set<map::KeyframeId> pending;
  for (const map::KeyframeId id : store.unworked_keyframes(map_)) pending.insert(id);
  for (const map::KeyframeMeta& meta : keyframes) {
    if (meta.id == except || pending.count(meta.id) != 0) continue;
    const auto edge = odometry_into.find(meta.id);
    // At its stored pose: chained from the first keyframe by odometry it
    // would undo every optimisation stored before (and be written back so).
    add_keyframe(store.get_keyframe(meta.id),
                 edge == odometry_into.end() ? std::nullopt : std::optional(edge->second), true);
  }
  // A loop to a keyframe whose work is still to come waits for it: its
  // search then finds the stored loop in the graph instead of storing it again.
  waiting_loops_ = std::move(loops);
  add_waiting_loops();
  return graph_.loop_edges() > 0 || graph_.gnss_fixes() > 0;
}

void LoopClosureStage::add_waiting_loops() {
  std::erase_if(waiting_loops_, [&](const map::Edge& loop) {
    if (!nodes_.count(loop.from) || !nodes_.count(loop.to)) return false;
    if (const graph::Status s =
            graph_.add_loop(loop.from, loop.to, loop.from_T_to, loop.information);
        !s) {
      refusals_.push_back("stored loop " + std::to_string(loop.id) + ": " + s.reason);
      return true;
    }
    loop_edges_.push_back(loop.id);
    join(nodes_.at(loop.from).session, nodes_.at(loop.to).session);
    return true;
  });
}

bool LoopClosureStage::gate(map::KeyframeId query, map::KeyframeId candidate,
                            const Eigen::Matrix4d& T_candidate_query) const {
  const Node& q = nodes_.at(query);
  const Node& c = nodes_.at(candidate);
  if (component(q.session) != component(c.session)) return true;  // re-localisation
  const double travelled = q.session == c.session ? std::abs(q.travelled_m - c.travelled_m)
                                                  : std::min(session_length_m_.at(q.session),
                                                             session_length_m_.at(c.session));
  const auto map_T_query = graph_.pose(query);
  const auto map_T_candidate = graph_.pose(candidate);
  if (!map_T_query || !map_T_candidate) return false;
  return place::loop_discrepancy_m(*map_T_query, *map_T_candidate, T_candidate_query) <=
         options_.gate_m + options_.gate_fraction * travelled;
}

std::vector<place::PlaceCandidate> LoopClosureStage::proximity_candidates(
    const map::Keyframe& keyframe, const std::set<map::KeyframeId>& skip) const {
  std::vector<place::PlaceCandidate> near;
  const auto map_T_query = graph_.pose(keyframe.id);
  if (!map_T_query || options_.proximity_m <= 0.0 || options_.proximity_verifications <= 0)
    return near;
  const map::SessionId part = component(keyframe.session);
  std::vector<std::pair<double, place::PlaceCandidate>> scored;
  for (const auto& [id, node] : nodes_) {
    if (id == keyframe.id || skip.count(id) || component(node.session) != part) continue;
    if (node.session == keyframe.session &&
        node.time > keyframe.timestamp - options_.place.exclude_recent_s)
      continue;
    const auto map_T_candidate = graph_.pose(id);
    if (!map_T_candidate) continue;
    const double d = (map_T_candidate->translation() - map_T_query->translation()).norm();
    if (d > options_.proximity_m) continue;
    place::PlaceCandidate c;
    c.id = id;
    c.session = node.session;
    c.time = node.time;
    c.source = "proximity";
    c.has_pose = true;
    c.pose = (map_T_candidate->inverse() * *map_T_query).matrix();
    scored.emplace_back(d, c);
  }
  std::sort(scored.begin(), scored.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  const std::size_t keep =
      std::min(scored.size(), static_cast<std::size_t>(options_.proximity_verifications));
  for (std::size_t i = 0; i < keep; ++i) near.push_back(scored[i].second);
  return near;
}

StageResult LoopClosureStage::on_keyframe(map::MapStore& store, const KeyframeCommitted& event) {
  // A process killed between a loop's edge and the poses it moved (the
  // graph.* fault points) left a stored loop the stored poses do not
  // follow: the loaded graph is optimised once, from the stored poses
  // (where nothing was lost that is a no-op within the write threshold).
  const bool reoptimise = !loaded_ && load_map(store, event.keyframe);
  check_event(store, event);
  const map::Keyframe keyframe = store.get_keyframe(event.keyframe);
  if (keyframe.session != event.session)
    throw InputError("keyframe " + std::to_string(event.keyframe),
                     "is of session " + std::to_string(keyframe.session) + ", not " +
                         std::to_string(event.session));
  add_keyframe(keyframe, event.odometry_edge);
  if (!nodes_.count(keyframe.id)) return {};  // refused (see refusals())
  if (!keyframe.gnss.empty()) ++keyframes_with_fixes_;

  StageResult result;
  place::PlaceQuery query;
  query.id = keyframe.id;
  query.session = keyframe.session;
  query.time = keyframe.timestamp;
  query.contexts = {place::make_scan_context(keyframe.cloud, options_.context)};
  std::vector<place::PlaceCandidate> candidates = places_.query(query);
  if (candidates.size() > static_cast<std::size_t>(options_.max_verifications))
    candidates.resize(static_cast<std::size_t>(options_.max_verifications));
  std::set<map::KeyframeId> by_appearance;
  for (const place::PlaceCandidate& c : candidates) by_appearance.insert(c.id);
  for (const place::PlaceCandidate& c : proximity_candidates(keyframe, by_appearance))
    candidates.push_back(c);
  const Attempt attempt = close_loop(store, keyframe, candidates, result);
  bool new_loop = attempt.added;
  if (attempt.joined) {
    // The query's session just joined another: its keyframes before this
    // one were searched by appearance only. From the joined graph, each of
    // them (most recent first) looks for loops near where it now lies.
    StageResult optimised = optimise(store);
    result.loops_rejected += optimised.loops_rejected;
    result.loops_withdrawn += optimised.loops_withdrawn;
    new_loop = close_session_by_proximity(store, keyframe.session, result) || new_loop;
  }
  const bool gnss_due = !keyframe.gnss.empty() && options_.gnss_optimize_every > 0 &&
                        keyframes_with_fixes_ % options_.gnss_optimize_every == 0;
  if (new_loop || gnss_due || reoptimise) {
    StageResult optimised = optimise(store);
    result.loops_rejected += optimised.loops_rejected;
    result.loops_withdrawn += optimised.loops_withdrawn;
  }
  result.moved = unstored_poses();
  return result;
}

LoopClosureStage::Attempt LoopClosureStage::close_loop(
    map::MapStore& store, const map::Keyframe& keyframe,
    const std::vector<place::PlaceCandidate>& candidates, StageResult& result) {
  Attempt attempt;
  for (const place::PlaceCandidate& candidate : candidates) {
    const map::Keyframe other = store.get_keyframe(candidate.id);
    const place::Verification v =
        place::verify_candidate(keyframe.cloud, other.cloud, candidate, options_.verify);
    if (!v.accepted) continue;
    if (!gate(keyframe.id, candidate.id, v.T_candidate_query)) {
      ++result.loops_rejected;
      continue;
    }
    PendingMatch match;
    match.candidate = candidate.id;
    match.query = keyframe.id;
    match.from_T_to = Eigen::Isometry3d(v.T_candidate_query);
    match.information = v.information;
    std::vector<PendingMatch> to_add{match};
    const bool relocalising = component(keyframe.session) != component(other.session);
    if (relocalising) {
      match.query_component = component(keyframe.session);
      match.candidate_component = component(other.session);
      match.candidate_frame_T_query_frame =
          *graph_.pose(candidate.id) * match.from_T_to * graph_.pose(keyframe.id)->inverse();
      match.query_index = session_nodes_[keyframe.session];
      to_add = relocalise(match);
      if (to_add.empty()) continue;  // held: the next keyframes may confirm it
    }
    std::size_t added = 0;
    for (const PendingMatch& m : to_add) added += add_loop(store, m) ? 1 : 0;
    if (added == 0) continue;
    result.loops_accepted += added;
    attempt.added = true;
    attempt.joined = relocalising;
    break;  // one loop a keyframe: the next keyframes add more where it holds
  }
  return attempt;
}

bool LoopClosureStage::close_session_by_proximity(map::MapStore& store, map::SessionId session,
                                                  StageResult& result) {
  std::vector<map::KeyframeId> earlier;
  for (const auto& [id, node] : nodes_) {
    if (node.session == session && !looped_.count(id)) earlier.push_back(id);
  }
  std::reverse(earlier.begin(), earlier.end());
  if (earlier.size() > static_cast<std::size_t>(std::max(0, options_.rejoin_keyframes)))
    earlier.resize(static_cast<std::size_t>(std::max(0, options_.rejoin_keyframes)));
  bool added = false;
  for (const map::KeyframeId id : earlier) {
    const std::vector<place::PlaceCandidate> near =
        proximity_candidates(store.get_keyframe(id), {});
    if (near.empty()) continue;
    added = close_loop(store, store.get_keyframe(id), near, result).added || added;
  }
  if (added) {
    StageResult optimised = optimise(store);
    result.loops_rejected += optimised.loops_rejected;
    result.loops_withdrawn += optimised.loops_withdrawn;
  }
  return added;
}

std::vector<LoopClosureStage::PendingMatch> LoopClosureStage::relocalise(
    const PendingMatch& match) {
  // Drop matches of this pair of sessions too old to compare (the querying
  // session's own drift grows with the keyframes between).
  std::erase_if(pending_, [&](const PendingMatch& p) {
    return component(nodes_.at(p.query).session) != p.query_component ||
           component(nodes_.at(p.candidate).session) != p.candidate_component ||
           (p.query_component == match.query_component &&
            match.query_index >
                p.query_index + static_cast<std::size_t>(options_.relocalise_window));
  });
  std::vector<PendingMatch> agreeing{match};
  std::set<map::KeyframeId> queries{match.query};
  for (const PendingMatch& p : pending_) {
    if (p.query_component != match.query_component ||
        p.candidate_component != match.candidate_component || queries.count(p.query))
      continue;
    const Eigen::Isometry3d delta =
        p.candidate_frame_T_query_frame.inverse() * match.candidate_frame_T_query_frame;
    if (delta.translation().norm() > options_.gate_m ||
        Eigen::AngleAxisd(delta.linear()).angle() * 180.0 / M_PI > options_.relocalise_deg)
      continue;
    agreeing.push_back(p);
    queries.insert(p.query);
  }
  if (static_cast<int>(agreeing.size()) < options_.relocalise_agree) {
    pending_.push_back(match);
    return {};
  }
  std::erase_if(pending_, [&](const PendingMatch& p) {
    return p.query_component == match.query_component &&
           p.candidate_component == match.candidate_component;
  });
  return agreeing;
}

bool LoopClosureStage::add_loop(map::MapStore& store, const PendingMatch& match) {
  if (const graph::Status s =
          graph_.add_loop(match.candidate, match.query, match.from_T_to, match.information);
      !s) {
    refusals_.push_back(s.reason);
    return false;
  }
  map::Edge edge;
  edge.from = match.candidate;
  edge.to = match.query;
  edge.kind = map::EdgeKind::kLoop;
  edge.from_T_to = match.from_T_to;
  edge.information = match.information;
  loop_edges_.push_back(store.add_edge(edge));
  looped_.insert(match.query);
  looped_.insert(match.candidate);
  join(nodes_.at(match.query).session, nodes_.at(match.candidate).session);
  return true;
}

// Every node whose graph pose differs from the stored one goes back to the
// store: those the optimiser moved, and a new one the graph placed from its
// optimised predecessor (the store then holds what the graph holds).
std::vector<std::pair<map::KeyframeId, Eigen::Isometry3d>> LoopClosureStage::unstored_poses() {
  std::vector<std::pair<map::KeyframeId, Eigen::Isometry3d>> moved;
  for (const auto& [id, pose] : graph_.poses()) {
    Eigen::Isometry3d& stored = stored_[id];
    const Eigen::Isometry3d delta = stored.inverse() * pose;
    if (delta.translation().norm() < 1e-3 && Eigen::AngleAxisd(delta.linear()).angle() < 1e-4)
      continue;
    stored = pose;
    moved.emplace_back(id, pose);
  }
  return moved;
}

// Runs the graph; loops it now refuses leave the store (counted as
// rejected and withdrawn: they had been counted as accepted, this keyframe's
// or an earlier one's).
StageResult LoopClosureStage::optimise(map::MapStore& store) {
  StageResult result;
  const graph::OptimizeReport report = graph_.optimize();
  if (!report.ok) return result;
  for (const graph::RejectedEdge& r : report.rejected_loops) {
    if (!rejected_.insert(r.index).second || r.index >= loop_edges_.size()) continue;
    store.remove_edge(loop_edges_[r.index]);
    ++result.loops_rejected;
    ++result.loops_withdrawn;
  }
  if (const auto origin = graph_.origin(); origin && !store.get_map(map_).origin)
    store.set_geodetic_origin(map_, *origin);
  return result;
}

}  // namespace waymark::mapping
