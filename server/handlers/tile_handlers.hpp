#pragma once
// ListTiles, GetTile, ExportMap, WatchMap: reading a map (one handler class
// per RPC).
#include <grpcpp/server_context.h>
#include <grpcpp/support/sync_stream.h>

#include "auth.hpp"
#include "service_context.hpp"

namespace waymark::server {

class ListTilesHandler {
 public:
  static constexpr map::KeyRole kRole = map::KeyRole::kRead;
  explicit ListTilesHandler(ServiceContext& context) : context_(context) {}
  void handle(const Principal& who, const pb::ListTilesRequest& request,
              pb::ListTilesResponse* reply);

 private:
  ServiceContext& context_;
};

class GetTileHandler {
 public:
  static constexpr map::KeyRole kRole = map::KeyRole::kRead;
  explicit GetTileHandler(ServiceContext& context) : context_(context) {}
  void handle(const Principal& who, const pb::GetTileRequest& request, pb::Tile* reply);

 private:
  ServiceContext& context_;
};

class ExportMapHandler {
 public:
  static constexpr map::KeyRole kRole = map::KeyRole::kRead;
  using Stream = grpc::ServerWriterInterface<pb::ExportChunk>;
  explicit ExportMapHandler(ServiceContext& context) : context_(context) {}
  void handle(const Principal& who, const pb::ExportMapRequest& request, Stream& stream);

 private:
  ServiceContext& context_;
};

class WatchMapHandler {
 public:
  static constexpr map::KeyRole kRole = map::KeyRole::kRead;
  using Stream = grpc::ServerWriterInterface<pb::MapEvent>;
  explicit WatchMapHandler(ServiceContext& context) : context_(context) {}
  // Until the client cancels (`cancelled` says so) or the server drains.
  void handle(const Principal& who, const pb::WatchMapRequest& request, Stream& stream,
              const std::function<bool()>& cancelled);

 private:
  ServiceContext& context_;
};

}  // namespace waymark::server
