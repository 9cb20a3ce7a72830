#pragma once
// waymarkd's server object: the mapping facade in background mode, the map
// service, the standard health and reflection services, TLS, limits and the
// drain on shutdown. main.cpp wires it to flags and signals; the tests run
// it in-process on 127.0.0.1 with a free port.
#include <grpcpp/server.h>

#include <memory>
#include <string>

#include "convert.hpp"

namespace waymark::mapping {
class MapBuilder;
}

namespace waymark::server {

class ServiceContext;
class MapService;

struct ServerOptions {
  std::string grpc_address = "127.0.0.1:50051";  // host:port; port 0 picks a free one
  std::string http_address;                      // accepted; the web page is a later issue
  std::string store_uri;                         // sqlite:PATH or postgresql://...
  // PEM files. With a cert and key the server speaks TLS only; with a client
  // CA too it demands and verifies client certificates (mutual TLS).
  std::string tls_cert, tls_key, tls_client_ca;
  Limits limits;
  // The bound of the whole drain on shutdown: in-flight calls get up to this
  // long, then the queued map work gets what is left of it.
  double drain_seconds = 10.0;
  double retile_idle_seconds = 2.0;
  // Memory gRPC's transport may hold for messages still arriving (a
  // grpc::ResourceQuota); 0: 1 GiB, or 8 maximal messages when that is more.
  std::size_t transport_memory_bytes = 0;
};

class WaymarkServer {
 public:
  explicit WaymarkServer(const ServerOptions& options);
  ~WaymarkServer();
  WaymarkServer(const WaymarkServer&) = delete;
  WaymarkServer& operator=(const WaymarkServer&) = delete;

  // Opens the store and binds the address. Throws InputError (store) or
  // std::runtime_error (address, TLS files).
  void start();
  // The port bound (useful with port 0).
  int port() const { return port_; }
  // What the handlers share, for the HTTP side (valid after start()).
  ServiceContext& context() { return *context_; }
  // Blocks until shutdown() has finished.
  void wait();
  // Drains: health turns NOT_SERVING, streams stop taking scans, in-flight
  // calls get drain_seconds, then map-level work is flushed within what is
  // left of it (the rest waits in the store for the next start). Idempotent.
  void shutdown();

 private:
  ServerOptions options_;
  std::unique_ptr<mapping::MapBuilder> builder_;
  std::unique_ptr<ServiceContext> context_;
  std::unique_ptr<MapService> service_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;
  bool shut_down_ = false;
};

}  // namespace waymark::server
