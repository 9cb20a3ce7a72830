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

namespace {

[[noreturn]] void no_such_map(const Principal& who, const std::string& address) {
  throw RpcError(grpc::StatusCode::NOT_FOUND, "no map named '" + address + "' for tenant '" +
                                                  who.tenant_name +
                                                  "' (ListMaps shows the maps this key reaches)");
}

// An admin's plain name that its own tenant lacks: the one map of that name
// among every tenant's, if only one tenant holds it.
std::optional<map::MapInfo> any_tenants_map(map::MapStore& store, const std::string& name) {
  std::vector<map::MapInfo> found = store.find_maps_named(name);
  if (found.size() <= 1) {
    if (found.empty()) return std::nullopt;
    return found.front();
  }
  std::string holders;
  for (const map::MapInfo& m : found) {
    if (!holders.empty()) holders += ", ";
    holders += map::qualified_map_name(store, m);
  }
  throw RpcError(grpc::StatusCode::FAILED_PRECONDITION,
                 "map name '" + name + "' is held by several tenants (" + holders +
                     "): name one as TENANT:" + name);
}

}  // namespace

map::MapInfo resolve_map(map::MapStore& store, const Principal& who, const std::string& address) {
  if (address.empty()) {
    throw RpcError(grpc::StatusCode::INVALID_ARGUMENT, "map is empty: name a map");
  }
  const map::MapAddress parts = map::split_map_address(address);
  // A layer's own map (an aerial layer) is reached through its map only.
  if (parts.name.empty() || mapping::is_layer_map_name(parts.name)) no_such_map(who, address);
  const bool admin = who.role == map::KeyRole::kAdmin;
  std::optional<map::MapInfo> found;
  if (!parts.tenant || *parts.tenant == who.tenant_name) {
    found = store.find_map(parts.name, who.tenant);
    if (!found && admin && !parts.tenant) found = any_tenants_map(store, parts.name);
  } else if (admin) {
    // "TENANT:NAME" reaches another tenant's map, ":NAME" a map of none.
    if (parts.tenant->empty()) {
      found = store.find_map(parts.name, std::nullopt);
    } else if (const auto tenant = store.find_tenant(*parts.tenant)) {
      found = store.find_map(parts.name, tenant->id);
    }
  }
  if (!found) no_such_map(who, address);
  return *found;
}

std::string map_address(map::MapStore& store, const Principal& who, const map::MapInfo& map) {
  if (map.tenant && *map.tenant == who.tenant) return map.name;
  return map::qualified_map_name(store, map);
}

}  // namespace waymark::server
