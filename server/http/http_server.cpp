#include "http/http_server.hpp"

#include "http/httplib_include.hpp"

#include <chrono>
#include <filesystem>
#include <stdexcept>
#include <thread>

#include "http/http_support.hpp"
#include "http/map_routes.hpp"

namespace waymark::server::http {

namespace {

// "host:port", "[v6]:port"; the port may be 0.
std::pair<std::string, int> split_address(const std::string& address) {
  const auto colon = address.rfind(':');
  if (colon == std::string::npos || colon + 1 == address.size()) {
    throw std::runtime_error("--http " + address + ": expected HOST:PORT, e.g. 127.0.0.1:8080");
  }
  std::string host = address.substr(0, colon);
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']') {
    host = host.substr(1, host.size() - 2);
  }
  char* end = nullptr;
  const long port = std::strtol(address.c_str() + colon + 1, &end, 10);
  if (*end != '\0' || port < 0 || port > 65535) {
    throw std::runtime_error("--http " + address + ": the port must be 0-65535");
  }
  return {host, static_cast<int>(port)};
}

constexpr const char* kHealthRoute = "/api/v1/health";
constexpr const char* kAnyApiRoute = R"(/api/.*)";
constexpr const char* kWriteMethods[] = {"POST", "PUT", "PATCH", "DELETE"};

}  // namespace

std::vector<RouteSpec> api_routes(bool with_cors) {
  std::vector<RouteSpec> routes = MapRoutes::specs();
  routes.push_back({"GET", kHealthRoute});
  for (const char* method : kWriteMethods) routes.push_back({method, kAnyApiRoute});
  if (with_cors) routes.push_back({"OPTIONS", kAnyApiRoute});
  return routes;
}

struct HttpServer::Impl {
  Impl(ServiceContext& context, HttpOptions opts)
      : options(std::move(opts)), routes(context, options) {}

  void configure() {
    server.set_payload_max_length(options.max_body_bytes);
    server.set_default_headers(
        {{"X-Content-Type-Options", "nosniff"}, {"Referrer-Policy", "no-referrer"}});
    routes.install(server);
    server.Get(kHealthRoute, [](const httplib::Request&, httplib::Response& a) {
      send_json(a, {{"status", "serving"}});
    });
    // Writing maps stays with gRPC (streams, sessions, keys).
    const auto read_only = [](const httplib::Request& q, httplib::Response& a) {
      a.set_header("Allow", "GET");
      error_body(a, 405,
                 q.method + " is not served: the HTTP API reads maps (GET); write through gRPC");
    };
    server.Post(kAnyApiRoute, read_only);
    server.Put(kAnyApiRoute, read_only);
    server.Patch(kAnyApiRoute, read_only);
    server.Delete(kAnyApiRoute, read_only);
    if (!options.web_root.empty()) mount_viewer();
    if (!options.cors_origin.empty()) allow_cross_origin();
    // Unknown routes, wrong methods and bodies over the limit get a JSON
    // body too (a route's own error body is left as it is).
    server.set_error_handler([](const httplib::Request& q, httplib::Response& a) {
      if (!a.body.empty()) return;
      const std::string what = a.status == 413   ? "the request body exceeds the server's limit"
                               : a.status == 404 ? "no such route: " + q.method + " " + q.path +
                                                       " (docs/web.md lists the API)"
                                                 : "the request was refused";
      error_body(a, a.status, what);
    });
  }

  void mount_viewer() {
    if (!std::filesystem::is_directory(options.web_root)) {
      throw std::runtime_error("--web-root " + options.web_root + " is not a folder");
    }
    server.set_file_extension_and_mimetype_mapping("wasm", "application/wasm");
    server.set_file_extension_and_mimetype_mapping("mjs", "text/javascript");
    // The bundle's names carry no hash: a browser revalidates each load.
    server.set_mount_point("/", options.web_root, {{"Cache-Control", "no-cache"}});
  }

  // Only the configured origin is answered with CORS headers; without the
  // option a browser's same-origin policy keeps other sites out.
  void allow_cross_origin() {
    const std::string origin = options.cors_origin;
    server.Options(kAnyApiRoute, [origin](const httplib::Request& q, httplib::Response& a) {
      if (q.get_header_value("Origin") == origin || origin == "*") {
        a.set_header("Access-Control-Allow-Methods", "GET, OPTIONS");
        a.set_header("Access-Control-Allow-Headers", "Authorization, If-None-Match, Range");
        a.set_header("Access-Control-Max-Age", "600");
      }
      a.status = 204;
    });
    server.set_post_routing_handler([origin](const httplib::Request& q, httplib::Response& a) {
      // Every answer varies with the origin once CORS is on: a cache must
      // not hand the allowed origin's answer to another one.
      a.set_header("Vary", "Origin");
      if (q.get_header_value("Origin") == origin || origin == "*") {
        a.set_header("Access-Control-Allow-Origin", origin);
        a.set_header("Access-Control-Expose-Headers",
                     "ETag, Content-Disposition, X-Waymark-Points");
      }
    });
  }

  HttpOptions options;
  MapRoutes routes;
  httplib::Server server;
  std::thread thread;
  int port = 0;
};

HttpServer::HttpServer(ServiceContext& context, HttpOptions options)
    : impl_(std::make_unique<Impl>(context, std::move(options))) {}

HttpServer::~HttpServer() {
  stop();
}

void HttpServer::start() {
  const auto [host, port] = split_address(impl_->options.address);
  impl_->configure();
  const int bound = port == 0 ? impl_->server.bind_to_any_port(host)
                              : (impl_->server.bind_to_port(host, port) ? port : -1);
  if (bound <= 0) {
    throw std::runtime_error("cannot listen on " + impl_->options.address +
                             " for HTTP (address in use, or not an address of this machine)");
  }
  impl_->port = bound;
  impl_->thread = std::thread([this] { impl_->server.listen_after_bind(); });
  // stop() only reaches a server that runs: wait for the loop to start.
  for (int i = 0; i < 5000 && !impl_->server.is_running(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
}

int HttpServer::port() const {
  return impl_->port;
}

void HttpServer::stop() {
  if (!impl_->thread.joinable()) return;
  impl_->server.stop();
  impl_->thread.join();
}

}  // namespace waymark::server::http
