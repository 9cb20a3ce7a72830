#pragma once
// The map model. A map has sessions (one recording each: a robot run, a
// hand-held walk); a session has keyframes and scans; the pose graph's edges
// join keyframes, also across sessions. Keyframe clouds, in their own local
// frame, are the source of truth: tiles are derived from them and rebuilt
// whenever the optimiser moves a keyframe.
//
// The map frame is a local east-north-up frame in metres, anchored at a
// geodetic origin once GNSS has fixed one.
#include <Eigen/Geometry>
#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "cloud/point_cloud.hpp"
#include "geo/geo_frame.hpp"
#include "tiles/lod.hpp"
#include "tiles/tile_key.hpp"

namespace waymark::map {

using MapId = std::int64_t;
using SessionId = std::int64_t;
using KeyframeId = std::int64_t;
using EdgeId = std::int64_t;
using TenantId = std::int64_t;

// How a map's tiles are cut and compressed; fixed when the map is created.
struct TilingConfig {
  double tile_edge_m = 32.0;
  double precision_m = 0.01;  // guaranteed maximum position error of tile points
  tiles::LodConfig lod;
};

// Throws InputError naming `source` when a value is out of range.
void check_tiling_config(const TilingConfig& tiling, const std::string& source);

struct MapInfo {
  MapId id = 0;
  std::string name;
  // Grows with every change to the map's content (keyframes, poses, edges,
  // origin, tiles), so a client can tell whether it is up to date.
  std::int64_t version = 0;
  std::optional<geo::Geodetic> origin;  // the map frame's ENU origin, once known
  TilingConfig tiling;
  // The tenant that owns the map (the server's access control); none for a
  // map made in-process by the CLI, which only an admin key reaches.
  std::optional<TenantId> tenant;
};

// An organisation using the service: it owns maps and API keys.
struct TenantInfo {
  TenantId id = 0;
  std::string name;
};

// What an API key lets its holder do. Roles are ordered: each includes the
// ones before it (read < ingest < admin).
enum class KeyRole : std::int32_t {
  kRead = 0,    // maps, tiles, export, watch, register
  kIngest = 1,  // and sessions, scans, map creation
  kAdmin = 2,   // and map deletion, every tenant's maps
};

// A stored API key: never the key itself, only a salted hash of its secret
// (auth/api_key.hpp makes and checks them).
struct ApiKeyRecord {
  std::string id;  // public key id, the part of the key before its secret
  TenantId tenant = 0;
  KeyRole role = KeyRole::kRead;
  std::string salt;           // random bytes
  std::string hash;           // keyed hash of the secret with the salt
  double created_unix_s = 0;  // seconds since 1970
  bool revoked = false;
};

struct SessionInfo {
  SessionId id = 0;
  MapId map = 0;
  std::string name;
  std::string sensor;  // e.g. the odometry profile: "spinning", "solid-state"
};

// One GNSS fix attached to a keyframe.
struct GnssFix {
  double time = 0.0;  // seconds, the same clock as keyframe timestamps
  geo::Geodetic position;
  Eigen::Vector3d sigma_enu_m{1.0, 1.0, 1.0};  // standard deviation east, north, up
};

struct Keyframe {
  KeyframeId id = 0;  // assigned by the store
  SessionId session = 0;
  std::int64_t sequence = 0;  // index of the keyframe's scan within its session
  double timestamp = 0.0;     // seconds
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();  // T_map_keyframe (optimised)
  PointCloud cloud;                                        // in the keyframe's own frame
  std::string descriptors;  // opaque bytes owned by place recognition (LinK3D)
  std::vector<GnssFix> gnss;
};

// A keyframe without its heavy parts, for listings.
struct KeyframeMeta {
  KeyframeId id = 0;
  SessionId session = 0;
  std::int64_t sequence = 0;
  double timestamp = 0.0;
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  std::uint64_t points = 0;
  bool tiled = false;  // false: new or moved since the tiles were last built
};

struct KeyframeFilter {
  std::optional<SessionId> session;
  double time_min = -std::numeric_limits<double>::infinity();
  double time_max = std::numeric_limits<double>::infinity();
};

// The pose of one scan, kept relative to a keyframe so that it follows the
// keyframe when the optimiser moves it.
struct ScanPose {
  std::int64_t sequence = 0;
  double timestamp = 0.0;
  KeyframeId keyframe = 0;
  Eigen::Isometry3d keyframe_T_scan = Eigen::Isometry3d::Identity();
};

enum class EdgeKind : int { kOdometry = 0, kLoop = 1 };

// A relative pose measurement between two keyframes of the pose graph.
struct Edge {
  EdgeId id = 0;  // assigned by the store
  KeyframeId from = 0;
  KeyframeId to = 0;
  EdgeKind kind = EdgeKind::kOdometry;
  Eigen::Isometry3d from_T_to = Eigen::Isometry3d::Identity();
  Eigen::Matrix<double, 6, 6> information = Eigen::Matrix<double, 6, 6>::Identity();
};

struct TileMeta {
  tiles::TileKey key;
  // The map version of the write that produced this tile: it grows with every
  // rebuild, also across the tile's removal and re-creation.
  std::int64_t version = 0;
  std::uint64_t points = 0;
  std::uint64_t bytes = 0;
};

struct TileRecord {
  TileMeta meta;
  std::string data;  // the Draco stream (tiles/tile_codec.hpp)
};

}  // namespace waymark::map
