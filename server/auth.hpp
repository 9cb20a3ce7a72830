#pragma once
// Who is calling and what they may do. Every RPC presents an API key as
// `authorization: Bearer wmk_...` metadata; the key's record is looked up by
// its id, its secret checked against the stored salted hash in constant
// time (auth/api_key.hpp), and its role and tenant decide the rest. Keys are
// never logged: messages name the key id at most.
#include <grpcpp/server_context.h>

#include <string>

#include "map/map_types.hpp"
#include "store_pool.hpp"

namespace waymark::server {

struct Principal {
  map::TenantId tenant = 0;
  std::string tenant_name;
  map::KeyRole role = map::KeyRole::kRead;
  std::string key_id;
};

class Authenticator {
 public:
  explicit Authenticator(StorePool& stores) : stores_(stores) {}

  // The caller, when its key is valid and its role reaches `needed`. Throws
  // RpcError: UNAUTHENTICATED for a missing, malformed, unknown or revoked
  // key; PERMISSION_DENIED for a role too low.
  Principal authenticate(const grpc::ServerContext& context, map::KeyRole needed) const;
  // The same from the metadata value itself (tests, other transports).
  Principal authenticate(std::string_view authorization, map::KeyRole needed) const;

 private:
  StorePool& stores_;
};

// The map `name` as the principal may see it: NOT_FOUND when there is no such
// map or it belongs to another tenant (an admin reaches every map; a map
// without a tenant, made in-process, only an admin).
map::MapInfo resolve_map(map::MapStore& store, const Principal& who, const std::string& name);

}  // namespace waymark::server
