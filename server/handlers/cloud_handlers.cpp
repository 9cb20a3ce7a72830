#include <map>

#include "handlers/cloud_handlers.hpp"

#include <cmath>

#include "aerial/align_aerial.hpp"
#include "cloud/io.hpp"
#include "common/error.hpp"
#include "registration/register.hpp"
#include "rpc_error.hpp"

namespace waymark::server {

PointCloud decode_cloud_file(const pb::CloudFile& file, const Limits& limits,
                             const std::string& field) {
  if (file.data().empty()) throw InvalidRequest(field + ".data is empty: send the file's bytes");
  const io::Format format =
      file.format() == "bin" ? io::Format::kKittiBin : io::format_from_name(file.format());
  if (format == io::Format::kUnknown || format == io::Format::kLaz) {
    throw InvalidRequest(field + ".format '" + file.format() +
                         "' is unknown: use pcd, ply, las, bin (KITTI) or nclt");
  }
  PointCloud cloud;
  try {
    cloud = io::decode_cloud(file.data(), format, field).cloud;
  } catch (const InputError& e) {
    throw InvalidRequest(e.what());
  }
  if (cloud.empty()) throw InvalidRequest(field + " holds no points");
  if (cloud.size() > limits.max_points_per_scan) {
    throw InvalidRequest(field + " holds " + std::to_string(cloud.size()) +
                             " points, the server takes at most " +
                             std::to_string(limits.max_points_per_scan),
                         true);
  }
  return cloud;
}

void RegisterHandler::handle(const Principal&, const pb::RegisterRequest& request,
                             pb::RegisterResponse* reply) {
  registration::RegisterOptions options;
  const std::string method = request.method().empty() ? "auto" : request.method();
  const auto chosen = registration::method_from_name(method);
  if (!chosen) {
    throw InvalidRequest("method '" + method +
                         "' is unknown: use auto, link3d, bev, fpfh, icp or"
                         " gicp");
  }
  options.method = *chosen;
  if (request.has_initial()) options.initial = from_proto(request.initial(), "initial", true);
  if (!std::isfinite(request.voxel_m()) || request.voxel_m() < 0.0) {
    throw InvalidRequest("voxel_m must be positive metres (0: from the clouds)");
  }
  options.voxel_m = request.voxel_m();
  if (request.min_fitness() != 0.0) {
    if (!(request.min_fitness() > 0.0 && request.min_fitness() <= 1.0)) {
      throw InvalidRequest("min_fitness must lie in (0, 1] (0: the default)");
    }
    options.min_fitness = request.min_fitness();
    options.min_fitness_two_way = request.min_fitness();
  }
  const PointCloud source = decode_cloud_file(request.source(), context_.limits(), "source");
  const PointCloud target = decode_cloud_file(request.target(), context_.limits(), "target");
  const registration::RegisterResult r = registration::register_clouds(source, target, options);
  to_proto(r.transform, reply->mutable_transform());
  reply->set_fitness(r.fitness);
  reply->set_rmse_m(r.rmse_m);
  reply->set_inliers(r.inliers);
  reply->set_converged(r.converged);
  reply->set_reason(r.reason);
  reply->set_method(r.method);
  reply->set_ms(r.ms);
}

void AlignAerialHandler::handle(const Principal&, const pb::AlignAerialRequest& request,
                                pb::AlignAerialResponse* reply) {
  const PointCloud uav = decode_cloud_file(request.uav(), context_.limits(), "uav");
  const PointCloud lidar = decode_cloud_file(request.lidar(), context_.limits(), "lidar");
  const aerial::AerialResult r = aerial::align_aerial(uav, lidar);
  to_proto(r.transform, reply->mutable_transform());
  reply->set_scale(r.scale);
  reply->set_matches(r.matches);
  reply->set_converged(r.converged);
  reply->set_reason(r.reason);
  reply->set_ms(r.ms);
}

void QueryPlaceHandler::handle(const Principal& who, const pb::QueryPlaceRequest& request,
                               pb::QueryPlaceResponse* reply) {
  map::MapInfo info;
  {
    auto store = context_.stores().lease();
    info = resolve_map(*store, who, request.map());
  }
  const PointCloud scan = decode_points(request.cloud(), context_.limits(), "cloud");
  if (scan.empty()) throw RpcError(grpc::StatusCode::INVALID_ARGUMENT, "cloud: no points");
  const int top = request.max_results() > 0 ? static_cast<int>(request.max_results()) : 5;
  std::map<map::SessionId, std::string> names;
  for (const map::SessionInfo& s : context_.builder().list_sessions(info.id)) names[s.id] = s.name;
  for (const mapping::PlaceMatch& m : context_.builder().query_place(info.id, scan, top)) {
    pb::PlaceMatch* out = reply->add_matches();
    out->set_session(names[m.session]);
    out->set_keyframe_id(m.keyframe);
    out->set_score(m.score);
    out->set_fitness(m.fitness);
    to_proto(m.T_map_scan, out->mutable_transform());
  }
}

}  // namespace waymark::server
