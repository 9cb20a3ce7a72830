#include "auth/api_key.hpp"

#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>
#include <openssl/rand.h>

#include <chrono>
#include <stdexcept>

namespace waymark::auth {

namespace {

constexpr std::string_view kPrefix = "wmk_";
constexpr std::size_t kIdBytes = 8;

std::string random_bytes(std::size_t n) {
  std::string out(n, '\0');
  if (RAND_bytes(reinterpret_cast<unsigned char*>(out.data()), static_cast<int>(n)) != 1) {
    throw std::runtime_error("the random generator failed; no key was made");
  }
  return out;
}

std::string to_hex(std::string_view bytes) {
  static constexpr char kDigits[] = "0123456789abcdef";
  std::string out;
  out.reserve(bytes.size() * 2);
  for (const char c : bytes) {
    const auto b = static_cast<unsigned char>(c);
    out.push_back(kDigits[b >> 4]);
    out.push_back(kDigits[b & 15]);
  }
  return out;
}

int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  return -1;  // keys are written in lower case only
}

std::optional<std::string> from_hex(std::string_view hex) {
  if (hex.size() % 2 != 0) return std::nullopt;
  std::string out;
  out.reserve(hex.size() / 2);
  for (std::size_t i = 0; i < hex.size(); i += 2) {
    const int hi = hex_value(hex[i]);
    const int lo = hex_value(hex[i + 1]);
    if (hi < 0 || lo < 0) return std::nullopt;
    out.push_back(static_cast<char>((hi << 4) | lo));
  }
  return out;
}

}  // namespace

NewKey make_api_key(map::TenantId tenant, map::KeyRole role) {
  NewKey made;
  const std::string id = to_hex(random_bytes(kIdBytes));
  const std::string secret = random_bytes(kSecretBytes);
  made.key = std::string(kPrefix) + id + "_" + to_hex(secret);
  made.record.id = id;
  made.record.tenant = tenant;
  made.record.role = role;
  made.record.salt = random_bytes(kSaltBytes);
  made.record.hash = hash_secret(made.record.salt, secret);
  made.record.created_unix_s =
      std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  return made;
}

std::optional<KeyParts> parse_api_key(std::string_view key) {
  if (key.substr(0, kPrefix.size()) != kPrefix) return std::nullopt;
  key.remove_prefix(kPrefix.size());
  const std::size_t id_chars = kIdBytes * 2;
  if (key.size() != id_chars + 1 + kSecretBytes * 2 || key[id_chars] != '_') return std::nullopt;
  const std::string_view id = key.substr(0, id_chars);
  if (!from_hex(id)) return std::nullopt;
  std::optional<std::string> secret = from_hex(key.substr(id_chars + 1));
  if (!secret) return std::nullopt;
  return KeyParts{std::string(id), std::move(*secret)};
}

std::string hash_secret(std::string_view salt, std::string_view secret) {
  unsigned char out[EVP_MAX_MD_SIZE];
  unsigned int length = 0;
  if (HMAC(EVP_sha256(), salt.data(), static_cast<int>(salt.size()),
           reinterpret_cast<const unsigned char*>(secret.data()), secret.size(), out,
           &length) == nullptr) {
    throw std::runtime_error("HMAC-SHA-256 failed");
  }
  return std::string(reinterpret_cast<const char*>(out), length);
}

bool verify_secret(const map::ApiKeyRecord& record, std::string_view secret) {
  if (record.revoked || record.salt.empty()) return false;
  const std::string computed = hash_secret(record.salt, secret);
  if (computed.size() != record.hash.size()) return false;
  return CRYPTO_memcmp(computed.data(), record.hash.data(), computed.size()) == 0;
}

const char* role_name(map::KeyRole role) {
  switch (role) {
    case map::KeyRole::kRead:
      return "read";
    case map::KeyRole::kIngest:
      return "ingest";
    case map::KeyRole::kAdmin:
      return "admin";
  }
  return "unknown";
}

std::optional<map::KeyRole> parse_role(std::string_view name) {
  if (name == "read") return map::KeyRole::kRead;
  if (name == "ingest") return map::KeyRole::kIngest;
  if (name == "admin") return map::KeyRole::kAdmin;
  return std::nullopt;
}

}  // namespace waymark::auth
