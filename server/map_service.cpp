#include "map_service.hpp"

#include "rpc_error.hpp"

namespace waymark::server {

MapService::MapService(ServiceContext& context)
    : context_(context),
      create_map_(context),
      get_map_(context),
      list_maps_(context),
      delete_map_(context),
      open_session_(context),
      close_session_(context),
      list_sessions_(context),
      stream_scans_(context),
      upload_scans_(context),
      register_(context),
      align_aerial_(context),
      query_place_(context),
      export_map_(context),
      list_tiles_(context),
      get_tile_(context),
      watch_map_(context),
      align_aerial_to_map_(context) {}

namespace {

// Authenticates for the handler's role, then runs it.
template <class Handler, class Request, class Reply>
grpc::Status unary(const char* name, ServiceContext& context, Handler& handler,
                   grpc::ServerContext* call, const Request* request, Reply* reply) {
  return guarded(name, [&] {
    const Principal who = context.auth().authenticate(*call, Handler::kRole);
    handler.handle(who, *request, reply);
  });
}

}  // namespace

grpc::Status MapService::CreateMap(grpc::ServerContext* c, const pb::CreateMapRequest* q,
                                   pb::MapInfo* a) {
  return unary("CreateMap", context_, create_map_, c, q, a);
}
grpc::Status MapService::GetMap(grpc::ServerContext* c, const pb::GetMapRequest* q,
                                pb::MapInfo* a) {
  return unary("GetMap", context_, get_map_, c, q, a);
}
grpc::Status MapService::ListMaps(grpc::ServerContext* c, const pb::ListMapsRequest* q,
                                  pb::ListMapsResponse* a) {
  return unary("ListMaps", context_, list_maps_, c, q, a);
}
grpc::Status MapService::DeleteMap(grpc::ServerContext* c, const pb::DeleteMapRequest* q,
                                   pb::DeleteMapResponse* a) {
  return unary("DeleteMap", context_, delete_map_, c, q, a);
}
grpc::Status MapService::OpenSession(grpc::ServerContext* c, const pb::OpenSessionRequest* q,
                                     pb::SessionInfo* a) {
  return unary("OpenSession", context_, open_session_, c, q, a);
}
grpc::Status MapService::CloseSession(grpc::ServerContext* c, const pb::CloseSessionRequest* q,
                                      pb::SessionInfo* a) {
  return unary("CloseSession", context_, close_session_, c, q, a);
}
grpc::Status MapService::ListSessions(grpc::ServerContext* c, const pb::ListSessionsRequest* q,
                                      pb::ListSessionsResponse* a) {
  return unary("ListSessions", context_, list_sessions_, c, q, a);
}
grpc::Status MapService::Register(grpc::ServerContext* c, const pb::RegisterRequest* q,
                                  pb::RegisterResponse* a) {
  return unary("Register", context_, register_, c, q, a);
}
grpc::Status MapService::AlignAerial(grpc::ServerContext* c, const pb::AlignAerialRequest* q,
                                     pb::AlignAerialResponse* a) {
  return unary("AlignAerial", context_, align_aerial_, c, q, a);
}
grpc::Status MapService::QueryPlace(grpc::ServerContext* c, const pb::QueryPlaceRequest* q,
                                    pb::QueryPlaceResponse* a) {
  return unary("QueryPlace", context_, query_place_, c, q, a);
}
grpc::Status MapService::ListTiles(grpc::ServerContext* c, const pb::ListTilesRequest* q,
                                   pb::ListTilesResponse* a) {
  return unary("ListTiles", context_, list_tiles_, c, q, a);
}
grpc::Status MapService::GetTile(grpc::ServerContext* c, const pb::GetTileRequest* q, pb::Tile* a) {
  return unary("GetTile", context_, get_tile_, c, q, a);
}

grpc::Status MapService::StreamScans(
    grpc::ServerContext* c,
    grpc::ServerReaderWriter<pb::StreamScansResponse, pb::StreamScansRequest>* s) {
  return guarded("StreamScans", [&] {
    const Principal who = context_.auth().authenticate(*c, StreamScansHandler::kRole);
    stream_scans_.handle(who, *s, [c] { return c->IsCancelled(); });
  });
}

grpc::Status MapService::UploadScans(grpc::ServerContext* c,
                                     grpc::ServerReader<pb::UploadScansRequest>* s,
                                     pb::UploadScansResponse* a) {
  return guarded("UploadScans", [&] {
    const Principal who = context_.auth().authenticate(*c, UploadScansHandler::kRole);
    upload_scans_.handle(who, *s, a);
  });
}

grpc::Status MapService::ExportMap(grpc::ServerContext* c, const pb::ExportMapRequest* q,
                                   grpc::ServerWriter<pb::ExportChunk>* s) {
  return guarded("ExportMap", [&] {
    const Principal who = context_.auth().authenticate(*c, ExportMapHandler::kRole);
    export_map_.handle(who, *q, *s);
  });
}

grpc::Status MapService::WatchMap(grpc::ServerContext* c, const pb::WatchMapRequest* q,
                                  grpc::ServerWriter<pb::MapEvent>* s) {
  return guarded("WatchMap", [&] {
    const Principal who = context_.auth().authenticate(*c, WatchMapHandler::kRole);
    watch_map_.handle(who, *q, *s, [c] { return c->IsCancelled(); });
  });
}

grpc::Status MapService::AlignAerialToMap(grpc::ServerContext* c,
                                          grpc::ServerReader<pb::AlignAerialToMapRequest>* s,
                                          pb::AlignAerialToMapResponse* a) {
  return guarded("AlignAerialToMap", [&] {
    const Principal who = context_.auth().authenticate(*c, AlignAerialToMapHandler::kRole);
    align_aerial_to_map_.handle(who, *s, a);
  });
}

}  // namespace waymark::server
