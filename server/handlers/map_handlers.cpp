#include "handlers/map_handlers.hpp"

#include <cmath>

#include "common/error.hpp"
#include "mapping/aerial_map.hpp"
#include "rpc_error.hpp"

namespace waymark::server {

void CreateMapHandler::handle(const Principal& who, const pb::CreateMapRequest& request,
                              pb::MapInfo* reply) {
  check_name(request.name(), "name");
  map::TilingConfig tiling;
  if (request.tile_edge_m() != 0.0) {
    if (!std::isfinite(request.tile_edge_m()) || request.tile_edge_m() < 1.0 ||
        request.tile_edge_m() > 1024.0) {
      throw InvalidRequest("tile_edge_m must lie in [1, 1024] metres (0: the default 32)");
    }
    tiling.tile_edge_m = request.tile_edge_m();
  }
  if (request.tile_precision_m() != 0.0) {
    if (!std::isfinite(request.tile_precision_m()) || request.tile_precision_m() < 1e-4 ||
        request.tile_precision_m() > 1.0) {
      throw InvalidRequest("tile_precision_m must lie in [0.0001, 1] metres (0: the default 0.01)");
    }
    tiling.precision_m = request.tile_precision_m();
  }
  std::optional<geo::Geodetic> origin;
  if (request.has_origin()) origin = from_proto(request.origin(), "origin");

  const auto taken = [&] {
    return RpcError(grpc::StatusCode::ALREADY_EXISTS,
                    "the map name '" + request.name() + "' is taken; choose another");
  };
  auto store = context_.stores().lease();
  map::MapId created = 0;
  try {
    // Names are unique within the caller's tenant only: another tenant's
    // map of that name is neither seen nor in the way.
    map::Transaction tx(*store);
    if (store->find_map(request.name(), who.tenant)) throw taken();
    created = store->create_map(request.name(), tiling, who.tenant).id;
    if (origin) store->set_geodetic_origin(created, *origin);
    tx.commit();
  } catch (const InputError&) {
    // Another replica sharing the store created the name between our look
    // and our insert (its unique key refused ours): the name is taken.
    if (store->find_map(request.name(), who.tenant)) throw taken();
    throw;
  }
  context_.describe(*store, store->get_map(created), reply);
}

void GetMapHandler::handle(const Principal& who, const pb::GetMapRequest& request,
                           pb::MapInfo* reply) {
  auto store = context_.stores().lease();
  context_.describe(*store, resolve_map(*store, who, request.name()), reply);
}

void ListMapsHandler::handle(const Principal& who, const pb::ListMapsRequest&,
                             pb::ListMapsResponse* reply) {
  auto store = context_.stores().lease();
  for (const map::MapInfo& m : store->list_maps()) {
    if (mapping::is_layer_map_name(m.name)) continue;  // shown with its map
    const bool visible = who.role == map::KeyRole::kAdmin || (m.tenant && *m.tenant == who.tenant);
    if (visible) context_.describe(*store, m, reply->add_maps());
  }
}

void DeleteMapHandler::handle(const Principal& who, const pb::DeleteMapRequest& request,
                              pb::DeleteMapResponse*) {
  auto store = context_.stores().lease();
  const map::MapInfo found = resolve_map(*store, who, request.name());
  if (const std::size_t open = context_.sessions().open_in(found.id); open > 0) {
    throw RpcError(grpc::StatusCode::FAILED_PRECONDITION,
                   "map '" + found.name + "' has " + std::to_string(open) +
                       " session(s) streaming or uploading; end them first");
  }
  // Queued map-level work must not write into a deleted map.
  context_.builder().flush(found.id);
  map::Transaction tx(*store);
  mapping::delete_aerial_layer(*store, found);
  store->delete_map(found.id);
  tx.commit();
}

}  // namespace waymark::server
