#pragma once
// OpenSession, CloseSession, ListSessions, StreamScans, UploadScans: one
// handler class per RPC. Opening a session goes through core/mapping's
// MapBuilder::open_session (created, or resumed after its last durable scan).
#include <grpcpp/support/sync_stream.h>

#include <functional>
#include <memory>
#include <optional>

#include "auth.hpp"
#include "service_context.hpp"
#include "session_pipeline.hpp"

namespace waymark::server {

// A session held by one call: the registry claim keeps other calls off it.
struct OpenedSession {
  map::MapInfo map;
  SessionRegistry::Claim claim;
  std::unique_ptr<mapping::Session> session;
  bool resumed = false;
  std::int64_t last_durable = -1;
  // Opened with SessionStart.imu: the call's IMU stream (its scans' samples).
  std::optional<ImuStream> imu;
};

// Checks the start message (names, profile, origin), claims the session and
// opens it. RpcError: NOT_FOUND (map), FAILED_PRECONDITION (session busy,
// profile or origin differs from the stored one), RESOURCE_EXHAUSTED.
OpenedSession open_session(ServiceContext& context, const Principal& who,
                           const pb::SessionStart& start);

// A scan message as core values. `index` counts the call's scans (errors
// name it); `pending_gnss` (fixes sent between scans) goes with this scan;
// `imu` (null: the session has no IMU) checks its samples and, the scan
// taken, moves on past them.
ScanItem scan_item(const pb::Scan& scan, const Limits& limits, bool need_sequence,
                   std::uint64_t index, std::vector<map::GnssFix>& pending_gnss,
                   ImuStream* imu = nullptr);

void ack_of(const mapping::ScanResult& result, pb::ScanAck* ack);

class OpenSessionHandler {
 public:
  static constexpr map::KeyRole kRole = map::KeyRole::kIngest;
  explicit OpenSessionHandler(ServiceContext& context) : context_(context) {}
  void handle(const Principal& who, const pb::OpenSessionRequest& request, pb::SessionInfo* reply);

 private:
  ServiceContext& context_;
};

class CloseSessionHandler {
 public:
  static constexpr map::KeyRole kRole = map::KeyRole::kIngest;
  explicit CloseSessionHandler(ServiceContext& context) : context_(context) {}
  void handle(const Principal& who, const pb::CloseSessionRequest& request, pb::SessionInfo* reply);

 private:
  ServiceContext& context_;
};

class ListSessionsHandler {
 public:
  static constexpr map::KeyRole kRole = map::KeyRole::kRead;
  explicit ListSessionsHandler(ServiceContext& context) : context_(context) {}
  void handle(const Principal& who, const pb::ListSessionsRequest& request,
              pb::ListSessionsResponse* reply);

 private:
  ServiceContext& context_;
};

class StreamScansHandler {
 public:
  static constexpr map::KeyRole kRole = map::KeyRole::kIngest;
  using Stream = grpc::ServerReaderWriterInterface<pb::StreamScansResponse, pb::StreamScansRequest>;
  explicit StreamScansHandler(ServiceContext& context) : context_(context) {}
  // `cancelled`: the client hung up (the call's context says so).
  void handle(const Principal& who, Stream& stream, const std::function<bool()>& cancelled);

 private:
  ServiceContext& context_;
};

class UploadScansHandler {
 public:
  static constexpr map::KeyRole kRole = map::KeyRole::kIngest;
  using Stream = grpc::ServerReaderInterface<pb::UploadScansRequest>;
  explicit UploadScansHandler(ServiceContext& context) : context_(context) {}
  void handle(const Principal& who, Stream& stream, pb::UploadScansResponse* reply);

 private:
  ServiceContext& context_;
};

}  // namespace waymark::server
