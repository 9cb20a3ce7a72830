// Fuzz target: the map events replicas send each other through the shared
// store's notifications (decode_remote_event; any process that can reach
// the database can send one).
// Contract: a payload either decodes to an event or is refused (nullopt),
// never a crash; a decoded event encodes to payloads that decode to the same
// event again.
#include <cstdint>
#include <cstdlib>
#include <string>
#include <variant>

#include "mapping/events.hpp"

namespace {

namespace mapping = waymark::mapping;

bool same_pose(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return (a.matrix() - b.matrix()).cwiseAbs().maxCoeff() <= 1e-9 * (1.0 + a.matrix().norm());
}

bool same(const mapping::MapEvent& a, const mapping::MapEvent& b) {
  if (a.index() != b.index()) return false;
  if (const auto* k = std::get_if<mapping::KeyframeCommitted>(&a)) {
    const auto& l = std::get<mapping::KeyframeCommitted>(b);
    return k->map == l.map && k->session == l.session && k->keyframe == l.keyframe &&
           k->sequence == l.sequence && k->timestamp == l.timestamp && same_pose(k->pose, l.pose);
  }
  if (const auto* p = std::get_if<mapping::PosesOptimised>(&a)) {
    const auto& q = std::get<mapping::PosesOptimised>(b);
    if (p->map != q.map || p->poses.size() != q.poses.size()) return false;
    for (std::size_t i = 0; i < p->poses.size(); ++i) {
      if (p->poses[i].first != q.poses[i].first ||
          !same_pose(p->poses[i].second, q.poses[i].second))
        return false;
    }
    return true;
  }
  const auto& t = std::get<mapping::TilesChanged>(a);
  const auto& u = std::get<mapping::TilesChanged>(b);
  if (t.map != u.map || t.map_version != u.map_version || t.tiles.size() != u.tiles.size())
    return false;
  for (std::size_t i = 0; i < t.tiles.size(); ++i) {
    if (t.tiles[i].key != u.tiles[i].key || t.tiles[i].version != u.tiles[i].version ||
        t.tiles[i].removed != u.tiles[i].removed)
      return false;
  }
  return true;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string payload(reinterpret_cast<const char*>(data), size);
  const std::optional<mapping::MapEvent> event = mapping::decode_remote_event(payload);
  if (!event) return 0;
  const std::vector<std::string> again = mapping::encode_remote_event(*event);
  // One payload when it fits (small inputs always do): it must read back the same.
  if (again.size() != 1) return 0;
  const std::optional<mapping::MapEvent> back = mapping::decode_remote_event(again[0]);
  if (!back || !same(*event, *back)) std::abort();
  return 0;
}
