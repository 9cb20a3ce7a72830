#include "mapping/aerial_map.hpp"
#include "http/map_routes.hpp"

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <fstream>
#include <map>
#include <set>
#include <stdexcept>

#include "common/error.hpp"
#include "http/http_support.hpp"
#include "http/live_tileset.hpp"
#include "http/zip_writer.hpp"
#include "map/export.hpp"
#include "service_context.hpp"

namespace waymark::server::http {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr const char* kMapPath = R"(/api/v1/maps/([^/]+))";
constexpr std::size_t kReadChunk = 1 << 20;

// Tiles and tilesets may change at any moment: a client revalidates (the
// ETag makes that a 304 when nothing changed).
constexpr const char* kRevalidate = "private, no-cache";
// A URL naming a tile's version names bytes that never change.
constexpr const char* kImmutable = "private, max-age=31536000, immutable";

std::int64_t unix_now() {
  return std::chrono::duration_cast<std::chrono::seconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

json vec(const Vec3d& v) {
  return json::array({v.x(), v.y(), v.z()});
}

json crs_json(const map::MapInfo& m) {
  json crs = {{"wkt", map::export_crs_wkt(m, map::ExportCoordinates::kMap)}};
  if (m.origin) {
    char text[160];
    std::snprintf(text, sizeof text, "local ENU at %.7f, %.7f, %.2f m (WGS 84)", m.origin->lat_deg,
                  m.origin->lon_deg, m.origin->h_m);
    crs["name"] = text;
    crs["utm_available"] = true;
  } else {
    crs["name"] = "local map frame (no geodetic origin yet)";
    crs["utm_available"] = false;
  }
  return crs;
}

json map_summary(map::MapStore& store, const map::MapInfo& m) {
  json out = {{"name", m.name}, {"version", m.version}};
  out["tenant"] = m.tenant ? json(store.get_tenant(*m.tenant).name) : json(nullptr);
  return out;
}

json map_details(map::MapStore& store, const map::MapInfo& m) {
  json out = map_summary(store, m);
  const std::vector<map::KeyframeMeta> keyframes = store.list_keyframes(m.id);
  std::map<map::SessionId, std::size_t> per_session;
  for (const map::KeyframeMeta& k : keyframes) ++per_session[k.session];
  json sessions = json::array();
  for (const map::SessionInfo& s : store.list_sessions(m.id)) {
    sessions.push_back(
        {{"id", s.id}, {"name", s.name}, {"sensor", s.sensor}, {"keyframes", per_session[s.id]}});
  }
  out["sessions"] = sessions;
  out["keyframes"] = keyframes.size();
  out["origin"] = m.origin ? json{{"lat_deg", m.origin->lat_deg},
                                  {"lon_deg", m.origin->lon_deg},
                                  {"h_m", m.origin->h_m}}
                           : json(nullptr);
  out["crs"] = crs_json(m);
  out["tiling"] = {{"tile_edge_m", m.tiling.tile_edge_m},
                   {"precision_m", m.tiling.precision_m},
                   {"levels", m.tiling.lod.levels()},
                   {"level_voxel_m", m.tiling.lod.voxel_m}};
  std::uint64_t points = 0;
  std::uint64_t bytes = 0;
  const std::vector<map::TileMeta> tiles = store.list_tiles(m.id);
  for (const map::TileMeta& t : tiles) {
    points += t.points;
    bytes += t.bytes;
  }
  out["tiles"] = {{"count", tiles.size()}, {"points", points}, {"bytes", bytes}};
  return out;
}

// "L{level}_{x}_{y}_{z}" from the route, checked.
tiles::TileKey tile_key_of(const std::string& name) {
  const auto key = tiles::parse_tile_key_name(name);
  if (!key || !tiles::in_range(*key)) {
    throw HttpError(400, "'" + name + "' is not a tile name (L{level}_{x}_{y}_{z})");
  }
  return *key;
}

std::string file_safe(const std::string& name) {
  std::string out = name;
  for (char& c : out) {
    const bool keep = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                      c == '-' || c == '_' || c == '.';
    if (!keep) c = '_';
  }
  return out.empty() ? "map" : out;
}

// What an export request asks for, checked before any work starts.
struct ExportRequest {
  map::ExportOptions options;
  std::string extension;  // of the download
  std::string mime;
  bool zipped = false;  // a folder format, sent as one zip
};

ExportRequest export_request(const httplib::Request& q, const map::MapInfo& m) {
  ExportRequest r;
  const std::string format = param(q, "format", "las");
  const auto chosen = map::export_format_from_name(format);
  if (!chosen)
    throw HttpError(400, "format '" + format + "' is unknown: use las, ply, pcd, drc or 3dtiles");
  r.options.format = *chosen;
  r.zipped = *chosen == map::ExportFormat::kDrc || *chosen == map::ExportFormat::k3dTiles;
  r.extension = r.zipped ? format + ".zip" : format;
  r.mime = r.zipped ? "application/zip" : "application/octet-stream";
  const std::string version = param(q, "version", "1.4");
  if (*chosen == map::ExportFormat::kLas) {
    if (version != "1.4" && version != "1.2") {
      throw HttpError(400, "LAS version '" + version + "' is not written: use 1.4 or 1.2");
    }
    r.options.las_version_minor = version == "1.2" ? 2 : 4;
  } else if (q.has_param("version")) {
    throw HttpError(400, "version applies to format las only");
  }
  const std::string frame = param(q, "frame", "map");
  if (frame == "map" || frame == "enu") {
    r.options.coordinates = map::ExportCoordinates::kMap;
  } else if (frame == "utm") {
    if (!m.origin) {
      throw HttpError(
          409, "map '" + m.name + "' has no geodetic origin yet, so no UTM frame; use frame=map");
    }
    r.options.coordinates = map::ExportCoordinates::kUtm;
  } else {
    throw HttpError(400, "frame '" + frame + "' is unknown: use map, enu or utm");
  }
  r.options.filter.max_level =
      static_cast<int>(int_param(q, "max_level", -1, -1, m.tiling.lod.levels() - 1));
  return r;
}

// Every file under `root`, tiles before the index that names them.
std::vector<std::string> folder_files(const fs::path& root) {
  std::vector<std::string> names;
  for (const auto& entry : fs::recursive_directory_iterator(root)) {
    if (entry.is_regular_file()) names.push_back(fs::relative(entry.path(), root).generic_string());
  }
  std::sort(names.begin(), names.end(), [](const std::string& a, const std::string& b) {
    const bool ia = a.find('/') == std::string::npos && a.ends_with(".json");
    const bool ib = b.find('/') == std::string::npos && b.ends_with(".json");
    if (ia != ib) return ib;
    return a < b;
  });
  return names;
}

// Serves a finished file; HTTP range requests are answered from it too.
void send_file(httplib::Response& a, const fs::path& path, const std::string& mime,
               std::shared_ptr<ScratchDir> keep_alive) {
  auto in = std::make_shared<std::ifstream>(path, std::ios::binary);
  if (!*in) throw std::runtime_error(path.string() + ": cannot read the export back");
  const auto size = static_cast<std::size_t>(fs::file_size(path));
  a.set_header("Accept-Ranges", "bytes");
  a.set_content_provider(size, mime,
                         [in, keep_alive = std::move(keep_alive)](
                             std::size_t offset, std::size_t length, httplib::DataSink& sink) {
                           std::string chunk(std::min(length, kReadChunk), '\0');
                           in->seekg(static_cast<std::streamoff>(offset));
                           in->read(chunk.data(), static_cast<std::streamsize>(chunk.size()));
                           const auto got = static_cast<std::size_t>(in->gcount());
                           return got > 0 && sink.write(chunk.data(), got);
                         });
}

}  // namespace

ScratchDir::ScratchDir() {
  std::string pattern = (fs::temp_directory_path() / "waymarkd-http-XXXXXX").string();
  if (::mkdtemp(pattern.data()) == nullptr) {
    throw std::runtime_error(pattern + ": cannot create a scratch folder");
  }
  path_ = pattern;
}

ScratchDir::~ScratchDir() {
  std::error_code ignored;
  fs::remove_all(path_, ignored);
}

MapRoutes::MapRoutes(ServiceContext& context, HttpOptions options)
    : context_(context), options_(std::move(options)) {}

const std::vector<MapRoutes::Route>& MapRoutes::table() {
  const std::string m = kMapPath;
  static const std::vector<Route> routes = {
      {{"GET", "/api/v1/maps"}, &MapRoutes::list_maps},
      {{"GET", m}, &MapRoutes::get_map},
      {{"GET", m + "/trajectories"}, &MapRoutes::trajectories},
      {{"GET", m + "/tiles"}, &MapRoutes::list_tiles},
      {{"GET", m + R"(/tiles/(L\d+_-?\d+_-?\d+_-?\d+)\.drc)"}, &MapRoutes::get_tile},
      {{"GET", m + R"(/tileset\.json)"}, &MapRoutes::live_tileset},
      {{"GET", m + R"(/3dtiles/(tileset\.json|tiles/L\d+_-?\d+_-?\d+_-?\d+\.pnts))"},
       &MapRoutes::standard_tileset},
      {{"GET", m + "/export"}, &MapRoutes::export_map},
      {{"GET", m + "/export-link"}, &MapRoutes::export_link},
  };
  return routes;
}

std::vector<RouteSpec> MapRoutes::specs() {
  std::vector<RouteSpec> out;
  for (const Route& r : table()) out.push_back(r.spec);
  return out;
}

void MapRoutes::install(httplib::Server& server) {
  for (const Route& r : table()) {
    // Maps are read over HTTP only (HttpServer answers the other methods).
    if (r.spec.method != "GET") throw std::logic_error("map routes are GET routes");
    server.Get(r.spec.pattern,
               [this, handler = r.handler](const httplib::Request& q, httplib::Response& a) {
                 guarded(q, a, [&] { (this->*handler)(q, a); });
               });
  }
}

void MapRoutes::list_maps(const httplib::Request& q, httplib::Response& a) {
  const Principal who = caller(context_, links_, q, false);
  auto store = context_.stores().lease();
  json maps = json::array();
  for (const map::MapInfo& m : store->list_maps()) {
    if (mapping::is_layer_map_name(m.name)) continue;  // an aerial layer, shown with its map
    const bool visible = who.role == map::KeyRole::kAdmin || (m.tenant && *m.tenant == who.tenant);
    if (visible) maps.push_back(map_summary(*store, m));
  }
  a.set_header("Cache-Control", kRevalidate);
  send_json(a, {{"maps", maps}});
}

void MapRoutes::get_map(const httplib::Request& q, httplib::Response& a) {
  const Principal who = caller(context_, links_, q, false);
  auto store = context_.stores().lease();
  const map::MapInfo m = resolve_map(*store, who, q.matches[1]);
  a.set_header("Cache-Control", kRevalidate);
  if (not_modified(q, a, "map-" + std::to_string(m.version))) return;
  send_json(a, map_details(*store, m));
}

void MapRoutes::trajectories(const httplib::Request& q, httplib::Response& a) {
  const Principal who = caller(context_, links_, q, false);
  auto store = context_.stores().lease();
  const map::MapInfo m = resolve_map(*store, who, q.matches[1]);
  a.set_header("Cache-Control", kRevalidate);
  if (not_modified(q, a, "trajectories-" + std::to_string(m.version))) return;
  std::vector<map::KeyframeMeta> keyframes = store->list_keyframes(m.id);
  std::sort(keyframes.begin(), keyframes.end(), [](const auto& x, const auto& y) {
    return std::tie(x.session, x.sequence) < std::tie(y.session, y.sequence);
  });
  std::map<map::KeyframeId, const map::KeyframeMeta*> by_id;
  std::map<map::SessionId, json> positions;
  for (const map::KeyframeMeta& k : keyframes) {
    by_id[k.id] = &k;
    positions[k.session].push_back(vec(k.pose.translation()));
  }
  json sessions = json::array();
  for (const map::SessionInfo& s : store->list_sessions(m.id)) {
    json path = positions.contains(s.id) ? positions[s.id] : json::array();
    sessions.push_back({{"id", s.id}, {"name", s.name}, {"positions", path}});
  }
  json loops = json::array();
  for (const map::Edge& e : store->list_edges(m.id)) {
    if (e.kind != map::EdgeKind::kLoop || !by_id.contains(e.from) || !by_id.contains(e.to))
      continue;
    const map::KeyframeMeta& from = *by_id[e.from];
    const map::KeyframeMeta& to = *by_id[e.to];
    loops.push_back({{"from", vec(from.pose.translation())},
                     {"to", vec(to.pose.translation())},
                     {"from_session", from.session},
                     {"to_session", to.session}});
  }
  send_json(a, {{"map_version", m.version}, {"sessions", sessions}, {"loops", loops}});
}

void MapRoutes::list_tiles(const httplib::Request& q, httplib::Response& a) {
  const Principal who = caller(context_, links_, q, false);
  const long long since = int_param(q, "since", 0, 0, std::numeric_limits<std::int64_t>::max());
  auto store = context_.stores().lease();
  const map::MapInfo m = resolve_map(*store, who, q.matches[1]);
  a.set_header("Cache-Control", kRevalidate);
  if (not_modified(q, a, "tiles-" + std::to_string(m.version) + "-" + std::to_string(since))) {
    return;
  }
  json tiles = json::array();
  for (const map::TileMeta& t : store->list_tiles(m.id)) {
    if (t.version <= since) continue;
    tiles.push_back({{"name", tiles::tile_key_name(t.key)},
                     {"level", t.key.level},
                     {"cell", {t.key.cell.x, t.key.cell.y, t.key.cell.z}},
                     {"version", t.version},
                     {"points", t.points},
                     {"bytes", t.bytes}});
  }
  send_json(a, {{"map_version", m.version}, {"tiles", tiles}});
}

void MapRoutes::get_tile(const httplib::Request& q, httplib::Response& a) {
  const Principal who = caller(context_, links_, q, false);
  const tiles::TileKey key = tile_key_of(q.matches[2]);
  auto store = context_.stores().lease();
  const map::MapInfo m = resolve_map(*store, who, q.matches[1]);
  std::optional<map::TileRecord> tile = store->get_tile(m.id, key);
  if (!tile) {
    throw HttpError(404, "map '" + m.name + "' has no tile " + tiles::tile_key_name(key) +
                             " (the tile index at /tiles names them)");
  }
  const bool versioned = param(q, "v") == std::to_string(tile->meta.version);
  a.set_header("Cache-Control", versioned ? kImmutable : kRevalidate);
  a.set_header("X-Waymark-Points", std::to_string(tile->meta.points));
  if (not_modified(q, a, "tile-" + std::to_string(tile->meta.version))) return;
  a.set_content(tile->data, "application/octet-stream");
}

void MapRoutes::live_tileset(const httplib::Request& q, httplib::Response& a) {
  const Principal who = caller(context_, links_, q, false);
  auto store = context_.stores().lease();
  const map::MapInfo m = resolve_map(*store, who, q.matches[1]);
  a.set_header("Cache-Control", kRevalidate);
  if (not_modified(q, a, "tileset-" + std::to_string(m.version))) return;
  send_json(a, http::live_tileset(m, store->list_tiles(m.id)));
}

std::shared_ptr<ScratchDir> MapRoutes::tileset_export(map::MapStore& store, const map::MapInfo& m) {
  // One export at a time per server: it re-encodes every tile as .pnts.
  const std::lock_guard lock(tilesets_mutex_);
  CachedTileset& cached = tilesets_[m.id];
  if (cached.version == m.version && cached.dir) return cached.dir;
  auto dir = std::make_shared<ScratchDir>();
  map::ExportOptions options;
  options.format = map::ExportFormat::k3dTiles;
  options.out = (dir->path() / "tileset").string();
  map::export_map(store, m.id, options);
  cached = {m.version, dir};
  return dir;
}

void MapRoutes::standard_tileset(const httplib::Request& q, httplib::Response& a) {
  const Principal who = caller(context_, links_, q, false);
  auto store = context_.stores().lease();
  const map::MapInfo m = resolve_map(*store, who, q.matches[1]);
  a.set_header("Cache-Control", kRevalidate);
  if (not_modified(q, a, "3dtiles-" + std::to_string(m.version))) return;
  const std::shared_ptr<ScratchDir> dir = tileset_export(*store, m);
  // The route's pattern admits only tileset.json and tiles/L*.pnts names.
  const fs::path file = dir->path() / "tileset" / std::string(q.matches[2]);
  if (!fs::is_regular_file(file)) {
    throw HttpError(404, "map '" + m.name + "' has no 3D Tiles file " + std::string(q.matches[2]));
  }
  const bool index = file.extension() == ".json";
  send_file(a, file, index ? "application/json" : "application/octet-stream", dir);
}

void MapRoutes::export_map(const httplib::Request& q, httplib::Response& a) {
  const Principal who = caller(context_, links_, q, true);
  auto store = context_.stores().lease();
  const map::MapInfo m = resolve_map(*store, who, q.matches[1]);
  ExportRequest r = export_request(q, m);
  auto scratch = std::make_shared<ScratchDir>();
  const fs::path out = scratch->path() / ("export." + r.extension);
  r.options.out = r.zipped ? (scratch->path() / "folder").string() : out.string();
  map::ExportStats stats;
  try {
    stats = map::export_map(*store, m.id, r.options);
  } catch (const InputError& e) {
    throw HttpError(409, e.what());
  }
  if (r.zipped) write_zip(r.options.out, folder_files(r.options.out), out);
  a.set_header("Content-Disposition",
               "attachment; filename=\"" + file_safe(m.name) + "." + r.extension + "\"");
  a.set_header("X-Waymark-Points", std::to_string(stats.points));
  a.set_header("Cache-Control", "private, no-store");
  send_file(a, out, r.mime, scratch);
}

void MapRoutes::export_link(const httplib::Request& q, httplib::Response& a) {
  const Principal who = caller(context_, links_, q, false);
  auto store = context_.stores().lease();
  const map::MapInfo m = resolve_map(*store, who, q.matches[1]);
  export_request(q, m);  // refuse a link that could only fail
  std::map<std::string, std::string> params;
  for (const auto& [name, value] : q.params) params[name] = value;
  const long long seconds = int_param(q, "seconds", options_.link_seconds, 10, 86400);
  params.erase("seconds");
  const std::int64_t expires = unix_now() + seconds;
  // The link names the map as its key reaches it: an admin's link to
  // another tenant's map must not land on its own tenant's map of that name.
  const std::string address = map_address(*store, who, m);
  const std::string path = "/api/v1/maps/" + address + "/export";
  const std::string url = "/api/v1/maps/" + url_encode(address) + "/export?" +
                          links_.sign(path, params, who.key_id, expires);
  a.set_header("Cache-Control", "private, no-store");
  send_json(a, {{"url", url}, {"expires_unix", expires}});
}

}  // namespace waymark::server::http
