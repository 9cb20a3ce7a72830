// waymark align-aerial --server ADDR --map NAME FILE [--keep-layer]: the UAV
// cloud FILE streamed to waymarkd (AlignAerialToMap) and aligned against the
// map's own tiles there. Prints the JSON of the local `align-aerial` (the map
// takes the LiDAR cloud's place) and what the server adds: the map's points,
// levels and version, and the layer it kept.
#include <unistd.h>

#include <cstdio>
#include <functional>
#include <iostream>
#include <string>

#include "aerial_output.hpp"
#include "args.hpp"
#include "cloud/io.hpp"
#include "commands.hpp"
#include "common/error.hpp"
#include "output.hpp"
#include "remote_options.hpp"
#include "waymark_client.hpp"

namespace waymark::cli {

namespace {

namespace pb = ::waymark::v1;

Eigen::Matrix4d matrix_of(const pb::Transform& t) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  if (t.m_size() != 16) return m;
  for (int k = 0; k < 16; ++k) m(k / 4, k % 4) = t.m(k);
  return m;
}

// The server's answer as the local alignment's result: the map is the target.
aerial::AerialResult result_of(const pb::AlignAerialToMapResponse& r) {
  aerial::AerialResult result;
  result.scale = r.scale();
  result.transform = matrix_of(r.transform());
  // transform = [scale * rotation | translation]
  if (r.scale() > 0.0) result.rotation = result.transform.topLeftCorner<3, 3>() / r.scale();
  result.translation = result.transform.topRightCorner<3, 1>();
  result.matches = r.matches();
  result.ms = r.ms();
  result.converged = r.converged();
  result.reason = r.reason();
  result.method = r.method();
  result.candidate_matches = r.candidate_matches();
  result.source_keypoints = r.uav_keypoints();
  result.target_keypoints = r.map_keypoints();
  result.correlation = r.correlation();
  result.rms = r.rms();
  result.fitness = r.fitness();
  result.observability = r.observability();
  return result;
}

Json reply_json(const pb::AlignAerialToMapResponse& r, const std::string& map) {
  // The map's tile points stand for the LiDAR cloud.
  Json j = aerial_result_json(result_of(r), r.uav_points(), r.map_points());
  j["map"] = map;
  j["map_points"] = r.map_points();
  j["map_levels"] = r.map_levels();
  j["map_version"] = r.map_version();
  j["layer_kept"] = r.layer_kept();
  if (r.layer_kept()) {
    j["layer_id"] = r.layer_id();
    j["layer_version"] = r.layer_version();
    j["layer_tiles"] = r.layer_tiles();
    j["layer_points"] = r.layer_points();
  }
  return j;
}

void print_human(const Json& j) {
  std::printf("%s (%s, %.0f ms) against map '%s' (%llu points from %u tile levels)\n",
              j["converged"].get<bool>() ? "converged" : "NOT converged",
              j["method"].get<std::string>().c_str(), j["ms"].get<double>(),
              j["map"].get<std::string>().c_str(),
              static_cast<unsigned long long>(j["map_points"].get<std::uint64_t>()),
              j["map_levels"].get<unsigned>());
  if (!j["converged"].get<bool>())
    std::printf("reason      %s\n", j["reason"].get<std::string>().c_str());
  std::printf("scale       %.6f\n", j["scale"].get<double>());
  std::printf("matches     %llu\n",
              static_cast<unsigned long long>(j["matches"].get<std::uint64_t>()));
  std::printf("T_map_uav\n");
  const Json& t = j["transform"];
  for (std::size_t row = 0; row < 4; ++row)
    std::printf("  % .9f % .9f % .9f % .6f\n", t[row * 4].get<double>(),
                t[row * 4 + 1].get<double>(), t[row * 4 + 2].get<double>(),
                t[row * 4 + 3].get<double>());
  if (j["layer_kept"].get<bool>()) {
    std::printf("aerial layer kept: %llu points in %llu tiles, layer version %lld\n",
                static_cast<unsigned long long>(j["layer_points"].get<std::uint64_t>()),
                static_cast<unsigned long long>(j["layer_tiles"].get<std::uint64_t>()),
                static_cast<long long>(j["layer_version"].get<std::int64_t>()));
  }
}

// On a terminal a line that updates in place; otherwise one plain line when
// the cloud is sent.
std::function<void(std::size_t, std::size_t)> progress_printer() {
  const bool terminal = ::isatty(STDERR_FILENO) == 1;
  return [terminal](std::size_t sent, std::size_t total) {
    if (terminal) {
      std::fprintf(stderr, "\rsending the UAV cloud: %zu of %zu points (%.0f%%)", sent, total,
                   100.0 * static_cast<double>(sent) / static_cast<double>(total));
      if (sent == total) std::fprintf(stderr, "; aligning on the server\n");
    } else if (sent == total) {
      std::fprintf(stderr, "sent the UAV cloud (%zu points); aligning on the server\n", total);
    }
  };
}

}  // namespace

int run_align_aerial_remote(const Args& args) {
  ArgParser parser("align-aerial",
                   "--server ADDR --map NAME FILE [--keep-layer] [--key KEY] [--json]");
  add_server_options(parser);
  parser.option("map", "the map whose tiles the UAV cloud is aligned against")
      .flag("keep-layer",
            "keep the aligned cloud as the map's aerial layer, replacing its cloud (needs an"
            " ingest key)")
      .integer("chunk-points", "points per message", "100000", 1000, 10'000'000)
      .positionals(1, 1, "FILE");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage()
              << "\nStreams the UAV cloud FILE (its own frame and units, z up) to the server,"
                 " which aligns it against the map's stored tiles: the similarity T_map_uav.\n";
    return 0;
  }
  const std::string map = parser.require("map");
  const client::ClientOptions options = client_options(parser);
  const std::string& path = parser.positional()[0];
  const PointCloud uav = io::read_cloud(path).cloud;  // InputError names the file
  if (uav.empty()) throw InputError(path, "the cloud has no points to align");
  client::AerialToMapOptions aerial;
  aerial.keep_layer = parser.has("keep-layer");
  aerial.chunk_points = static_cast<std::size_t>(parser.get_int("chunk-points", 100000));
  aerial.on_progress = progress_printer();
  client::Client client(options);
  pb::AlignAerialToMapResponse reply;
  try {
    reply = client.align_aerial_to_map(map, uav, aerial);
  } catch (const client::ClientError& e) {
    std::cerr << "error: " << options.address << ": aligning " << path << " to map '" << map
              << "': " << e.what() << "\n";
    return 1;
  }
  const Json j = reply_json(reply, map);
  if (parser.has("json")) {
    print_json(j);
  } else {
    print_human(j);
  }
  if (!reply.converged()) {
    std::fprintf(stderr, "align-aerial: not converged: %s\n", reply.reason().c_str());
    return 1;
  }
  return 0;
}

}  // namespace waymark::cli
