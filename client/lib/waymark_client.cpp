#include "waymark_client.hpp"

#include <algorithm>
#include <chrono>
#include <cstring>
#include <fstream>
#include <sstream>

namespace waymark::client {

namespace {

std::string status_text(const grpc::Status& status) {
  static const char* kNames[] = {"OK",
                                 "CANCELLED",
                                 "UNKNOWN",
                                 "INVALID_ARGUMENT",
                                 "DEADLINE_EXCEEDED",
                                 "NOT_FOUND",
                                 "ALREADY_EXISTS",
                                 "PERMISSION_DENIED",
                                 "RESOURCE_EXHAUSTED",
                                 "FAILED_PRECONDITION",
                                 "ABORTED",
                                 "OUT_OF_RANGE",
                                 "UNIMPLEMENTED",
                                 "INTERNAL",
                                 "UNAVAILABLE",
                                 "DATA_LOSS",
                                 "UNAUTHENTICATED"};
  const int code = static_cast<int>(status.error_code());
  const std::string name = code >= 0 && code < 17 ? kNames[code] : std::to_string(code);
  return name + ": " + status.error_message();
}

void check(const grpc::Status& status) {
  if (!status.ok()) throw ClientError(status);
}

std::string read_pem(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

void put_transform(const Eigen::Matrix4d& m, pb::Transform* out) {
  for (int k = 0; k < 16; ++k) out->add_m(m(k / 4, k % 4));
}

}  // namespace

ClientError::ClientError(const grpc::Status& status)
    : std::runtime_error(status_text(status)), code_(status.error_code()) {}

pb::Scan scan_message(const PointCloud& cloud, const RemoteScanExtras& extras) {
  pb::Scan scan;
  if (extras.sequence) scan.set_sequence(*extras.sequence);
  scan.set_timestamp_s(cloud.timestamp);
  pb::PointCloud* points = scan.mutable_cloud();
  const std::size_t n = cloud.size();
  points->set_point_count(static_cast<std::uint32_t>(n));
  std::string xyz(n * 12, '\0');
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3d p = cloud.origin + cloud.xyz[i].cast<double>();
    const float v[3] = {static_cast<float>(p.x()), static_cast<float>(p.y()),
                        static_cast<float>(p.z())};
    std::memcpy(xyz.data() + i * 12, v, 12);
  }
  points->set_xyz(std::move(xyz));
  if (cloud.has_intensity()) {
    points->set_intensity(
        std::string(reinterpret_cast<const char*>(cloud.intensity.data()), n * sizeof(float)));
  }
  if (cloud.has_ring()) {
    points->set_ring(
        std::string(reinterpret_cast<const char*>(cloud.ring.data()), n * sizeof(std::uint16_t)));
  }
  if (cloud.has_time()) {
    std::string t(n * 4, '\0');
    for (std::size_t i = 0; i < n; ++i) {
      const float v = static_cast<float>(cloud.time[i]);
      std::memcpy(t.data() + i * 4, &v, 4);
    }
    points->set_time_s(std::move(t));
  }
  if (extras.prior) {
    put_transform(extras.prior->matrix(), scan.mutable_prior());
    scan.set_prior_sigma_m(extras.prior_sigma_m);
    scan.set_prior_sigma_deg(extras.prior_sigma_deg);
  }
  for (const map::GnssFix& fix : extras.gnss) {
    pb::GnssFix* g = scan.add_gnss();
    g->set_timestamp_s(fix.time);
    g->mutable_position()->set_latitude_deg(fix.position.lat_deg);
    g->mutable_position()->set_longitude_deg(fix.position.lon_deg);
    g->mutable_position()->set_height_m(fix.position.h_m);
    g->set_sigma_east_m(fix.sigma_enu_m.x());
    g->set_sigma_north_m(fix.sigma_enu_m.y());
    g->set_sigma_up_m(fix.sigma_enu_m.z());
  }
  for (const io::ImuSample& sample : extras.imu) {
    pb::ImuSample* s = scan.add_imu();
    s->set_timestamp_s(sample.t);
    s->mutable_accel_mps2()->set_x(sample.accel.x());
    s->mutable_accel_mps2()->set_y(sample.accel.y());
    s->mutable_accel_mps2()->set_z(sample.accel.z());
    s->mutable_gyro_radps()->set_x(sample.gyro.x());
    s->mutable_gyro_radps()->set_y(sample.gyro.y());
    s->mutable_gyro_radps()->set_z(sample.gyro.z());
  }
  return scan;
}

bool RemoteScanResult::imu_used() const {
  return std::find(imu_flags.begin(), imu_flags.end(), "imu_used") != imu_flags.end();
}

RemoteScanResult result_of(const pb::ScanAck& ack) {
  RemoteScanResult r;
  r.sequence = ack.sequence();
  r.durable = ack.durable();
  r.duplicate = ack.duplicate();
  r.keyframe = ack.keyframe();
  r.failed = ack.failed();
  r.refused = ack.refused();
  r.odometry_ms = ack.odometry_ms();
  r.error = ack.error();
  r.imu_flags.assign(ack.imu_flags().begin(), ack.imu_flags().end());
  r.imu_problem = ack.imu_problem();
  if (ack.pose().m_size() == 16) {
    Eigen::Matrix4d m;
    for (int k = 0; k < 16; ++k) m(k / 4, k % 4) = ack.pose().m(k);
    r.pose_map = Eigen::Isometry3d(m);
  }
  return r;
}

// ---- RemoteSession ----------------------------------------------------------

RemoteSession::~RemoteSession() {
  if (!finished_ && context_) {
    context_->TryCancel();
    grpc::Status ignored = stream_->Finish();
    (void)ignored;
  }
}

void RemoteSession::send(const pb::Scan& scan) {
  pb::StreamScansRequest request;
  *request.mutable_scan() = scan;
  if (!stream_->Write(request)) {
    // The server ended the call; its status says why.
    finished_ = true;
    check(stream_->Finish());
    throw ClientError(grpc::Status(grpc::StatusCode::UNAVAILABLE, "the stream closed"));
  }
}

void RemoteSession::send(const PointCloud& scan, const RemoteScanExtras& extras) {
  send(scan_message(scan, extras));
}

void RemoteSession::send_gnss(const map::GnssFix& fix) {
  pb::StreamScansRequest request;
  RemoteScanExtras extras;
  extras.gnss.push_back(fix);
  *request.mutable_gnss() = scan_message(PointCloud{}, extras).gnss(0);
  if (!stream_->Write(request)) {
    finished_ = true;
    check(stream_->Finish());
  }
}

std::optional<RemoteScanResult> RemoteSession::next_ack() {
  pb::StreamScansResponse response;
  while (stream_->Read(&response)) {
    if (response.has_ack()) return result_of(response.ack());
  }
  return std::nullopt;
}

void RemoteSession::cancel() {
  if (context_) context_->TryCancel();
}

RemoteScanResult RemoteSession::add_scan(const PointCloud& scan, const RemoteScanExtras& extras) {
  send(scan, extras);
  std::optional<RemoteScanResult> ack = next_ack();
  if (!ack) {
    finished_ = true;
    check(stream_->Finish());
    throw ClientError(
        grpc::Status(grpc::StatusCode::UNAVAILABLE, "the stream ended without an ack"));
  }
  return *ack;
}

void RemoteSession::close(const std::function<void(const RemoteScanResult&)>& on_ack) {
  if (finished_) return;
  if (!writes_done_) {
    stream_->WritesDone();
    writes_done_ = true;
  }
  while (std::optional<RemoteScanResult> ack = next_ack()) {
    if (on_ack) on_ack(*ack);
  }
  finished_ = true;
  check(stream_->Finish());
}

// ---- Client ----------------------------------------------------------------

Client::Client(const ClientOptions& options) : options_(options) {
  std::shared_ptr<grpc::ChannelCredentials> credentials;
  if (options.tls_ca.empty() && options.tls_cert.empty()) {
    credentials = grpc::InsecureChannelCredentials();
  } else {
    grpc::SslCredentialsOptions ssl;
    if (!options.tls_ca.empty()) ssl.pem_root_certs = read_pem(options.tls_ca);
    if (!options.tls_cert.empty()) {
      ssl.pem_cert_chain = read_pem(options.tls_cert);
      ssl.pem_private_key = read_pem(options.tls_key);
    }
    credentials = grpc::SslCredentials(ssl);
  }
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(256 << 20);
  args.SetMaxSendMessageSize(256 << 20);
  channel_ = grpc::CreateCustomChannel(options.address, credentials, args);
  stub_ = pb::MapService::NewStub(channel_);
}

std::unique_ptr<grpc::ClientContext> Client::context(bool with_timeout) const {
  auto context = std::make_unique<grpc::ClientContext>();
  if (!options_.key.empty()) context->AddMetadata("authorization", "Bearer " + options_.key);
  if (with_timeout) {
    context->set_deadline(std::chrono::system_clock::now() +
                          std::chrono::milliseconds(static_cast<long>(options_.timeout_s * 1000)));
  }
  return context;
}

pb::MapInfo Client::open_map(const std::string& name) {
  pb::CreateMapRequest request;
  request.set_name(name);
  pb::MapInfo reply;
  const grpc::Status status = stub_->CreateMap(context().get(), request, &reply);
  if (status.error_code() == grpc::StatusCode::ALREADY_EXISTS) {
    if (auto found = find_map(name)) return *found;
  }
  check(status);
  return reply;
}

std::optional<pb::MapInfo> Client::find_map(const std::string& name) {
  pb::GetMapRequest request;
  request.set_name(name);
  pb::MapInfo reply;
  const grpc::Status status = stub_->GetMap(context().get(), request, &reply);
  if (status.error_code() == grpc::StatusCode::NOT_FOUND) return std::nullopt;
  check(status);
  return reply;
}

std::vector<pb::MapInfo> Client::list_maps() {
  pb::ListMapsResponse reply;
  check(stub_->ListMaps(context().get(), pb::ListMapsRequest(), &reply));
  return {reply.maps().begin(), reply.maps().end()};
}

void Client::delete_map(const std::string& name) {
  pb::DeleteMapRequest request;
  request.set_name(name);
  pb::DeleteMapResponse reply;
  check(stub_->DeleteMap(context().get(), request, &reply));
}

namespace {

pb::SessionStart start_of(const std::string& map, const std::string& session,
                          const RemoteSessionOptions& options) {
  pb::SessionStart start;
  start.set_map(map);
  start.set_session(session);
  start.set_profile(options.profile);
  start.set_device(options.device);
  start.set_segment(options.segment);
  if (options.origin) {
    start.mutable_origin()->set_latitude_deg(options.origin->lat_deg);
    start.mutable_origin()->set_longitude_deg(options.origin->lon_deg);
    start.mutable_origin()->set_height_m(options.origin->h_m);
  }
  if (options.imu) {
    const io::ImuCalib& c = *options.imu;
    pb::ImuCalibration* imu = start.mutable_imu();
    put_transform(c.lidar_from_imu.matrix(), imu->mutable_lidar_from_imu());
    imu->set_time_offset_s(c.time_offset_s);
    imu->set_rate_hz(c.rate_hz);
    imu->set_accel_noise_density(c.accel_noise_density);
    imu->set_gyro_noise_density(c.gyro_noise_density);
    imu->set_accel_random_walk(c.accel_random_walk);
    imu->set_gyro_random_walk(c.gyro_random_walk);
    imu->set_accel_range_mps2(c.accel_range_mps2);
    imu->set_gyro_range_radps(c.gyro_range_radps);
  }
  return start;
}

}  // namespace

pb::SessionInfo Client::session_info(const std::string& map, const std::string& session,
                                     const RemoteSessionOptions& options) {
  pb::OpenSessionRequest request;
  *request.mutable_start() = start_of(map, session, options);
  pb::SessionInfo reply;
  check(stub_->OpenSession(context().get(), request, &reply));
  return reply;
}

std::unique_ptr<RemoteSession> Client::open_session(const std::string& map,
                                                    const std::string& session,
                                                    const RemoteSessionOptions& options) {
  std::unique_ptr<RemoteSession> remote(new RemoteSession());
  remote->context_ = context(false);
  remote->stream_ = stub_->StreamScans(remote->context_.get());
  pb::StreamScansRequest request;
  *request.mutable_start() = start_of(map, session, options);
  pb::StreamScansResponse response;
  if (!remote->stream_->Write(request) || !remote->stream_->Read(&response) ||
      !response.has_started()) {
    remote->finished_ = true;
    check(remote->stream_->Finish());
    throw ClientError(
        grpc::Status(grpc::StatusCode::UNKNOWN, "the server did not start the session"));
  }
  remote->info_ = response.started();
  return remote;
}

UploadOutcome Client::upload(const std::string& map, const std::string& session,
                             const RemoteSessionOptions& options, std::size_t count,
                             const std::function<PointCloud(std::size_t)>& scan,
                             std::optional<std::int64_t> from) {
  UploadOutcome outcome;
  outcome.resumed_from = from ? *from : session_info(map, session, options).next_sequence();
  auto call = context(false);
  pb::UploadScansResponse reply;
  auto writer = stub_->UploadScans(call.get(), &reply);
  pb::UploadScansRequest request;
  *request.mutable_start() = start_of(map, session, options);
  bool open = writer->Write(request);
  for (std::size_t i = static_cast<std::size_t>(outcome.resumed_from); open && i < count; ++i) {
    RemoteScanExtras extras;
    extras.sequence = static_cast<std::int64_t>(i);
    pb::UploadScansRequest message;
    *message.mutable_scan() = scan_message(scan(i), extras);
    open = writer->Write(message);
    if (open) ++outcome.sent;
  }
  if (open) writer->WritesDone();
  check(writer->Finish());
  outcome.reply = reply;
  return outcome;
}

pb::ExportChunk Client::export_map(const std::string& map, const std::string& format,
                                   const std::string& frame,
                                   const std::function<void(const pb::ExportChunk&)>& on_chunk) {
  pb::ExportMapRequest request;
  request.set_map(map);
  request.set_format(format);
  request.set_frame(frame);
  request.set_all_levels(true);
  auto call = context(false);
  auto reader = stub_->ExportMap(call.get(), request);
  pb::ExportChunk chunk, last;
  while (reader->Read(&chunk)) {
    if (chunk.done()) {
      last = chunk;
      continue;
    }
    on_chunk(chunk);
  }
  check(reader->Finish());
  if (!last.done()) {
    throw ClientError(
        grpc::Status(grpc::StatusCode::DATA_LOSS, "the export ended without its totals"));
  }
  return last;
}

pb::ListTilesResponse Client::list_tiles(const std::string& map, std::int64_t since_version) {
  pb::ListTilesRequest request;
  request.set_map(map);
  request.set_since_version(since_version);
  pb::ListTilesResponse reply;
  check(stub_->ListTiles(context().get(), request, &reply));
  return reply;
}

pb::Tile Client::get_tile(const std::string& map, const pb::TileKey& key) {
  pb::GetTileRequest request;
  request.set_map(map);
  *request.mutable_key() = key;
  pb::Tile reply;
  check(stub_->GetTile(context().get(), request, &reply));
  return reply;
}

void Client::watch(const std::string& map, bool keyframes,
                   const std::function<bool(const pb::MapEvent&)>& on_event, double timeout_s) {
  pb::WatchMapRequest request;
  request.set_map(map);
  request.set_keyframes(keyframes);
  auto call = context(false);
  if (timeout_s > 0.0) {
    call->set_deadline(std::chrono::system_clock::now() +
                       std::chrono::milliseconds(static_cast<long>(timeout_s * 1000.0)));
  }
  auto reader = stub_->WatchMap(call.get(), request);
  pb::MapEvent event;
  while (reader->Read(&event)) {
    if (!on_event(event)) {
      call->TryCancel();
      while (reader->Read(&event)) {
      }
      reader->Finish();
      return;
    }
  }
  check(reader->Finish());
}

namespace {

// Points [begin, end) of the cloud as one AlignAerialToMap message: xyz as
// the cloud holds them (float32 relative to its origin, which the first
// message sends as the offset), rgb and intensity when it has them.
pb::AlignAerialToMapRequest aerial_chunk(const PointCloud& uav, std::size_t begin,
                                         std::size_t end) {
  pb::AlignAerialToMapRequest chunk;
  const std::size_t n = end - begin;
  chunk.set_point_count(static_cast<std::uint32_t>(n));
  std::string xyz(n * 12, '\0');
  for (std::size_t i = 0; i < n; ++i)
    std::memcpy(xyz.data() + i * 12, uav.xyz[begin + i].data(), 12);
  chunk.set_xyz(std::move(xyz));
  if (uav.has_rgb()) {
    std::string rgb(n * 6, '\0');
    for (std::size_t i = 0; i < n; ++i)
      std::memcpy(rgb.data() + i * 6, uav.rgb[begin + i].data(), 6);
    chunk.set_rgb(std::move(rgb));
  }
  if (uav.has_intensity()) {
    chunk.set_intensity(std::string(reinterpret_cast<const char*>(uav.intensity.data() + begin),
                                    n * sizeof(float)));
  }
  return chunk;
}

}  // namespace

pb::AlignAerialToMapResponse Client::align_aerial_to_map(const std::string& map,
                                                         const PointCloud& uav,
                                                         const AerialToMapOptions& options) {
  const std::size_t per_chunk = std::max<std::size_t>(1, options.chunk_points);
  auto call = context(false);
  pb::AlignAerialToMapResponse reply;
  auto writer = stub_->AlignAerialToMap(call.get(), &reply);
  std::size_t begin = 0;
  std::uint32_t index = 0;
  bool open = true;
  do {
    const std::size_t end = std::min(uav.size(), begin + per_chunk);
    pb::AlignAerialToMapRequest chunk = aerial_chunk(uav, begin, end);
    if (index == 0) {
      chunk.set_map(map);
      chunk.set_keep_layer(options.keep_layer);
      chunk.set_offset_x(uav.origin.x());
      chunk.set_offset_y(uav.origin.y());
      chunk.set_offset_z(uav.origin.z());
    }
    chunk.set_chunk_index(index++);
    chunk.set_last(end == uav.size());
    open = writer->Write(chunk);  // false: the server answered early (its status says why)
    begin = end;
    if (open && options.on_progress) options.on_progress(begin, uav.size());
  } while (open && begin < uav.size());
  if (open) writer->WritesDone();
  check(writer->Finish());
  return reply;
}

pb::RegisterResponse Client::register_clouds(const pb::RegisterRequest& request) {
  pb::RegisterResponse reply;
  check(stub_->Register(context().get(), request, &reply));
  return reply;
}

}  // namespace waymark::client
