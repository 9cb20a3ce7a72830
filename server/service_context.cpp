#include "service_context.hpp"

#include "rpc_error.hpp"

namespace waymark::server {

SessionRegistry::Claim::~Claim() {
  if (registry_ == nullptr) return;
  const std::lock_guard lock(registry_->mutex_);
  registry_->open_.erase(key_);
}

SessionRegistry::Claim SessionRegistry::claim(map::MapId map, const std::string& session) {
  const std::lock_guard lock(mutex_);
  auto key = std::make_pair(map, session);
  if (open_.count(key) != 0) {
    throw RpcError(grpc::StatusCode::FAILED_PRECONDITION,
                   "session '" + session +
                       "' is being streamed or uploaded by another call; wait for it to end"
                       " (or cancel it) and resume");
  }
  if (open_.size() >= max_open_) {
    throw RpcError(grpc::StatusCode::RESOURCE_EXHAUSTED,
                   "the server has " + std::to_string(open_.size()) +
                       " sessions open, its limit; retry later or close a session");
  }
  open_[key] = 1;
  return Claim(this, std::move(key));
}

std::size_t SessionRegistry::open_in(map::MapId map) const {
  const std::lock_guard lock(mutex_);
  std::size_t n = 0;
  for (const auto& [key, count] : open_) n += key.first == map ? 1 : 0;
  return n;
}

std::size_t SessionRegistry::open() const {
  const std::lock_guard lock(mutex_);
  return open_.size();
}

ServiceContext::ServiceContext(mapping::MapBuilder& builder, StorePool::Factory stores,
                               const Limits& limits)
    : builder_(builder),
      stores_(std::move(stores)),
      auth_(stores_),
      sessions_(limits.max_open_sessions),
      limits_(limits),
      scan_rates_(ScanRateLimit{limits.max_scans_per_second, limits.scan_burst}),
      aerial_slots_(limits.max_aerial_alignments) {}

void ServiceContext::start_draining() {
  {
    const std::lock_guard lock(drain_mutex_);
    draining_ = true;
  }
  drain_cv_.notify_all();
}

bool ServiceContext::wait_draining(std::chrono::milliseconds timeout) {
  std::unique_lock lock(drain_mutex_);
  return drain_cv_.wait_for(lock, timeout, [&] { return draining_.load(); });
}

void ServiceContext::describe(map::MapStore& store, const map::MapInfo& map,
                              pb::MapInfo* out) const {
  out->set_name(map.name);
  out->set_version(static_cast<std::uint64_t>(map.version));
  out->set_sessions(static_cast<std::uint32_t>(store.list_sessions(map.id).size()));
  out->set_keyframes(store.list_keyframes(map.id).size());
  out->set_origin_known(map.origin.has_value());
  if (map.origin) {
    out->mutable_origin()->set_latitude_deg(map.origin->lat_deg);
    out->mutable_origin()->set_longitude_deg(map.origin->lon_deg);
    out->mutable_origin()->set_height_m(map.origin->h_m);
  }
  if (map.tenant) out->set_tenant(store.get_tenant(*map.tenant).name);
  out->set_tile_edge_m(map.tiling.tile_edge_m);
  out->set_tile_precision_m(map.tiling.precision_m);
}

std::string checked_profile(const std::string& profile) {
  if (profile.empty()) return "spinning";
  if (profile == "spinning" || profile == "solid-state") return profile;
  throw RpcError(grpc::StatusCode::INVALID_ARGUMENT,
                 "profile '" + profile + "' is unknown: use spinning or solid-state");
}

}  // namespace waymark::server
