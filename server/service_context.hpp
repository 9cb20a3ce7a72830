#pragma once
// What every handler shares: the mapping facade (core/mapping), store
// connections for the server's own calls, the key checker, the registry of
// open sessions, the limits and the drain flag.
#include <atomic>
#include <condition_variable>
#include <map>
#include <mutex>
#include <string>
#include <utility>

#include "auth.hpp"
#include "call_slots.hpp"
#include "convert.hpp"
#include "mapping/map_builder.hpp"
#include "scan_rate.hpp"
#include "store_pool.hpp"
#include "waymark/v1/waymark.pb.h"

namespace waymark::server {

// Sessions being streamed or uploaded right now: one client per session at
// a time, and at most Limits::max_open_sessions in all.
class SessionRegistry {
 public:
  explicit SessionRegistry(std::size_t max_open) : max_open_(max_open) {}

  class Claim {
   public:
    Claim(SessionRegistry* registry, std::pair<map::MapId, std::string> key)
        : registry_(registry), key_(std::move(key)) {}
    ~Claim();
    Claim(Claim&& other) noexcept : registry_(other.registry_), key_(std::move(other.key_)) {
      other.registry_ = nullptr;
    }
    Claim(const Claim&) = delete;
    Claim& operator=(const Claim&) = delete;
    Claim& operator=(Claim&&) = delete;

   private:
    SessionRegistry* registry_;
    std::pair<map::MapId, std::string> key_;
  };

  // Throws RpcError FAILED_PRECONDITION when another call holds the session,
  // RESOURCE_EXHAUSTED when the server has max_open sessions open.
  Claim claim(map::MapId map, const std::string& session);
  std::size_t open_in(map::MapId map) const;
  std::size_t open() const;

 private:
  mutable std::mutex mutex_;
  std::size_t max_open_;
  std::map<std::pair<map::MapId, std::string>, int> open_;
};

class ServiceContext {
 public:
  ServiceContext(mapping::MapBuilder& builder, StorePool::Factory stores, const Limits& limits);

  mapping::MapBuilder& builder() { return builder_; }
  StorePool& stores() { return stores_; }
  const Authenticator& auth() const { return auth_; }
  SessionRegistry& sessions() { return sessions_; }
  const Limits& limits() const { return limits_; }
  // Each session's scans-per-second bucket (Limits::max_scans_per_second).
  ScanRateBook& scan_rates() { return scan_rates_; }
  // AlignAerialToMap calls running (Limits::max_aerial_alignments).
  CallSlots& aerial_slots() { return aerial_slots_; }

  // SIGTERM: streams stop taking new scans, watches end, the server drains.
  bool draining() const { return draining_.load(); }
  void start_draining();
  // Waits until draining or the timeout passes; true when draining.
  bool wait_draining(std::chrono::milliseconds timeout);

  // The API's view of a map: counts and the owning tenant's name.
  void describe(map::MapStore& store, const map::MapInfo& map, pb::MapInfo* out) const;

 private:
  mapping::MapBuilder& builder_;
  StorePool stores_;
  Authenticator auth_;
  SessionRegistry sessions_;
  Limits limits_;
  ScanRateBook scan_rates_;
  CallSlots aerial_slots_;
  std::atomic<bool> draining_{false};
  std::mutex drain_mutex_;
  std::condition_variable drain_cv_;
};

// "spinning" (also the default for an empty name) or "solid-state".
std::string checked_profile(const std::string& profile);

}  // namespace waymark::server
