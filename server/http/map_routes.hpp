#pragma once
// The /api/v1 routes: maps, their metadata, trajectories and loop edges,
// tiles, tilesets and exports. Each route checks the caller's key and the
// map's tenant (server/auth, as the gRPC handlers do) and reads through the
// mapping core and the store; none reimplements what core does.
#include "http/httplib_include.hpp"

#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <vector>

#include "http/http_server.hpp"
#include "http/signed_link.hpp"
#include "map/map_store.hpp"

namespace waymark::server::http {

// A private folder under the system's temporary directory, removed with it.
class ScratchDir {
 public:
  ScratchDir();
  ~ScratchDir();
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

class MapRoutes {
 public:
  MapRoutes(ServiceContext& context, HttpOptions options);
  void install(httplib::Server& server);
  // The method and pattern of every route install() adds, from the same table.
  static std::vector<RouteSpec> specs();

 private:
  void list_maps(const httplib::Request& q, httplib::Response& a);
  void get_map(const httplib::Request& q, httplib::Response& a);
  void trajectories(const httplib::Request& q, httplib::Response& a);
  void list_tiles(const httplib::Request& q, httplib::Response& a);
  void get_tile(const httplib::Request& q, httplib::Response& a);
  void live_tileset(const httplib::Request& q, httplib::Response& a);
  void standard_tileset(const httplib::Request& q, httplib::Response& a);
  void export_map(const httplib::Request& q, httplib::Response& a);
  void export_link(const httplib::Request& q, httplib::Response& a);

  // The standard 3D Tiles export of a map at its current version, made on
  // first request and kept until the map changes.
  std::shared_ptr<ScratchDir> tileset_export(map::MapStore& store, const map::MapInfo& map);

  using Handler = void (MapRoutes::*)(const httplib::Request&, httplib::Response&);
  struct Route {
    RouteSpec spec;
    Handler handler;
  };
  static const std::vector<Route>& table();

  ServiceContext& context_;
  HttpOptions options_;
  LinkSigner links_;
  std::mutex tilesets_mutex_;
  struct CachedTileset {
    std::int64_t version = -1;
    std::shared_ptr<ScratchDir> dir;
  };
  std::map<map::MapId, CachedTileset> tilesets_;
};

}  // namespace waymark::server::http
