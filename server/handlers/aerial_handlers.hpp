#pragma once
// AlignAerialToMap: a UAV cloud streamed in chunks, aligned to the map's own
// tiles and optionally kept as its aerial layer (core/mapping/aerial_map.hpp
// does the work; this reads the stream and checks it).
#include <grpcpp/support/sync_stream.h>

#include "auth.hpp"
#include "service_context.hpp"

namespace waymark::server {

class AlignAerialToMapHandler {
 public:
  // Aligning reads the map; keeping the layer also needs ingest.
  static constexpr map::KeyRole kRole = map::KeyRole::kRead;
  using Stream = grpc::ServerReaderInterface<pb::AlignAerialToMapRequest>;
  explicit AlignAerialToMapHandler(ServiceContext& context) : context_(context) {}
  void handle(const Principal& who, Stream& stream, pb::AlignAerialToMapResponse* reply);

 private:
  ServiceContext& context_;
};

}  // namespace waymark::server
