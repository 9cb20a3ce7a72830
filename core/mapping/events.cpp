#include "mapping/events.hpp"

#include <cstdio>
#include <sstream>

#include "common/error.hpp"
#include "tiles/tile_key.hpp"

namespace waymark::mapping {

EventBus::Subscription EventBus::subscribe(Handler handler) {
  const std::lock_guard lock(mutex_);
  const Subscription id = next_++;
  handlers_.emplace(id, std::move(handler));
  return id;
}

void EventBus::unsubscribe(Subscription subscription) {
  std::unique_lock lock(mutex_);
  handlers_.erase(subscription);
  delivered_.wait(lock, [&] { return !delivering_elsewhere(subscription); });
}

void EventBus::publish(const MapEvent& event) const {
  // Handlers are copied out so one may unsubscribe (or another subscribe)
  // while the event is delivered without deadlocking on the lock; each
  // delivery is registered, so that an unsubscribe waits for it.
  std::vector<std::pair<Subscription, Handler>> handlers;
  {
    const std::lock_guard lock(mutex_);
    handlers.reserve(handlers_.size());
    for (const auto& entry : handlers_) handlers.emplace_back(entry);
  }
  for (const auto& [subscription, handler] : handlers) {
    if (!begin_delivery(subscription)) continue;  // unsubscribed meanwhile
    struct Delivery {
      const EventBus& bus;
      Subscription subscription;
      ~Delivery() { bus.end_delivery(subscription); }
    } delivery{*this, subscription};
    handler(event);
  }
}

bool EventBus::begin_delivery(Subscription subscription) const {
  const std::lock_guard lock(mutex_);
  if (!handlers_.contains(subscription)) return false;
  delivering_.emplace(subscription, std::this_thread::get_id());
  return true;
}

void EventBus::end_delivery(Subscription subscription) const {
  {
    const std::lock_guard lock(mutex_);
    const auto [first, last] = delivering_.equal_range(subscription);
    for (auto it = first; it != last; ++it) {
      if (it->second == std::this_thread::get_id()) {
        delivering_.erase(it);
        break;
      }
    }
  }
  delivered_.notify_all();
}

bool EventBus::delivering_elsewhere(Subscription subscription) const {
  const auto [first, last] = delivering_.equal_range(subscription);
  for (auto it = first; it != last; ++it)
    if (it->second != std::this_thread::get_id()) return true;
  return false;
}

}  // namespace waymark::mapping

namespace waymark::mapping {

namespace {

std::string pose_text(const Eigen::Isometry3d& pose) {
  const Eigen::Vector3d t = pose.translation();
  const Eigen::Quaterniond q(pose.linear());
  char text[256];
  std::snprintf(text, sizeof text, "%.17g %.17g %.17g %.17g %.17g %.17g %.17g", t.x(), t.y(), t.z(),
                q.w(), q.x(), q.y(), q.z());
  return text;
}

bool read_pose(std::istream& in, Eigen::Isometry3d& pose) {
  double tx = 0, ty = 0, tz = 0, qw = 1, qx = 0, qy = 0, qz = 0;
  if (!(in >> tx >> ty >> tz >> qw >> qx >> qy >> qz)) return false;
  Eigen::Quaterniond q(qw, qx, qy, qz);
  if (!(q.norm() > 0.5 && q.norm() < 2.0)) return false;
  pose = Eigen::Isometry3d::Identity();
  pose.linear() = q.normalized().toRotationMatrix();
  pose.translation() = Eigen::Vector3d(tx, ty, tz);
  return true;
}

// Items after a fixed head, cut into payloads that fit.
std::vector<std::string> chunked(const std::string& head, const std::vector<std::string>& items) {
  std::vector<std::string> out;
  std::string current = head;
  for (const std::string& item : items) {
    if (current.size() + 1 + item.size() > kMaxPayloadBytes && current.size() > head.size()) {
      out.push_back(current);
      current = head;
    }
    current += " " + item;
  }
  if (current.size() > head.size() || out.empty()) out.push_back(current);
  return out;
}

}  // namespace

std::vector<std::string> encode_remote_event(const MapEvent& event) {
  if (const auto* k = std::get_if<KeyframeCommitted>(&event)) {
    char time[64];
    std::snprintf(time, sizeof time, "%.17g", k->timestamp);
    return {"wm1 k " + std::to_string(k->map) + " " + std::to_string(k->session) + " " +
            std::to_string(k->keyframe) + " " + std::to_string(k->sequence) + " " + time + " " +
            pose_text(k->pose)};
  }
  if (const auto* p = std::get_if<PosesOptimised>(&event)) {
    std::vector<std::string> items;
    for (const auto& [id, pose] : p->poses)
      items.push_back(std::to_string(id) + " " + pose_text(pose));
    return chunked("wm1 p " + std::to_string(p->map), items);
  }
  const auto& t = std::get<TilesChanged>(event);
  std::vector<std::string> items;
  for (const map::TileChange& c : t.tiles) {
    items.push_back(std::to_string(tiles::pack_tile_key(c.key)) + " " + std::to_string(c.version) +
                    " " + (c.removed ? "1" : "0"));
  }
  return chunked("wm1 t " + std::to_string(t.map) + " " + std::to_string(t.map_version), items);
}

std::optional<MapEvent> decode_remote_event(const std::string& payload) {
  std::istringstream in(payload);
  std::string magic, kind;
  if (!(in >> magic >> kind) || magic != "wm1") return std::nullopt;
  try {
    if (kind == "k") {
      KeyframeCommitted k;
      if (!(in >> k.map >> k.session >> k.keyframe >> k.sequence >> k.timestamp))
        return std::nullopt;
      if (!read_pose(in, k.pose)) return std::nullopt;
      return k;
    }
    if (kind == "p") {
      PosesOptimised p;
      if (!(in >> p.map)) return std::nullopt;
      map::KeyframeId id = 0;
      while (in >> id) {
        Eigen::Isometry3d pose;
        if (!read_pose(in, pose)) return std::nullopt;
        p.poses.emplace_back(id, pose);
      }
      return p;
    }
    if (kind == "t") {
      TilesChanged t;
      if (!(in >> t.map >> t.map_version)) return std::nullopt;
      std::int64_t packed = 0, version = 0;
      int removed = 0;
      while (in >> packed >> version >> removed) {
        t.tiles.push_back({tiles::unpack_tile_key(packed, "a map event"), version, removed != 0});
      }
      return t;
    }
  } catch (const InputError&) {
    return std::nullopt;  // a tile key out of range
  }
  return std::nullopt;
}

}  // namespace waymark::mapping
