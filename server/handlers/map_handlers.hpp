#pragma once
// CreateMap, GetMap, ListMaps, DeleteMap: one handler class per RPC. Each
// takes the authenticated caller (the service checks the key first) and
// throws RpcError / InvalidRequest for a refusal (see rpc_error.hpp).
#include "auth.hpp"
#include "service_context.hpp"

namespace waymark::server {

class CreateMapHandler {
 public:
  static constexpr map::KeyRole kRole = map::KeyRole::kIngest;
  explicit CreateMapHandler(ServiceContext& context) : context_(context) {}
  void handle(const Principal& who, const pb::CreateMapRequest& request, pb::MapInfo* reply);

 private:
  ServiceContext& context_;
};

class GetMapHandler {
 public:
  static constexpr map::KeyRole kRole = map::KeyRole::kRead;
  explicit GetMapHandler(ServiceContext& context) : context_(context) {}
  void handle(const Principal& who, const pb::GetMapRequest& request, pb::MapInfo* reply);

 private:
  ServiceContext& context_;
};

class ListMapsHandler {
 public:
  static constexpr map::KeyRole kRole = map::KeyRole::kRead;
  explicit ListMapsHandler(ServiceContext& context) : context_(context) {}
  void handle(const Principal& who, const pb::ListMapsRequest& request,
              pb::ListMapsResponse* reply);

 private:
  ServiceContext& context_;
};

class DeleteMapHandler {
 public:
  static constexpr map::KeyRole kRole = map::KeyRole::kAdmin;
  explicit DeleteMapHandler(ServiceContext& context) : context_(context) {}
  void handle(const Principal& who, const pb::DeleteMapRequest& request,
              pb::DeleteMapResponse* reply);

 private:
  ServiceContext& context_;
};

}  // namespace waymark::server
