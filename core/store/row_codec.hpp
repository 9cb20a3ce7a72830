#pragma once
// How the map's values are laid out in a store's columns, shared by every
// backend so that a map moved between SQLite and PostgreSQL reads the same:
// poses as 12 little-endian doubles (row-major 3x4), information matrices as
// 36, GNSS fixes as 7 doubles each, the level-of-detail list as text
// ("1,0.25" or "1,0.25;0.05" with the map resolution). Readers check sizes
// and finiteness and throw InputError("corrupt store: ...") naming `source`.
#include <Eigen/Geometry>
#include <string>
#include <string_view>
#include <vector>

#include "map/map_types.hpp"
#include "tiles/lod.hpp"

namespace waymark::store {

std::string doubles_blob(const double* values, std::size_t n);
// `expected` doubles (any number when 0).
std::vector<double> blob_doubles(std::string_view blob, std::size_t expected,
                                 const std::string& source, const char* what);

std::string pose_blob(const Eigen::Isometry3d& pose);
Eigen::Isometry3d blob_pose(std::string_view blob, const std::string& source);
// What every backend refuses before storing (InputError naming `store`): a
// pose with a non-finite entry, a keyframe with a bad pose or timestamp, an
// edge with a bad transform or information matrix, a geodetic origin off
// the ellipsoid's ranges.
void check_pose(const Eigen::Isometry3d& pose, const std::string& source);
void check_keyframe(const map::Keyframe& keyframe, const std::string& store);
void check_edge(const map::Edge& edge, const std::string& store);
void check_origin(const geo::Geodetic& origin, const std::string& store);

// An API key record's id (1-64 of [A-Za-z0-9_-]), salt and hash must be
// non-empty and its role known.
void check_api_key(const map::ApiKeyRecord& key, const std::string& store);
std::string gnss_blob(const std::vector<map::GnssFix>& fixes);
std::vector<map::GnssFix> blob_gnss(std::string_view blob, const std::string& source);

std::string lod_text(const tiles::LodConfig& lod);
tiles::LodConfig parse_lod(const std::string& text, const std::string& source);

}  // namespace waymark::store
