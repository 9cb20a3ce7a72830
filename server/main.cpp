// waymarkd: the gRPC map service for fleets.
//   waymarkd --grpc ADDR --http ADDR --store sqlite:PATH|postgresql://...
//            [--tls-cert F --tls-key F [--tls-client-ca F]]
//            [--web-root DIR] [--http-cors-origin ORIGIN] [--http-link-seconds S]
// Drains and exits 0 on SIGTERM (or SIGINT).
#include <pthread.h>
#include <unistd.h>

#include <csignal>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <map>
#include <memory>
#include <string>
#include <thread>

#include "common/error.hpp"
#include "http/http_server.hpp"
#include "map/map_store.hpp"
#include "probe/health_probe.hpp"
#include "server.hpp"

namespace {

constexpr const char* kUsage =
    "usage: waymarkd --grpc ADDR --store sqlite:PATH|postgresql://... [--http ADDR]\n"
    "                [--tls-cert PEM --tls-key PEM [--tls-client-ca PEM]]\n"
    "                [--max-points N] [--max-message-mb N] [--max-sessions N]\n"
    "                [--max-scan-rate HZ] [--scan-burst N]\n"
    "                [--drain-seconds S] [--transport-memory-mb N]\n"
    "                [--replica-name NAME] [--ownership-poll-s S] [--ownership-timeout-s S]\n"
    "                [--web-root DIR] [--http-cors-origin ORIGIN] [--http-link-seconds S]\n"
    "       waymarkd --health-check HOST:PORT [--service NAME] [--tls-ca PEM ...]\n";

long number(const std::string& flag, const std::string& text, long min, long max) {
  char* end = nullptr;
  const long v = std::strtol(text.c_str(), &end, 10);
  if (end == text.c_str() || *end != '\0' || v < min || v > max) {
    std::cerr << "waymarkd: " << flag << " must be an integer in [" << min << ", " << max << "]\n";
    std::exit(2);
  }
  return v;
}

double seconds_value(const std::string& flag, const std::string& text, double min, double max) {
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (end == text.c_str() || *end != '\0' || !(v >= min && v <= max)) {
    std::cerr << "waymarkd: " << flag << " must be a number of seconds in [" << min << ", " << max
              << "]\n";
    std::exit(2);
  }
  return v;
}

double rate_value(const std::string& flag, const std::string& text, double max) {
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (end == text.c_str() || *end != '\0' || !(v >= 0.0 && v <= max)) {
    std::cerr << "waymarkd: " << flag << " must be a number of scans a second in [0, " << max
              << "] (0: no limit)\n";
    std::exit(2);
  }
  return v;
}

// The viewer the build puts beside the server: <build>/web/dist for
// <build>/server/waymarkd. Empty when there is none.
std::string default_web_root() {
  char self[4096];
  const ssize_t n = ::readlink("/proc/self/exe", self, sizeof self - 1);
  if (n <= 0) return {};
  const std::filesystem::path exe(std::string(self, static_cast<std::size_t>(n)));
  const std::filesystem::path dist = exe.parent_path().parent_path() / "web" / "dist";
  return std::filesystem::is_regular_file(dist / "index.html") ? dist.string() : std::string();
}

// Opens the store once before serving: this applies any pending schema
// migration (under the store's lock, so replicas starting together migrate
// once) and says which version the store is at.
void log_store_schema(const std::string& uri) {
  const auto store = waymark::map::open_map_store(uri);
  const waymark::map::SchemaInfo schema = store->schema();
  std::cerr << "waymarkd: store " << store->location() << ": schema version " << schema.version;
  if (schema.opened_at == 0) {
    std::cerr << " (created)";
  } else if (schema.opened_at != schema.version) {
    std::cerr << " (migrated from version " << schema.opened_at << ")";
  }
  std::cerr << "\n";
}

}  // namespace

int main(int argc, char** argv) {
  using waymark::server::ServerOptions;
  // A probe of a running server (container health checks), not a server.
  if (argc > 1 && std::string(argv[1]) == "--health-check") {
    return waymark::server::health_probe_main(argc, argv);
  }
  ServerOptions options;
  waymark::server::http::HttpOptions http;
  bool web_root_given = false;
  for (int i = 1; i < argc; ++i) {
    const std::string flag = argv[i];
    if (flag == "--help" || flag == "-h") {
      std::cout << kUsage;
      return 0;
    }
    if (i + 1 >= argc) {
      std::cerr << "waymarkd: " << flag << " needs a value\n" << kUsage;
      return 2;
    }
    const std::string value = argv[++i];
    if (flag == "--grpc") {
      options.grpc_address = value;
    } else if (flag == "--http") {
      options.http_address = value;
      http.address = value;
    } else if (flag == "--web-root") {
      http.web_root = value;
      web_root_given = true;
    } else if (flag == "--http-cors-origin") {
      http.cors_origin = value;
    } else if (flag == "--http-link-seconds") {
      http.link_seconds = static_cast<int>(number(flag, value, 10, 86400));
    } else if (flag == "--store") {
      options.store_uri = value;
    } else if (flag == "--tls-cert") {
      options.tls_cert = value;
    } else if (flag == "--tls-key") {
      options.tls_key = value;
    } else if (flag == "--tls-client-ca") {
      options.tls_client_ca = value;
    } else if (flag == "--max-points") {
      options.limits.max_points_per_scan =
          static_cast<std::uint32_t>(number(flag, value, 1, 100'000'000));
    } else if (flag == "--max-message-mb") {
      options.limits.max_message_bytes = static_cast<std::size_t>(number(flag, value, 1, 2047))
                                         << 20;
    } else if (flag == "--max-scan-rate") {
      // Scans a second per session; 0 turns the limit off.
      options.limits.max_scans_per_second = rate_value(flag, value, 100000.0);
    } else if (flag == "--scan-burst") {
      options.limits.scan_burst = static_cast<double>(number(flag, value, 1, 1000000));
    } else if (flag == "--max-sessions") {
      options.limits.max_open_sessions = static_cast<std::size_t>(number(flag, value, 1, 100000));
    } else if (flag == "--transport-memory-mb") {
      options.transport_memory_bytes = static_cast<std::size_t>(number(flag, value, 16, 1 << 20))
                                       << 20;
    } else if (flag == "--replica-name") {
      options.replica_name = value;
    } else if (flag == "--ownership-poll-s") {
      options.ownership_poll_seconds = seconds_value(flag, value, 0.05, 600.0);
    } else if (flag == "--ownership-timeout-s") {
      options.ownership_timeout_seconds = seconds_value(flag, value, 0.5, 3600.0);
    } else if (flag == "--drain-seconds") {
      options.drain_seconds = static_cast<double>(number(flag, value, 0, 3600));
    } else {
      std::cerr << "waymarkd: unknown flag " << flag << "\n" << kUsage;
      return 2;
    }
  }
  if (options.store_uri.empty()) {
    std::cerr << "waymarkd: --store is required\n" << kUsage;
    return 2;
  }
  if (options.ownership_timeout_seconds <= 2.0 * options.ownership_poll_seconds) {
    std::cerr << "waymarkd: --ownership-timeout-s must exceed twice --ownership-poll-s (the owner"
                 " proves it is alive once a poll)\n";
    return 2;
  }

  // SIGTERM and SIGINT are taken by one thread with sigwait; every other
  // thread (gRPC's included) inherits the mask.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  waymark::server::WaymarkServer server(options);
  try {
    log_store_schema(options.store_uri);
    server.start();
  } catch (const std::exception& e) {
    std::cerr << "waymarkd: " << e.what() << "\n";
    return 1;
  }
  std::cerr << "waymarkd: listening on port " << server.port() << " (gRPC"
            << (options.tls_cert.empty() ? "" : ", TLS")
            << (options.tls_client_ca.empty() ? "" : ", client certificates required") << ")\n";
  std::unique_ptr<waymark::server::http::HttpServer> web;
  if (!http.address.empty()) {
    if (!web_root_given) http.web_root = default_web_root();
    web = std::make_unique<waymark::server::http::HttpServer>(server.context(), http);
    try {
      web->start();
    } catch (const std::exception& e) {
      std::cerr << "waymarkd: " << e.what() << "\n";
      server.shutdown();
      return 1;
    }
    std::cerr << "waymarkd: HTTP on port " << web->port()
              << (http.web_root.empty() ? " (API only: no viewer built)" : " (API and viewer)")
              << "\n";
  }
  // A line on stdout for a parent process that waits for the port (the
  // gRPC port first, then the HTTP port when serving it).
  std::cout << "port " << server.port() << std::endl;
  if (web) std::cout << "http port " << web->port() << std::endl;

  std::thread waiter([&] {
    int received = 0;
    sigwait(&signals, &received);
    std::cerr << "waymarkd: " << (received == SIGTERM ? "SIGTERM" : "SIGINT") << ": draining\n";
    if (web) web->stop();  // no new HTTP work while the gRPC side drains
    server.shutdown();
  });
  server.wait();
  waiter.join();
  std::cerr << "waymarkd: stopped\n";
  return 0;
}
