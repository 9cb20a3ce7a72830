// waymarkd: the gRPC map service for fleets.
//   waymarkd --grpc ADDR --http ADDR --store sqlite:PATH|postgresql://...
//            [--tls-cert F --tls-key F [--tls-client-ca F]]
// Drains and exits 0 on SIGTERM (or SIGINT).
#include <pthread.h>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <iostream>
#include <map>
#include <string>
#include <thread>

#include "common/error.hpp"
#include "server.hpp"

namespace {

constexpr const char* kUsage =
    "usage: waymarkd --grpc ADDR --store sqlite:PATH|postgresql://... [--http ADDR]\n"
    "                [--tls-cert PEM --tls-key PEM [--tls-client-ca PEM]]\n"
    "                [--max-points N] [--max-message-mb N] [--max-sessions N]\n"
    "                [--drain-seconds S] [--transport-memory-mb N]\n";

long number(const std::string& flag, const std::string& text, long min, long max) {
  char* end = nullptr;
  const long v = std::strtol(text.c_str(), &end, 10);
  if (end == text.c_str() || *end != '\0' || v < min || v > max) {
    std::cerr << "waymarkd: " << flag << " must be an integer in [" << min << ", " << max << "]\n";
    std::exit(2);
  }
  return v;
}

}  // namespace

int main(int argc, char** argv) {
  using waymark::server::ServerOptions;
  ServerOptions options;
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
    } else if (flag == "--max-sessions") {
      options.limits.max_open_sessions = static_cast<std::size_t>(number(flag, value, 1, 100000));
    } else if (flag == "--transport-memory-mb") {
      options.transport_memory_bytes = static_cast<std::size_t>(number(flag, value, 16, 1 << 20))
                                       << 20;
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

  // SIGTERM and SIGINT are taken by one thread with sigwait; every other
  // thread (gRPC's included) inherits the mask.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  waymark::server::WaymarkServer server(options);
  try {
    server.start();
  } catch (const std::exception& e) {
    std::cerr << "waymarkd: " << e.what() << "\n";
    return 1;
  }
  std::cerr << "waymarkd: listening on port " << server.port() << " (gRPC"
            << (options.tls_cert.empty() ? "" : ", TLS")
            << (options.tls_client_ca.empty() ? "" : ", client certificates required") << ")\n";
  if (!options.http_address.empty()) {
    std::cerr << "waymarkd: --http " << options.http_address
              << " accepted; the web viewer is not served yet\n";
  }
  // A line on stdout for a parent process that waits for the port.
  std::cout << "port " << server.port() << std::endl;

  std::thread waiter([&] {
    int received = 0;
    sigwait(&signals, &received);
    std::cerr << "waymarkd: " << (received == SIGTERM ? "SIGTERM" : "SIGINT") << ": draining\n";
    server.shutdown();
  });
  server.wait();
  waiter.join();
  std::cerr << "waymarkd: stopped\n";
  return 0;
}
