#pragma once
// waymarkd's HTTP side (--http ADDR): a REST/JSON API under /api/v1 over the
// same mapping core and store the gRPC service uses, and the web viewer's
// static files. Keys are the gRPC keys (`Authorization: Bearer wmk_...`);
// downloads a browser starts by navigation use signed links
// (http/signed_link.hpp). Routes, caching and errors: docs/web.md.
#include <cstddef>
#include <memory>
#include <string>
#include <vector>

namespace waymark::server {

class ServiceContext;

namespace http {

struct HttpOptions {
  std::string address;      // host:port; port 0 picks a free one
  std::string web_root;     // folder of the viewer's files; empty: the API alone
  std::string cors_origin;  // an origin allowed to call the API; empty: no CORS
  int link_seconds = 600;   // lifetime of a signed download link
  std::size_t max_body_bytes = std::size_t{64} * 1024;  // the API takes small JSON bodies only
};

// A route as installed: its method and its path pattern (a regex).
struct RouteSpec {
  std::string method;
  std::string pattern;
};

// Every route HttpServer installs under /api, from the tables it installs
// them from (the OPTIONS route only with a CORS origin). Tests enumerate it
// so that a new route without a test case fails.
std::vector<RouteSpec> api_routes(bool with_cors);

class HttpServer {
 public:
  HttpServer(ServiceContext& context, HttpOptions options);
  ~HttpServer();
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  // Binds the address and serves on a thread of its own. Throws
  // std::runtime_error when the address cannot be bound or the web root is
  // not a folder.
  void start();
  int port() const;
  // Stops taking connections and joins the thread. Idempotent.
  void stop();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace http
}  // namespace waymark::server
