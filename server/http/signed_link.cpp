#include "http/signed_link.hpp"

#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>
#include <openssl/rand.h>

#include <cstdlib>
#include <stdexcept>

namespace waymark::server::http {

namespace {

constexpr std::size_t kSecretBytes = 32;

std::string hex(const unsigned char* bytes, std::size_t n) {
  static constexpr char kDigits[] = "0123456789abcdef";
  std::string out;
  out.reserve(2 * n);
  for (std::size_t i = 0; i < n; ++i) {
    out.push_back(kDigits[bytes[i] >> 4]);
    out.push_back(kDigits[bytes[i] & 15]);
  }
  return out;
}

// One line per parameter, sorted by name (std::map), after the path: the
// same text whatever order the query arrives in.
std::string canonical(std::string_view path, const std::map<std::string, std::string>& params) {
  std::string text(path);
  for (const auto& [name, value] : params) {
    text.append("\n").append(name).append("=").append(value);
  }
  return text;
}

}  // namespace

LinkSigner::LinkSigner() : secret_(kSecretBytes, '\0') {
  if (RAND_bytes(reinterpret_cast<unsigned char*>(secret_.data()), kSecretBytes) != 1) {
    throw std::runtime_error("cannot draw a random secret for signed links");
  }
}

std::string LinkSigner::signature(std::string_view path,
                                  const std::map<std::string, std::string>& params) const {
  const std::string text = canonical(path, params);
  unsigned char mac[EVP_MAX_MD_SIZE];
  unsigned int length = 0;
  if (HMAC(EVP_sha256(), secret_.data(), static_cast<int>(secret_.size()),
           reinterpret_cast<const unsigned char*>(text.data()), text.size(), mac,
           &length) == nullptr) {
    throw std::runtime_error("HMAC-SHA-256 failed");
  }
  return hex(mac, length);
}

std::string LinkSigner::sign(std::string_view path, std::map<std::string, std::string> params,
                             std::string_view key_id, std::int64_t expires_unix) const {
  params.erase(kLinkSignatureParam);
  params[kLinkKeyParam] = std::string(key_id);
  params[kLinkExpiresParam] = std::to_string(expires_unix);
  const std::string sig = signature(path, params);
  std::string query;
  for (const auto& [name, value] : params) {
    query += (query.empty() ? "" : "&") + url_encode(name) + "=" + url_encode(value);
  }
  return query + "&" + kLinkSignatureParam + "=" + sig;
}

LinkSigner::Check LinkSigner::verify(std::string_view path,
                                     const std::multimap<std::string, std::string>& params,
                                     std::int64_t now_unix, std::string* key_id) const {
  const auto sig = params.find(kLinkSignatureParam);
  if (sig == params.end()) return Check::kUnsigned;
  std::map<std::string, std::string> signed_params;
  for (const auto& [name, value] : params) {
    if (name == kLinkSignatureParam) continue;
    // A repeated parameter was never signed by us: refuse rather than guess
    // which value the signature covered.
    if (!signed_params.emplace(name, value).second) return Check::kBadSignature;
  }
  const auto key = signed_params.find(kLinkKeyParam);
  const auto expires = signed_params.find(kLinkExpiresParam);
  if (key == signed_params.end() || expires == signed_params.end()) return Check::kBadSignature;
  const std::string expected = signature(path, signed_params);
  if (sig->second.size() != expected.size() ||
      CRYPTO_memcmp(sig->second.data(), expected.data(), expected.size()) != 0) {
    return Check::kBadSignature;
  }
  char* end = nullptr;
  const long long until = std::strtoll(expires->second.c_str(), &end, 10);
  if (end == expires->second.c_str() || *end != '\0') return Check::kBadSignature;
  if (now_unix > until) return Check::kExpired;
  *key_id = key->second;
  return Check::kValid;
}

std::string url_encode(std::string_view text) {
  static constexpr char kDigits[] = "0123456789ABCDEF";
  std::string out;
  for (const char c : text) {
    const auto u = static_cast<unsigned char>(c);
    const bool unreserved = (u >= 'A' && u <= 'Z') || (u >= 'a' && u <= 'z') ||
                            (u >= '0' && u <= '9') || u == '-' || u == '.' || u == '_' || u == '~';
    if (unreserved) {
      out.push_back(c);
    } else {
      out.push_back('%');
      out.push_back(kDigits[u >> 4]);
      out.push_back(kDigits[u & 15]);
    }
  }
  return out;
}

}  // namespace waymark::server::http
