#pragma once
// The gRPC service: checks each call's key and role, then hands the call to
// its handler (server/handlers/, one class per RPC).
#include "handlers/aerial_handlers.hpp"
#include "handlers/cloud_handlers.hpp"
#include "handlers/map_handlers.hpp"
#include "handlers/session_handlers.hpp"
#include "handlers/tile_handlers.hpp"
#include "service_context.hpp"
#include "waymark/v1/waymark.grpc.pb.h"

namespace waymark::server {

class MapService final : public pb::MapService::Service {
 public:
  explicit MapService(ServiceContext& context);

  grpc::Status CreateMap(grpc::ServerContext* c, const pb::CreateMapRequest* q,
                         pb::MapInfo* a) override;
  grpc::Status GetMap(grpc::ServerContext* c, const pb::GetMapRequest* q, pb::MapInfo* a) override;
  grpc::Status ListMaps(grpc::ServerContext* c, const pb::ListMapsRequest* q,
                        pb::ListMapsResponse* a) override;
  grpc::Status DeleteMap(grpc::ServerContext* c, const pb::DeleteMapRequest* q,
                         pb::DeleteMapResponse* a) override;
  grpc::Status OpenSession(grpc::ServerContext* c, const pb::OpenSessionRequest* q,
                           pb::SessionInfo* a) override;
  grpc::Status CloseSession(grpc::ServerContext* c, const pb::CloseSessionRequest* q,
                            pb::SessionInfo* a) override;
  grpc::Status ListSessions(grpc::ServerContext* c, const pb::ListSessionsRequest* q,
                            pb::ListSessionsResponse* a) override;
  grpc::Status StreamScans(
      grpc::ServerContext* c,
      grpc::ServerReaderWriter<pb::StreamScansResponse, pb::StreamScansRequest>* s) override;
  grpc::Status UploadScans(grpc::ServerContext* c, grpc::ServerReader<pb::UploadScansRequest>* s,
                           pb::UploadScansResponse* a) override;
  grpc::Status Register(grpc::ServerContext* c, const pb::RegisterRequest* q,
                        pb::RegisterResponse* a) override;
  grpc::Status AlignAerial(grpc::ServerContext* c, const pb::AlignAerialRequest* q,
                           pb::AlignAerialResponse* a) override;
  grpc::Status QueryPlace(grpc::ServerContext* c, const pb::QueryPlaceRequest* q,
                          pb::QueryPlaceResponse* a) override;
  grpc::Status ExportMap(grpc::ServerContext* c, const pb::ExportMapRequest* q,
                         grpc::ServerWriter<pb::ExportChunk>* s) override;
  grpc::Status ListTiles(grpc::ServerContext* c, const pb::ListTilesRequest* q,
                         pb::ListTilesResponse* a) override;
  grpc::Status GetTile(grpc::ServerContext* c, const pb::GetTileRequest* q, pb::Tile* a) override;
  grpc::Status WatchMap(grpc::ServerContext* c, const pb::WatchMapRequest* q,
                        grpc::ServerWriter<pb::MapEvent>* s) override;
  grpc::Status AlignAerialToMap(grpc::ServerContext* c,
                                grpc::ServerReader<pb::AlignAerialToMapRequest>* s,
                                pb::AlignAerialToMapResponse* a) override;

 private:
  ServiceContext& context_;
  CreateMapHandler create_map_;
  GetMapHandler get_map_;
  ListMapsHandler list_maps_;
  DeleteMapHandler delete_map_;
  OpenSessionHandler open_session_;
  CloseSessionHandler close_session_;
  ListSessionsHandler list_sessions_;
  StreamScansHandler stream_scans_;
  UploadScansHandler upload_scans_;
  RegisterHandler register_;
  AlignAerialHandler align_aerial_;
  QueryPlaceHandler query_place_;
  ExportMapHandler export_map_;
  ListTilesHandler list_tiles_;
  GetTileHandler get_tile_;
  WatchMapHandler watch_map_;
  AlignAerialToMapHandler align_aerial_to_map_;
};

}  // namespace waymark::server
