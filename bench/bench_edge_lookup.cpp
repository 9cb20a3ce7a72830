// The odometry edge into a keyframe, as a map's owner looks it up for a
// keyframe another replica committed: the store's indexed lookup
// (MapOwnership::odometry_edge_to) against the peer, reading the map's
// edges and picking the one (what the owner did before).
//
//   bench_edge_lookup --store postgresql://... [--keyframes 3000] [--lookups 200] [--seed 1]
//
// The store must be a shared one (PostgreSQL); the bench makes a map of its
// own in it (one session of --keyframes keyframes of 20 points each, an
// odometry edge between each pair, a loop edge every 10th) and times
// --lookups lookups of random keyframes both ways. Prints one JSON object.
#include <unistd.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <iostream>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "bench_record.hpp"
#include "map/map_store.hpp"

namespace {

using Clock = std::chrono::steady_clock;
using namespace waymark;

struct Settings {
  std::string store;
  int keyframes = 3000;
  int lookups = 200;
  unsigned seed = 1;
};

Settings parse(int argc, char** argv) {
  Settings s;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string flag = argv[i], value = argv[i + 1];
    if (flag == "--store") {
      s.store = value;
    } else if (flag == "--keyframes") {
      s.keyframes = std::stoi(value);
    } else if (flag == "--lookups") {
      s.lookups = std::stoi(value);
    } else if (flag == "--seed") {
      s.seed = static_cast<unsigned>(std::stoul(value));
    } else {
      throw std::runtime_error("unknown flag " + flag);
    }
  }
  if (s.store.empty()) throw std::runtime_error("--store URI (a PostgreSQL store) is required");
  if (s.keyframes < 2 || s.lookups < 1)
    throw std::runtime_error("--keyframes >= 2, --lookups >= 1");
  return s;
}

map::Keyframe small_keyframe(map::SessionId session, int i, std::mt19937& rng) {
  std::uniform_real_distribution<float> spread(-10.0f, 10.0f);
  map::Keyframe k;
  k.session = session;
  k.sequence = i;
  k.timestamp = i * 0.1;
  k.pose = Eigen::Isometry3d::Identity();
  k.pose.translation() = Eigen::Vector3d(i * 1.0, 0.0, 0.0);
  for (int p = 0; p < 20; ++p) k.cloud.xyz.emplace_back(spread(rng), spread(rng), spread(rng));
  return k;
}

// A map of one session: odometry edges along it, a loop every 10th keyframe.
std::vector<map::KeyframeId> build_map(map::MapStore& store, const Settings& s,
                                       map::MapId& map_id) {
  std::mt19937 rng(s.seed);
  const std::string name = "bench-edges-" + std::to_string(getpid());
  map_id = store.create_map(name).id;
  const map::SessionId session = store.create_session(map_id, "drive", "spinning").id;
  std::vector<map::KeyframeId> ids;
  map::Transaction transaction(store);
  for (int i = 0; i < s.keyframes; ++i) {
    ids.push_back(store.add_keyframe(small_keyframe(session, i, rng)));
    if (i == 0) continue;
    map::Edge odometry;
    odometry.from = ids[ids.size() - 2];
    odometry.to = ids.back();
    store.add_edge(odometry);
    if (i >= 10 && i % 10 == 0) {
      map::Edge loop;
      loop.from = ids[ids.size() - 10];
      loop.to = ids.back();
      loop.kind = map::EdgeKind::kLoop;
      store.add_edge(loop);
    }
  }
  transaction.commit();
  return ids;
}

// The peer: every edge of the map read, the one into the keyframe picked.
std::optional<map::Edge> by_scan(map::MapStore& store, map::MapId map_id, map::KeyframeId to) {
  for (const map::Edge& edge : store.list_edges(map_id))
    if (edge.kind == map::EdgeKind::kOdometry && edge.to == to) return edge;
  return std::nullopt;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  try {
    const Settings s = parse(argc, argv);
    const std::unique_ptr<map::MapStore> store = map::open_map_store(s.store);
    map::MapOwnership* ownership = store->ownership();
    if (ownership == nullptr)
      throw std::runtime_error("--store must be a shared (PostgreSQL) store");
    map::MapId map_id = 0;
    const std::vector<map::KeyframeId> ids = build_map(*store, s, map_id);
    std::mt19937 rng(s.seed + 1);
    std::uniform_int_distribution<std::size_t> pick(1, ids.size() - 1);
    std::vector<double> scan_ms, indexed_ms;
    std::size_t disagreements = 0;
    for (int i = 0; i < s.lookups; ++i) {
      const map::KeyframeId to = ids[pick(rng)];
      const auto t0 = Clock::now();
      const std::optional<map::Edge> a = by_scan(*store, map_id, to);
      const auto t1 = Clock::now();
      const std::optional<map::Edge> b = ownership->odometry_edge_to(to);
      const auto t2 = Clock::now();
      scan_ms.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
      indexed_ms.push_back(std::chrono::duration<double, std::milli>(t2 - t1).count());
      if (!a || !b || a->id != b->id) ++disagreements;
    }
    const std::size_t edges = store->list_edges(map_id).size();
    store->delete_map(map_id);
    nlohmann::ordered_json j;
    j["bench"] = "edge_lookup";
    j["invocation"] = bench::invocation<nlohmann::ordered_json>(argc, argv);
    j["keyframes"] = s.keyframes;
    j["edges"] = edges;
    j["lookups"] = s.lookups;
    j["seed"] = s.seed;
    j["peer_list_edges_ms_median"] = median(scan_ms);
    j["indexed_lookup_ms_median"] = median(indexed_ms);
    j["speedup"] = median(scan_ms) / std::max(median(indexed_ms), 1e-9);
    j["disagreements"] = disagreements;
    std::cout << j.dump(2) << "\n";
    return disagreements == 0 ? 0 : 1;
  } catch (const std::exception& e) {
    std::cerr << "bench_edge_lookup: " << e.what() << "\n";
    return 2;
  }
}
