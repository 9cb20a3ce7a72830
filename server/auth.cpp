#include "auth.hpp"

#include "auth/api_key.hpp"
#include "mapping/aerial_map.hpp"
#include "rpc_error.hpp"

namespace waymark::server {

namespace {

constexpr std::string_view kBearer = "Bearer ";

[[noreturn]] void unauthenticated(const std::string& why) {
  throw RpcError(grpc::StatusCode::UNAUTHENTICATED, why);
}

}  // namespace

Principal Authenticator::authenticate(const grpc::ServerContext& context,
                                      map::KeyRole needed) const {
  const auto& metadata = context.client_metadata();
  const auto found = metadata.find("authorization");
  if (found == metadata.end()) {
    unauthenticated(
        "no API key: send 'authorization: Bearer <key>' metadata (waymark admin create-key makes"
        " one; the CLI takes --key or WAYMARK_KEY)");
  }
  return authenticate(std::string_view(found->second.data(), found->second.size()), needed);
}

Principal Authenticator::authenticate(std::string_view authorization, map::KeyRole needed) const {
  if (authorization.substr(0, kBearer.size()) != kBearer) {
    unauthenticated("the authorization metadata must read 'Bearer <key>'");
  }
  const auto parts = auth::parse_api_key(authorization.substr(kBearer.size()));
  if (!parts) unauthenticated("malformed API key: a key reads wmk_<16 hex>_<64 hex>");
  std::optional<map::ApiKeyRecord> record;
  std::string tenant_name;
  {
    auto store = stores_.lease();
    record = store->find_api_key(parts->id);
    if (record && !record->revoked) tenant_name = store->get_tenant(record->tenant).name;
  }
  // One message for unknown, wrong and revoked keys alike, after the same
  // work where possible: the answer tells a guesser nothing.
  if (!record || !auth::verify_secret(*record, parts->secret)) {
    unauthenticated("unknown or revoked API key " + parts->id);
  }
  if (!auth::role_allows(record->role, needed)) {
    throw RpcError(grpc::StatusCode::PERMISSION_DENIED,
                   std::string("this call needs a key with role ") + auth::role_name(needed) +
                       " or higher; key " + record->id + " has role " +
                       auth::role_name(record->role));
  }
  return Principal{record->tenant, tenant_name, record->role, record->id};
}

map::MapInfo resolve_map(map::MapStore& store, const Principal& who, const std::string& name) {
  if (name.empty()) throw RpcError(grpc::StatusCode::INVALID_ARGUMENT, "map is empty: name a map");
  // A layer's own map (an aerial layer) is reached through its map only.
  const auto found = mapping::is_layer_map_name(name) ? std::nullopt : store.find_map(name);
  const bool visible = found && (who.role == map::KeyRole::kAdmin ||
                                 (found->tenant && *found->tenant == who.tenant));
  if (!visible) {
    throw RpcError(grpc::StatusCode::NOT_FOUND, "no map named '" + name + "' for tenant '" +
                                                    who.tenant_name +
                                                    "' (ListMaps shows the maps this key reaches)");
  }
  return *found;
}

}  // namespace waymark::server
