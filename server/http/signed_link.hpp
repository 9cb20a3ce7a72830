#pragma once
// Short-lived signed download links. A browser cannot add an Authorization
// header to a plain navigation (a download), so a caller with a key asks for
// a link: the path and its query, plus the key id and an expiry, signed with
// HMAC-SHA-256 under a secret only this server process holds. Whoever holds
// the link may fetch that one resource until it expires, with the rights of
// the key that asked for it (checked again when the link is used, so a
// revoked key's links die with it). Links do not outlive a restart.
#include <cstdint>
#include <map>
#include <string>
#include <string_view>

namespace waymark::server::http {

class LinkSigner {
 public:
  // A fresh random secret (OpenSSL's CSPRNG); throws std::runtime_error when
  // the generator fails.
  LinkSigner();
  explicit LinkSigner(std::string secret) : secret_(std::move(secret)) {}

  // The query string (without '?') of a link to `path` carrying `params`,
  // the key id and the expiry (seconds since 1970), signed.
  std::string sign(std::string_view path, std::map<std::string, std::string> params,
                   std::string_view key_id, std::int64_t expires_unix) const;

  enum class Check { kValid, kUnsigned, kBadSignature, kExpired };
  // Checks a request's path and decoded query parameters; `now_unix` is the
  // current time. On kValid `key_id` is the key the link speaks for.
  Check verify(std::string_view path, const std::multimap<std::string, std::string>& params,
               std::int64_t now_unix, std::string* key_id) const;

 private:
  std::string signature(std::string_view path,
                        const std::map<std::string, std::string>& params) const;
  std::string secret_;
};

// Names of the query parameters a signed link adds.
inline constexpr const char* kLinkKeyParam = "key_id";
inline constexpr const char* kLinkExpiresParam = "expires";
inline constexpr const char* kLinkSignatureParam = "sig";

// Percent-encodes a query component (RFC 3986 unreserved characters kept).
std::string url_encode(std::string_view text);

}  // namespace waymark::server::http
