#include "server.hpp"
#include "mapping/loop_closure.hpp"

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/resource_quota.h>
#include <grpcpp/security/server_credentials.h>
#include <grpcpp/server_builder.h>

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <stdexcept>

#include "common/error.hpp"
#include "map_service.hpp"
#include "mapping/aerial_map.hpp"
#include "mapping/map_builder.hpp"
#include "service_context.hpp"

namespace waymark::server {

namespace {

std::string read_pem(const std::string& path, const char* flag) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(std::string(flag) + ": cannot read " + path);
  std::ostringstream text;
  text << in.rdbuf();
  if (text.str().empty()) throw std::runtime_error(std::string(flag) + ": " + path + " is empty");
  return text.str();
}

std::shared_ptr<grpc::ServerCredentials> credentials(const ServerOptions& options) {
  if (options.tls_cert.empty() && options.tls_key.empty()) {
    if (!options.tls_client_ca.empty()) {
      throw std::runtime_error("--tls-client-ca needs --tls-cert and --tls-key");
    }
    return grpc::InsecureServerCredentials();
  }
  if (options.tls_cert.empty() || options.tls_key.empty()) {
    throw std::runtime_error("TLS needs both --tls-cert and --tls-key");
  }
  grpc::SslServerCredentialsOptions ssl;
  ssl.pem_key_cert_pairs.push_back(
      {read_pem(options.tls_key, "--tls-key"), read_pem(options.tls_cert, "--tls-cert")});
  if (!options.tls_client_ca.empty()) {
    ssl.pem_root_certs = read_pem(options.tls_client_ca, "--tls-client-ca");
    ssl.client_certificate_request = GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY;
  }
  return grpc::SslServerCredentials(ssl);
}

// The memory gRPC's transport may hold for messages still arriving. gRPC
// buffers a message whole before its size is checked, and opens its flow
// control windows to fit the size the 5-byte prefix declares: without a
// quota, a client declaring 2 GiB could make the server hold 2 GiB. With
// one, the transport stops opening its windows under pressure and resets a
// stream (ENHANCE_YOUR_CALM, "Buffers full"). The quota also covers the
// transport's read buffers of every connection, so it must leave room for
// the legitimate load (bench_server: 8 sessions of 64-beam scans were reset
// under 256 MiB).
std::size_t transport_memory_bytes(const ServerOptions& options) {
  if (options.transport_memory_bytes > 0) return options.transport_memory_bytes;
  return std::max<std::size_t>(std::size_t{1} << 30, 8 * options.limits.max_message_bytes);
}

// A shared store (PostgreSQL) makes this process one replica of several:
// map ownership, the others' events, one log line per takeover and loss
// (with the wall clock, so that a takeover's delay can be read off).
void wire_replicas(const ServerOptions& options, mapping::MapBuilderOptions& builder) {
  const std::string uri = options.store_uri;
  if (uri.rfind("postgresql://", 0) != 0 && uri.rfind("postgres://", 0) != 0) return;
  mapping::SharedOwnership shared;
  shared.replica = options.replica_name;
  if (shared.replica.empty()) {
    char host[256] = {};
    gethostname(host, sizeof host - 1);
    shared.replica = std::string(host) + "/" + std::to_string(getpid());
  }
  shared.poll_seconds = options.ownership_poll_seconds;
  shared.timeout_seconds = options.ownership_timeout_seconds;
  shared.log = [](const std::string& line) {
    const double now =
        std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
    char stamp[32];
    std::snprintf(stamp, sizeof stamp, "%.3f", now);
    std::cerr << "waymarkd: [" << stamp << "] " << line << std::endl;
  };
  builder.shared = std::move(shared);
  builder.listener = [uri] { return map::open_store_listener(uri); };
}

}  // namespace

WaymarkServer::WaymarkServer(const ServerOptions& options) : options_(options) {}

WaymarkServer::~WaymarkServer() {
  shutdown();
}

void WaymarkServer::start() {
  if (options_.store_uri.empty()) throw std::runtime_error("--store is required");
  mapping::StoreFactory stores = mapping::store_factory(options_.store_uri);
  mapping::MapBuilderOptions builder_options;
  builder_options.mode = mapping::WorkMode::kBackground;
  builder_options.tiling.idle_seconds = options_.retile_idle_seconds;
  // Loops across every session of a map, and the pose graph that moves them.
  builder_options.stages = [](map::MapId map) {
    std::vector<std::unique_ptr<mapping::KeyframeStage>> stages;
    stages.push_back(std::make_unique<mapping::LoopClosureStage>(map));
    return stages;
  };
  wire_replicas(options_, builder_options);
  builder_ = std::make_unique<mapping::MapBuilder>(stores, builder_options);
  // After a crash or a drain that ran out of time, keyframes may be
  // committed but not yet worked (loop search) or tiled: starting those
  // maps' workers (work_stats creates them) does that in the background,
  // instead of waiting for the next session of the map. An aerial layer has
  // no such work (it is tiled when kept).
  {
    const std::unique_ptr<map::MapStore> store = stores();
    for (const map::MapInfo& m : store->list_maps()) {
      if (mapping::is_layer_map_name(m.name)) continue;
      if (!store->unworked_keyframes(m.id).empty() || !store->untiled_keyframes(m.id).empty())
        builder_->work_stats(m.id);
    }
  }
  context_ = std::make_unique<ServiceContext>(*builder_, stores, options_.limits);
  service_ = std::make_unique<MapService>(*context_);

  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(options_.grpc_address, credentials(options_), &port_);
  builder.RegisterService(service_.get());
  const int max_bytes = static_cast<int>(options_.limits.max_message_bytes);
  builder.SetMaxReceiveMessageSize(max_bytes);
  builder.SetMaxSendMessageSize(max_bytes);
  grpc::ResourceQuota quota("waymarkd");
  quota.Resize(transport_memory_bytes(options_));
  builder.SetResourceQuota(quota);
  server_ = builder.BuildAndStart();
  if (!server_ || port_ == 0) {
    throw std::runtime_error("cannot listen on " + options_.grpc_address +
                             " (address in use, or not an address of this machine)");
  }
  if (auto* health = server_->GetHealthCheckService()) {
    health->SetServingStatus(true);
    health->SetServingStatus("waymark.v1.MapService", true);
  }
}

void WaymarkServer::wait() {
  if (server_) server_->Wait();
}

void WaymarkServer::shutdown() {
  if (shut_down_ || !server_) return;
  shut_down_ = true;
  if (auto* health = server_->GetHealthCheckService()) health->SetServingStatus(false);
  context_->start_draining();
  const auto drain = std::chrono::milliseconds(static_cast<long>(options_.drain_seconds * 1000.0));
  const auto work_deadline = std::chrono::steady_clock::now() + drain;
  server_->Shutdown(std::chrono::system_clock::now() + drain);
  // Every map's queued work (and the last re-tiling) before the store
  // closes, within what is left of the same bound: what is not done by then
  // stays in the store (committed keyframes, untiled) for the next start.
  const std::vector<map::MapId> unfinished = builder_->flush_all_until(work_deadline);
  if (!unfinished.empty()) {
    std::cerr << "waymarkd: drain: map work of " << unfinished.size()
              << " map(s) not finished within --drain-seconds; their keyframes' loop search"
                 " and tiling resume at the next start\n";
  }
}

}  // namespace waymark::server
