#pragma once
// API keys: how they are made, written, stored and checked.
//
// A key reads "wmk_<id>_<secret>": <id> is 16 hex digits that name the key
// in the store and in lists (not a secret), <secret> is 32 random bytes as
// 64 hex digits. The store keeps only a per-key random salt and
// HMAC-SHA-256(salt, secret); a presented key is checked by recomputing that
// hash and comparing in constant time. The key itself is shown once, when it
// is made, and never stored or logged.
#include <optional>
#include <string>
#include <string_view>

#include "map/map_types.hpp"

namespace waymark::auth {

inline constexpr std::size_t kSecretBytes = 32;
inline constexpr std::size_t kSaltBytes = 16;

struct NewKey {
  std::string key;           // the whole key, to hand to its holder once
  map::ApiKeyRecord record;  // what the store keeps
};

// A new random key (OpenSSL's CSPRNG) for the tenant with the role, its
// record stamped with the current time. Throws std::runtime_error when the
// random generator fails.
NewKey make_api_key(map::TenantId tenant, map::KeyRole role);

struct KeyParts {
  std::string id;
  std::string secret;  // raw bytes
};
// Splits a presented key; nullopt when it is not of the form above.
std::optional<KeyParts> parse_api_key(std::string_view key);

// HMAC-SHA-256 of the secret keyed with the salt (32 raw bytes).
std::string hash_secret(std::string_view salt, std::string_view secret);

// Whether the secret matches the record (constant-time comparison; a
// revoked record never matches).
bool verify_secret(const map::ApiKeyRecord& record, std::string_view secret);

const char* role_name(map::KeyRole role);
// "read", "ingest", "admin"; nullopt otherwise.
std::optional<map::KeyRole> parse_role(std::string_view name);
// Roles are ordered: read < ingest < admin.
inline bool role_allows(map::KeyRole held, map::KeyRole needed) {
  return static_cast<int>(held) >= static_cast<int>(needed);
}

}  // namespace waymark::auth
