#pragma once
// Register, AlignAerial, QueryPlace: calls on core that take clouds rather
// than a map (QueryPlace: re-localisation against the map's place database).
#include "auth.hpp"
#include "service_context.hpp"

namespace waymark::server {

// A CloudFile's bytes as a cloud; InvalidRequest naming `field` otherwise.
PointCloud decode_cloud_file(const pb::CloudFile& file, const Limits& limits,
                             const std::string& field);

class RegisterHandler {
 public:
  static constexpr map::KeyRole kRole = map::KeyRole::kRead;
  explicit RegisterHandler(ServiceContext& context) : context_(context) {}
  void handle(const Principal& who, const pb::RegisterRequest& request,
              pb::RegisterResponse* reply);

 private:
  ServiceContext& context_;
};

class AlignAerialHandler {
 public:
  static constexpr map::KeyRole kRole = map::KeyRole::kRead;
  explicit AlignAerialHandler(ServiceContext& context) : context_(context) {}
  void handle(const Principal& who, const pb::AlignAerialRequest& request,
              pb::AlignAerialResponse* reply);

 private:
  ServiceContext& context_;
};

class QueryPlaceHandler {
 public:
  static constexpr map::KeyRole kRole = map::KeyRole::kRead;
  explicit QueryPlaceHandler(ServiceContext& context) : context_(context) {}
  void handle(const Principal& who, const pb::QueryPlaceRequest& request,
              pb::QueryPlaceResponse* reply);

 private:
  ServiceContext& context_;
};

}  // namespace waymark::server
