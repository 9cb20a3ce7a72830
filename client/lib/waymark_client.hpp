#pragma once
// libwaymark_client: waymarkd over gRPC with the shape of the in-process
// facade (core/mapping): open a map, open a session, add scans, export,
// watch. A caller that has a MapBuilder today can move to a server by
// swapping the object, not the loop.
//
//   waymark::client::Client client({.address = "127.0.0.1:50051", .key = key});
//   client.open_map("site");
//   auto session = client.open_session("site", "robot-7", {.profile = "spinning"});
//   for (const PointCloud& scan : scans) {
//     const RemoteScanResult r = session->add_scan(scan);  // waits for its ack
//     if (r.durable) ...
//   }
//   session->close();
//
// Failures throw ClientError with the server's status code and message.
#include <grpcpp/grpcpp.h>

#include <Eigen/Geometry>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "cloud/imu_file.hpp"
#include "cloud/point_cloud.hpp"
#include "map/map_types.hpp"
#include "waymark/v1/waymark.grpc.pb.h"

namespace waymark::client {

namespace pb = ::waymark::v1;

class ClientError : public std::runtime_error {
 public:
  explicit ClientError(const grpc::Status& status);
  grpc::StatusCode code() const { return code_; }

 private:
  grpc::StatusCode code_;
};

struct ClientOptions {
  std::string address;  // host:port
  std::string key;      // API key (sent as authorization: Bearer)
  // TLS: the server's CA (PEM file); with a client certificate and key for
  // mutual TLS. Empty: plaintext.
  std::string tls_ca, tls_cert, tls_key;
  double timeout_s = 60.0;  // unary calls
};

struct RemoteSessionOptions {
  std::string profile = "spinning";
  std::string device;
  std::optional<geo::Geodetic> origin;
  std::string segment;  // a segmentation profile for the keyframes ("road"...), or none
  // The sensor's IMU: its scans then carry samples (RemoteScanExtras::imu).
  std::optional<io::ImuCalib> imu;
};

struct RemoteScanExtras {
  std::optional<Eigen::Isometry3d> prior;  // T_map_sensor
  double prior_sigma_m = 0.0, prior_sigma_deg = 0.0;
  std::vector<map::GnssFix> gnss;
  std::optional<std::int64_t> sequence;
  std::vector<io::ImuSample>
      imu;  // since the previous scan (IMU clock), with RemoteSessionOptions::imu
};

// A scan's acknowledgement (mapping::ScanResult's fields that cross the wire).
struct RemoteScanResult {
  std::int64_t sequence = 0;
  bool durable = false;
  bool duplicate = false;
  bool keyframe = false;
  bool failed = false;
  bool refused = false;      // the server refused the scan's content (error says why); not stored
  double odometry_ms = 0.0;  // the server's odometry time for this scan
  Eigen::Isometry3d pose_map = Eigen::Isometry3d::Identity();
  std::string error;
  // With an IMU: what the odometry did with it ("imu_used", ...; docs/imu.md).
  std::vector<std::string> imu_flags;
  std::string imu_problem;
  bool imu_used() const;
};

// The scan message for a cloud (packed xyz, intensity, ring, time).
pb::Scan scan_message(const PointCloud& cloud, const RemoteScanExtras& extras);
RemoteScanResult result_of(const pb::ScanAck& ack);

// One StreamScans call: scans in, acks out, in order.
class RemoteSession {
 public:
  ~RemoteSession();
  RemoteSession(const RemoteSession&) = delete;
  RemoteSession& operator=(const RemoteSession&) = delete;

  const pb::SessionInfo& info() const { return info_; }
  std::int64_t next_sequence() const { return info_.next_sequence(); }

  // Sends a scan and waits for its acknowledgement.
  RemoteScanResult add_scan(const PointCloud& scan, const RemoteScanExtras& extras = {});

  // Pipelined use (one thread sends, another receives): send() queues a scan
  // on the stream (blocking under flow control); next_ack() waits for the
  // next acknowledgement, nullopt when the stream ended.
  void send(const PointCloud& scan, const RemoteScanExtras& extras = {});
  void send(const pb::Scan& scan);
  void send_gnss(const map::GnssFix& fix);
  std::optional<RemoteScanResult> next_ack();
  // Ends the call from any thread (a stalled server): a waiting send() or
  // next_ack() returns, the call's status is CANCELLED.
  void cancel();

  // Half-closes, reads the remaining acks (passed to `on_ack`) and returns
  // the call's status as an exception when it failed.
  void close(const std::function<void(const RemoteScanResult&)>& on_ack = {});

 private:
  friend class Client;
  RemoteSession() = default;

  std::unique_ptr<grpc::ClientContext> context_;
  std::unique_ptr<grpc::ClientReaderWriter<pb::StreamScansRequest, pb::StreamScansResponse>>
      stream_;
  pb::SessionInfo info_;
  bool writes_done_ = false;
  bool finished_ = false;
};

struct UploadOutcome {
  pb::UploadScansResponse reply;
  std::int64_t resumed_from = 0;  // first sequence sent
  std::uint64_t sent = 0;
};

struct AerialToMapOptions {
  // Keep the aligned cloud as the map's aerial layer, replacing its cloud
  // (needs an ingest key).
  bool keep_layer = false;
  std::size_t chunk_points = 100'000;  // points per message (about 2.2 MB with rgb and intensity)
  // Called after each chunk is sent: points sent so far, of all.
  std::function<void(std::size_t sent, std::size_t total)> on_progress;
};

class Client {
 public:
  explicit Client(const ClientOptions& options);

  // The map of that name, created when there is none.
  pb::MapInfo open_map(const std::string& name);
  std::optional<pb::MapInfo> find_map(const std::string& name);
  std::vector<pb::MapInfo> list_maps();
  void delete_map(const std::string& name);

  // Creates or resumes a session without streaming.
  pb::SessionInfo session_info(const std::string& map, const std::string& session,
                               const RemoteSessionOptions& options = {});
  // Starts a StreamScans call for the session (created or resumed).
  std::unique_ptr<RemoteSession> open_session(const std::string& map, const std::string& session,
                                              const RemoteSessionOptions& options = {});

  // Uploads scans [first, count) of a source where `scan(i)` gives scan i;
  // `first` is where the server says the session resumes (next_sequence)
  // unless `from` is given.
  UploadOutcome upload(const std::string& map, const std::string& session,
                       const RemoteSessionOptions& options, std::size_t count,
                       const std::function<PointCloud(std::size_t)>& scan,
                       std::optional<std::int64_t> from = std::nullopt);

  // Streams an export; `on_chunk` gets every message (path on a file's first
  // chunk). Returns the final message (points, bytes, tiles).
  pb::ExportChunk export_map(const std::string& map, const std::string& format,
                             const std::string& frame,
                             const std::function<void(const pb::ExportChunk&)>& on_chunk);

  pb::ListTilesResponse list_tiles(const std::string& map, std::int64_t since_version = 0);
  pb::Tile get_tile(const std::string& map, const pb::TileKey& key);

  // Calls `on_event` for each event until it returns false or the stream
  // ends (after `timeout_s` when positive: DEADLINE_EXCEEDED).
  void watch(const std::string& map, bool keyframes,
             const std::function<bool(const pb::MapEvent&)>& on_event, double timeout_s = 0.0);

  pb::RegisterResponse register_clouds(const pb::RegisterRequest& request);

  // Streams a UAV cloud (its own frame and units, z up) to AlignAerialToMap
  // in numbered chunks and returns the similarity T_map_uav the server found
  // against the map's own tiles (and the layer it kept, when asked).
  pb::AlignAerialToMapResponse align_aerial_to_map(const std::string& map, const PointCloud& uav,
                                                   const AerialToMapOptions& options = {});

  pb::MapService::Stub& stub() { return *stub_; }
  // A context with the key's metadata (and the unary timeout when asked).
  std::unique_ptr<grpc::ClientContext> context(bool with_timeout = true) const;

 private:
  ClientOptions options_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<pb::MapService::Stub> stub_;
};

}  // namespace waymark::client
