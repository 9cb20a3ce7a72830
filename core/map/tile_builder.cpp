#include "map/tile_builder.hpp"

#include <algorithm>
#include <chrono>
#include <map>
#include <set>

#include "tiles/cloud_tiling.hpp"

namespace waymark::map {

using tiles::kDroppedLevel;

namespace {

// The optional fields a tile keeps from keyframe clouds.
constexpr std::uint32_t kTileFields = kIntensity | kLabel | kRgb;

void append_point(TilePoints& out, const PointCloud& source, std::size_t i, const Vec3f& relative,
                  std::uint32_t session) {
  out.cloud.xyz.push_back(relative);
  if (out.cloud.has_intensity())
    out.cloud.intensity.push_back(source.has_intensity() ? source.intensity[i] : 0.0f);
  if (out.cloud.has_label()) out.cloud.label.push_back(source.has_label() ? source.label[i] : 0);
  if (out.cloud.has_rgb()) {
    out.cloud.rgb.push_back(source.has_rgb() ? source.rgb[i]
                                             : std::array<std::uint16_t, 3>{0, 0, 0});
  }
  out.session.push_back(session);
}

}  // namespace

PlacedKeyframe place_keyframe(Keyframe keyframe, const TileGrid& grid) {
  PlacedKeyframe placed;
  placed.keyframe = std::move(keyframe);
  const PointCloud& cloud = placed.keyframe.cloud;
  const Eigen::Isometry3d& pose = placed.keyframe.pose;
  std::map<CellKey, std::vector<std::uint32_t>> by_cell;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const Vec3d p = pose * cloud.position(i);
    if (!p.allFinite()) continue;
    if (const auto cell = grid.find_cell(p))
      by_cell[*cell].push_back(static_cast<std::uint32_t>(i));
  }
  placed.cells.reserve(by_cell.size());
  placed.members.reserve(by_cell.size());
  for (auto& [cell, members] : by_cell) {
    placed.cells.push_back(cell);
    placed.members.push_back(std::move(members));
  }
  return placed;
}

KeyframeCache::KeyframeCache(MapStore& store, const TileGrid& grid, std::size_t capacity)
    : store_(store), grid_(grid), capacity_(std::max<std::size_t>(capacity, 1)) {}

const PlacedKeyframe& KeyframeCache::get(KeyframeId id) {
  if (const auto it = index_.find(id); it != index_.end()) {
    entries_.splice(entries_.begin(), entries_, it->second);
    return entries_.front();
  }
  entries_.push_front(place_keyframe(store_.get_keyframe(id), grid_));
  index_[id] = entries_.begin();
  if (entries_.size() > capacity_) {
    index_.erase(entries_.back().keyframe.id);
    entries_.pop_back();
  }
  return entries_.front();
}

TilePoints gather_cell_points(KeyframeCache& keyframes, const CellKey& cell,
                              const std::vector<KeyframeId>& ids) {
  TilePoints out;
  out.cloud.origin = keyframes.grid().cell_origin(cell);
  out.has_session = true;
  // First pass: which fields the tile carries and how many points it gets.
  std::uint32_t fields = 0;
  std::size_t total = 0;
  for (KeyframeId id : ids) {
    const PlacedKeyframe& k = keyframes.get(id);
    const auto it = std::lower_bound(k.cells.begin(), k.cells.end(), cell);
    if (it == k.cells.end() || *it != cell) continue;
    fields |= k.keyframe.cloud.fields & kTileFields;
    total += k.members[static_cast<std::size_t>(it - k.cells.begin())].size();
  }
  out.cloud.enable(fields);
  out.cloud.reserve(total);
  out.session.reserve(total);
  for (KeyframeId id : ids) {
    const PlacedKeyframe& k = keyframes.get(id);
    const auto it = std::lower_bound(k.cells.begin(), k.cells.end(), cell);
    if (it == k.cells.end() || *it != cell) continue;
    const PointCloud& cloud = k.keyframe.cloud;
    const auto session = static_cast<std::uint32_t>(k.keyframe.session);
    for (std::uint32_t i : k.members[static_cast<std::size_t>(it - k.cells.begin())]) {
      const Vec3d p = k.keyframe.pose * cloud.position(i);
      append_point(out, cloud, i, (p - out.cloud.origin).cast<float>(), session);
    }
  }
  return out;
}

TileBuilder::TileBuilder(MapStore& store, MapId map, const TileBuilderOptions& options)
    : store_(store), map_(map), options_(options) {}

TileBuildStats TileBuilder::update() {
  return build(false);
}
TileBuildStats TileBuilder::rebuild_all() {
  return build(true);
}

namespace {

// A tile write the build decided on, made before its write transaction.
struct PendingTile {
  TileKey key;
  std::string data;  // empty: remove the tile
  std::uint64_t points = 0;
};

bool same_pose(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return a.matrix() == b.matrix();
}

}  // namespace

TileBuildStats TileBuilder::build(bool everything) {
  const auto start = std::chrono::steady_clock::now();
  TileBuildStats stats;
  // Everything is read and encoded first, with no write transaction open:
  // the store has one writer at a time, and every session's commit would
  // wait for the encoding (seconds on a loaded machine). Only this map's
  // worker moves or tiles its keyframes, so what it read stays true while it
  // encodes; sessions may add keyframes meanwhile, which stay untiled for
  // the next build. The writes then go in one short transaction.
  const MapInfo info = store_.get_map(map_);
  const TileGrid grid(info.tiling.tile_edge_m);
  KeyframeCache cache(store_, grid, options_.keyframe_cache);

  std::vector<KeyframeId> dirty;
  if (everything) {
    for (const KeyframeMeta& k : store_.list_keyframes(map_)) dirty.push_back(k.id);
  } else {
    dirty = store_.untiled_keyframes(map_);
  }
  stats.dirty_keyframes = dirty.size();
  const std::set<KeyframeId> dirty_set(dirty.begin(), dirty.end());

  // Cells to rebuild: where dirty keyframes were (their recorded cells) and
  // where they are now; for a full rebuild also every cell holding a tile.
  std::set<CellKey> cells;
  std::map<CellKey, std::vector<KeyframeId>> arriving;  // dirty keyframes now in a cell
  std::map<KeyframeId, std::vector<CellKey>> footprints;
  std::map<KeyframeId, Eigen::Isometry3d> placed_at;  // the pose each was tiled at
  for (KeyframeId id : dirty) {
    if (stop_requested()) return stopped(stats);
    for (const CellKey& c : store_.keyframe_cells(id)) cells.insert(c);
    const PlacedKeyframe& placed = cache.get(id);
    footprints[id] = placed.cells;
    placed_at[id] = placed.keyframe.pose;
    for (const CellKey& c : placed.cells) {
      cells.insert(c);
      arriving[c].push_back(id);
    }
  }
  std::set<TileKey> existing;
  for (const TileMeta& t : store_.list_tiles(map_)) {
    existing.insert(t.key);
    if (everything) cells.insert(t.key.cell);
  }

  tiles::TileCodecOptions codec;
  codec.precision_m = info.tiling.precision_m;
  codec.method = options_.method;
  codec.order = options_.order;
  codec.speed = options_.speed;
  std::vector<PendingTile> pending;
  for (const CellKey& cell : cells) {
    if (stop_requested()) return stopped(stats);
    // Keyframes that stay where they were keep feeding the cell; dirty ones
    // feed it only if they are in it now.
    std::vector<KeyframeId> ids;
    if (!everything) {
      for (KeyframeId k : store_.cell_keyframes(map_, cell)) {
        if (!dirty_set.count(k)) ids.push_back(k);
      }
    }
    if (const auto it = arriving.find(cell); it != arriving.end()) {
      ids.insert(ids.end(), it->second.begin(), it->second.end());
    }
    std::sort(ids.begin(), ids.end());
    const TilePoints points = gather_cell_points(cache, cell, ids);
    const auto levels = tiles::assign_levels(points.cloud, info.tiling.lod, grid.cell_origin(cell));
    const std::vector<TilePoints> parts =
        tiles::split_levels(points, levels, info.tiling.lod.levels());
    for (int level = 0; level < static_cast<int>(parts.size()); ++level) {
      const TileKey key{cell, level};
      const TilePoints& part = parts[static_cast<std::size_t>(level)];
      if (part.size() == 0) {
        if (existing.count(key)) pending.push_back({key, {}, 0});
        continue;
      }
      pending.push_back({key, tiles::encode_tile(part, codec), part.size()});
    }
    stats.gathered_points += points.size();
    ++stats.cells_rebuilt;
  }
  if (stop_requested()) return stopped(stats);

  const auto write_start = std::chrono::steady_clock::now();
  Transaction transaction(store_);
  for (const PendingTile& tile : pending) {
    if (tile.data.empty()) {
      store_.remove_tile(map_, tile.key);
      ++stats.tiles_removed;
      stats.changes.push_back({tile.key, 0, true});
      continue;
    }
    const std::int64_t version = store_.put_tile(map_, tile.key, tile.data, tile.points);
    stats.changes.push_back({tile.key, version, false});
    ++stats.tiles_written;
    stats.bytes += tile.data.size();
    stats.points += tile.points;
  }
  // A keyframe moved again since it was read (only possible if something
  // besides this map's worker moves keyframes) stays untiled: its recorded
  // cells are kept, so the next build covers where it was and where it is.
  std::map<KeyframeId, Eigen::Isometry3d> now;
  for (const KeyframeMeta& k : store_.list_keyframes(map_)) {
    if (placed_at.count(k.id)) now[k.id] = k.pose;
  }
  for (const auto& [id, footprint] : footprints) {
    const auto it = now.find(id);
    if (it != now.end() && same_pose(it->second, placed_at[id]))
      store_.set_keyframe_cells(id, footprint);
  }
  transaction.commit();
  const auto end = std::chrono::steady_clock::now();
  stats.write_ms = std::chrono::duration<double, std::milli>(end - write_start).count();
  stats.ms = std::chrono::duration<double, std::milli>(end - start).count();
  return stats;
}

bool TileBuilder::stop_requested() const {
  return options_.stop != nullptr && options_.stop->load();
}

TileBuildStats TileBuilder::stopped(TileBuildStats& stats) {
  // Nothing was written: the dirty keyframes stay untiled for the next build.
  TileBuildStats out;
  out.dirty_keyframes = stats.dirty_keyframes;
  out.stopped = true;
  return out;
}

}  // namespace waymark::map
