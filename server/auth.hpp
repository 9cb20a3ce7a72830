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

// The map at `address` as the principal may see it. Map names are unique
// per tenant, and a plain NAME is the caller's own tenant's map. An admin
// also reaches another tenant's map as "TENANT:NAME" (":NAME": a map of no
// tenant, made in-process), and by a plain name its own tenant lacks when
// only one tenant holds that name (FAILED_PRECONDITION naming the tenants
// when several do). NOT_FOUND when there is no such map or another tenant
// holds it (the answer is the same, so names of other tenants do not leak).
map::MapInfo resolve_map(map::MapStore& store, const Principal& who, const std::string& address);

// The address by which `who` reaches `map` again: its plain name in the
// caller's own tenant, else "TENANT:NAME" (signed links, an admin's view).
std::string map_address(map::MapStore& store, const Principal& who, const map::MapInfo& map);

}  // namespace waymark::server
