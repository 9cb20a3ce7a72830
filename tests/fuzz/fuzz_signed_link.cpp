// Fuzz target: the signed download link check (server/http/signed_link.hpp),
// which reads a request's path and query from anyone. The input is a path,
// a newline, then a query `name=value&...` (already percent-decoded, as the
// HTTP library hands it over). Contract: verify never throws and never calls
// a link valid unless it carries a key id, an expiry in the future and the
// signature; a link signed for the same path and query always verifies.
#include <cstdint>
#include <cstdlib>
#include <map>
#include <string>
#include <string_view>

#include "http/signed_link.hpp"

namespace {

using waymark::server::http::LinkSigner;

std::multimap<std::string, std::string> parse_query(std::string_view query) {
  std::multimap<std::string, std::string> params;
  while (!query.empty()) {
    const std::size_t end = std::min(query.find('&'), query.size());
    const std::string_view pair = query.substr(0, end);
    const std::size_t eq = pair.find('=');
    params.emplace(std::string(pair.substr(0, eq)),
                   eq == std::string_view::npos ? std::string() : std::string(pair.substr(eq + 1)));
    query.remove_prefix(std::min(end + 1, query.size()));
  }
  return params;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const LinkSigner signer(std::string(32, 's'));
  const std::string_view input(reinterpret_cast<const char*>(data), size);
  const std::size_t newline = input.find('\n');
  const std::string path(input.substr(0, newline));
  const auto params = parse_query(newline == std::string_view::npos ? std::string_view()
                                                                    : input.substr(newline + 1));
  std::string key;
  const LinkSigner::Check check = signer.verify(path, params, 1000, &key);
  if (check == LinkSigner::Check::kValid &&
      (!params.contains("sig") || !params.contains("key_id") || !params.contains("expires"))) {
    std::abort();
  }
  // Signing what was read and checking it again must always succeed: the
  // request a server then sees is the parameters as given, the key id, the
  // expiry and the signature (the last parameter of the link).
  std::map<std::string, std::string> unique;
  for (const auto& [name, value] : params) unique.emplace(name, value);
  unique.erase("sig");
  const std::string query = signer.sign(path, unique, "fuzzkey", 2000);
  std::multimap<std::string, std::string> request(unique.begin(), unique.end());
  request.erase("key_id");
  request.erase("expires");
  request.emplace("key_id", "fuzzkey");
  request.emplace("expires", "2000");
  request.emplace("sig", query.substr(query.rfind("&sig=") + 5));
  if (signer.verify(path, request, 1000, &key) != LinkSigner::Check::kValid) std::abort();
  return 0;
}
