#include "handlers/session_handlers.hpp"

#include <chrono>
#include <cmath>
#include <numbers>

#include "common/error.hpp"
#include "mapping/aerial_map.hpp"
#include "rpc_error.hpp"
#include "scan_rate.hpp"
#include "segment/segment.hpp"

namespace waymark::server {

namespace {

// The session's segmentation profile, checked before anything is stored.
std::optional<segment::SegmentProfile> checked_segment_profile(const std::string& name) {
  if (name.empty()) return std::nullopt;
  auto profile = segment::profile_by_name(name);
  if (!profile) {
    throw RpcError(grpc::StatusCode::INVALID_ARGUMENT,
                   "start.segment '" + name + "' is unknown: use " + segment::profile_list() +
                       " or leave it empty");
  }
  return profile;
}

// The server drained while a call waited for its map's work: the scans are
// durable, the work goes on at the next start.
RpcError shutting_down() {
  return RpcError(grpc::StatusCode::UNAVAILABLE,
                  "the server is shutting down; the session's acknowledged scans are durable and"
                  " its map work (loop search, tiling) resumes when the server starts again");
}

}  // namespace

OpenedSession open_session(ServiceContext& context, const Principal& who,
                           const pb::SessionStart& start) {
  check_name(start.session(), "start.session");
  const std::string profile = checked_profile(start.profile());
  std::optional<segment::SegmentProfile> segment_profile = checked_segment_profile(start.segment());
  std::optional<geo::Geodetic> origin;
  if (start.has_origin()) origin = from_proto(start.origin(), "start.origin");
  std::optional<ImuStream> imu;
  if (start.has_imu()) imu = ImuStream{from_proto(start.imu(), "start.imu"), std::nullopt};
  map::MapInfo found;
  bool resumed = false;
  {
    auto store = context.stores().lease();
    found = resolve_map(*store, who, start.map());
    if (origin) {
      if (!found.origin) {
        store->set_geodetic_origin(found.id, *origin);
      } else if (std::abs(found.origin->lat_deg - origin->lat_deg) > 1e-9 ||
                 std::abs(found.origin->lon_deg - origin->lon_deg) > 1e-9 ||
                 std::abs(found.origin->h_m - origin->h_m) > 1e-4) {
        throw RpcError(grpc::StatusCode::FAILED_PRECONDITION,
                       "map '" + found.name +
                           "' already has another geodetic origin; leave start.origin unset");
      }
    }
    for (const map::SessionInfo& s : store->list_sessions(found.id)) {
      if (s.name == start.session()) {
        resumed = true;
        if (s.sensor != profile) {
          throw RpcError(grpc::StatusCode::FAILED_PRECONDITION,
                         "session '" + s.name + "' was recorded with profile " + s.sensor +
                             ", not " + profile + "; resume it with its profile");
        }
      }
    }
  }
  SessionRegistry::Claim claim = context.sessions().claim(found.id, start.session());
  mapping::SessionOptions options;
  options.profile = profile;
  options.segment = std::move(segment_profile);
  if (imu) options.imu = imu->calib;
  std::unique_ptr<mapping::Session> session;
  try {
    session = context.builder().open_session(found.id, start.session(), options);
  } catch (const InputError& e) {
    // A busy store is no precondition of the session: `guarded` says UNAVAILABLE.
    if (std::string(e.what()).find("database is locked") != std::string::npos) throw;
    throw RpcError(grpc::StatusCode::FAILED_PRECONDITION, e.what());
  }
  const std::int64_t last_durable = session->next_sequence() - 1;
  return OpenedSession{found,   std::move(claim), std::move(session),
                       resumed, last_durable,     std::move(imu)};
}

ScanItem scan_item(const pb::Scan& scan, const Limits& limits, bool need_sequence,
                   std::uint64_t index, std::vector<map::GnssFix>& pending_gnss, ImuStream* imu) {
  const std::string field = "scan " + std::to_string(index);
  ScanItem item;
  if (scan.has_sequence()) {
    if (scan.sequence() < 0) throw InvalidRequest(field + ": sequence must be >= 0");
    item.extras.sequence = scan.sequence();
  } else if (need_sequence) {
    throw InvalidRequest(field +
                         ": an upload needs a sequence number on every scan (from 0,"
                         " consecutive), so that a re-sent scan is not processed twice");
  }
  if (!std::isfinite(scan.timestamp_s()))
    throw InvalidRequest(field + ": timestamp_s is not finite");
  item.cloud = decode_points(scan.cloud(), limits, field + ".cloud");
  item.cloud.timestamp = scan.timestamp_s();
  if (scan.imu_size() > 0 && imu == nullptr) {
    throw InvalidRequest(field +
                         ".imu: the session was opened without start.imu (the IMU's"
                         " calibration), so its samples cannot be used");
  }
  if (imu != nullptr) {
    if (scan.has_prior()) {
      throw InvalidRequest(field +
                           ".prior: the session's IMU predicts every scan's pose (start.imu);"
                           " send a prior or the IMU, not both");
    }
    item.extras.imu =
        decode_imu_samples(scan.imu(), *imu, scan.timestamp_s(), limits, field + ".imu");
  }
  if (scan.has_prior()) {
    odometry::PosePrior prior;
    prior.pose = Eigen::Isometry3d(from_proto(scan.prior(), field + ".prior", true));
    const double sm = scan.prior_sigma_m(), sd = scan.prior_sigma_deg();
    if (!std::isfinite(sm) || !std::isfinite(sd) || sm < 0.0 || sd < 0.0 ||
        ((sm > 0.0) != (sd > 0.0))) {
      throw InvalidRequest(field +
                           ": prior_sigma_m and prior_sigma_deg must both be positive (the"
                           " prior is fused) or both 0 (it is only the initial value)");
    }
    prior.translation_sigma_m = sm;
    prior.rotation_sigma_rad = sd * std::numbers::pi / 180.0;
    prior.hold_weak_directions = sm > 0.0;  // an outside source: weak directions keep it
    item.extras.prior = prior;
  }
  item.extras.gnss = std::move(pending_gnss);
  pending_gnss.clear();
  for (int i = 0; i < scan.gnss_size(); ++i) {
    item.extras.gnss.push_back(from_proto(scan.gnss(i), field + ".gnss " + std::to_string(i)));
  }
  if (imu != nullptr && !item.extras.imu.empty()) imu->last_time = item.extras.imu.back().t;
  return item;
}

void ack_of(const mapping::ScanResult& result, pb::ScanAck* ack) {
  ack->set_sequence(result.sequence);
  ack->set_durable(result.durable);
  ack->set_duplicate(result.duplicate);
  to_proto(result.pose_map, ack->mutable_pose());
  ack->set_keyframe(result.keyframe.has_value());
  if (result.keyframe) ack->set_keyframe_id(*result.keyframe);
  ack->set_degenerate(result.frame.has(odometry::kDegenerate));
  ack->set_failed(!result.duplicate && result.frame.failed());
  ack->set_error(result.frame.error);
  ack->set_odometry_ms(result.frame.ms.total_ms);
  for (const std::string& flag : odometry::imu_flag_names(result.imu_flags))
    ack->add_imu_flags(flag);
  ack->set_imu_problem(result.imu_problem);
  ack->set_imu_samples(static_cast<std::uint32_t>(result.imu_samples));
}

namespace {

// A stream's scan, or (its content refused) an item that only carries why:
// one bad scan is acknowledged with the reason and the stream goes on.
ScanItem checked_scan_item(const pb::Scan& scan, const Limits& limits, std::uint64_t index,
                           std::vector<map::GnssFix>& pending_gnss, ImuStream* imu) {
  try {
    return scan_item(scan, limits, false, index, pending_gnss, imu);
  } catch (const InvalidRequest& e) {
    ScanItem refused;
    if (scan.has_sequence()) refused.extras.sequence = scan.sequence();
    refused.refusal = std::string(e.limit() ? "RESOURCE_EXHAUSTED: " : "INVALID_ARGUMENT: ") +
                      e.what() + "; the scan was not stored, the session goes on";
    return refused;
  }
}

// A scan over the session's rate: refused unread (its points are not even decoded).
ScanItem rate_refused_item(const pb::Scan& scan, const ScanRateLimit& limit, std::uint64_t index) {
  ScanItem refused;
  if (scan.has_sequence()) refused.extras.sequence = scan.sequence();
  refused.refusal = rate_refusal(limit, index);
  return refused;
}

// Queues the item. A push that waited for room (the session worker behind)
// is time the server held the client back: its bucket is credited for it.
bool push_crediting_hold(SessionPipeline& pipeline, ScanItem item, ScanRateLimiter& limiter) {
  constexpr double kWaited = 1e-3;  // a push that only took the lock is no hold
  const double from = steady_seconds();
  const bool pushed = pipeline.push(std::move(item));
  const double to = steady_seconds();
  if (to - from >= kWaited) limiter.held_back(from, to);
  return pushed;
}

// Waits until the bucket has a token and takes it; false when the server
// starts draining first.
bool wait_for_token(ServiceContext& context, ScanRateLimiter& limiter) {
  for (;;) {
    const double now = steady_seconds();
    const double wait = limiter.wait_s(now);
    if (wait <= 0.0 && limiter.admit(now)) return true;
    const auto ms = std::chrono::milliseconds(static_cast<long>(wait * 1000.0) + 1);
    if (context.wait_draining(ms)) return false;
  }
}

void describe_rate(const Limits& limits, pb::SessionInfo* out) {
  out->set_max_scans_per_second(limits.max_scans_per_second);
  out->set_scan_burst(limits.max_scans_per_second > 0.0 ? limits.scan_burst : 0.0);
}

void refused_ack(const ScanItem& item, pb::ScanAck* ack) {
  ack->set_sequence(item.extras.sequence.value_or(-1));
  ack->set_refused(true);
  ack->set_failed(true);
  ack->set_error(*item.refusal);
}

}  // namespace

void OpenSessionHandler::handle(const Principal& who, const pb::OpenSessionRequest& request,
                                pb::SessionInfo* reply) {
  OpenedSession opened = open_session(context_, who, request.start());
  describe_session(opened.map, *opened.session, opened.last_durable, opened.resumed, reply);
  describe_rate(context_.limits(), reply);
}

void CloseSessionHandler::handle(const Principal& who, const pb::CloseSessionRequest& request,
                                 pb::SessionInfo* reply) {
  map::MapInfo found;
  std::string profile;
  {
    auto store = context_.stores().lease();
    found = resolve_map(*store, who, request.map());
    for (const map::SessionInfo& s : store->list_sessions(found.id)) {
      if (s.name == request.session()) profile = s.sensor;
    }
  }
  if (profile.empty()) {
    throw RpcError(grpc::StatusCode::NOT_FOUND,
                   "map '" + found.name + "' has no session named '" + request.session() + "'");
  }
  pb::SessionStart start;
  start.set_map(request.map());
  start.set_session(request.session());
  start.set_profile(profile);
  OpenedSession opened = open_session(context_, who, start);
  // Waits for the map-level work it caused, unless the server drains.
  if (!opened.session->close_unless([&] { return context_.draining(); })) throw shutting_down();
  describe_session(opened.map, *opened.session, opened.last_durable, true, reply);
}

void ListSessionsHandler::handle(const Principal& who, const pb::ListSessionsRequest& request,
                                 pb::ListSessionsResponse* reply) {
  auto store = context_.stores().lease();
  const map::MapInfo found = resolve_map(*store, who, request.map());
  for (const map::SessionInfo& s : store->list_sessions(found.id)) {
    pb::SessionInfo* out = reply->add_sessions();
    out->set_map(found.name);
    out->set_session(s.name);
    out->set_session_id(s.id);
    out->set_profile(s.sensor);
    const std::vector<map::ScanPose> scans = store->list_scans(s.id);
    const std::int64_t last = scans.empty() ? -1 : scans.back().sequence;
    out->set_last_durable_sequence(last);
    out->set_next_sequence(last + 1);
    map::KeyframeFilter filter;
    filter.session = s.id;
    out->set_keyframes(store->list_keyframes(found.id, filter).size());
    out->set_resumed(true);
  }
  // The aerial layer's session (its own kind, kept in the layer's own map).
  if (const auto layer = mapping::find_aerial_layer(*store, found)) {
    for (const map::SessionInfo& s : store->list_sessions(layer->id)) {
      pb::SessionInfo* out = reply->add_sessions();
      out->set_map(found.name);
      out->set_session(s.name);
      out->set_session_id(s.id);
      out->set_profile(s.sensor);
      out->set_last_durable_sequence(-1);
      out->set_next_sequence(0);
      map::KeyframeFilter filter;
      filter.session = s.id;
      out->set_keyframes(store->list_keyframes(layer->id, filter).size());
    }
  }
}

void StreamScansHandler::handle(const Principal& who, Stream& stream,
                                const std::function<bool()>& cancelled) {
  pb::StreamScansRequest request;
  if (!stream.Read(&request)) return;  // the client left before starting
  if (!request.has_start()) {
    throw InvalidRequest("the first message of StreamScans must be `start` (a SessionStart)");
  }
  OpenedSession opened = open_session(context_, who, request.start());
  pb::StreamScansResponse started;
  describe_session(opened.map, *opened.session, opened.last_durable, opened.resumed,
                   started.mutable_started());
  describe_rate(context_.limits(), started.mutable_started());
  ScanRateBook::Lease rate =
      context_.scan_rates().take(opened.map.id, opened.session->info().name, steady_seconds());
  if (!stream.Write(started)) return;

  bool client_gone = false;
  // A failed scan still gets its ack, carrying the error: the client waits
  // for it, and the call then ends with the failure.
  const auto answer_failed_scan = [&](const std::string& error, const ScanItem& item) {
    pb::StreamScansResponse reply;
    pb::ScanAck* ack = reply.mutable_ack();
    ack->set_sequence(item.extras.sequence.value_or(opened.session->next_sequence()));
    ack->set_durable(false);
    ack->set_error(error + " (the session stops here: resume it after its last durable sequence)");
    if (!stream.Write(reply)) client_gone = true;
  };
  SessionPipeline pipeline(
      *opened.session, context_.limits().session_queue,
      [&](const mapping::ScanResult& result, const ScanItem& item) {
        pb::StreamScansResponse reply;
        if (item.refusal) {
          refused_ack(item, reply.mutable_ack());
        } else {
          ack_of(result, reply.mutable_ack());
        }
        if (!stream.Write(reply)) {
          client_gone = true;
          throw RpcError(grpc::StatusCode::CANCELLED, "the client went away");
        }
        if (!item.refusal && result.keyframe && !result.duplicate) {
          pb::StreamScansResponse event;
          pb::KeyframeEvent* k = event.mutable_keyframe();
          k->set_keyframe_id(*result.keyframe);
          k->set_session(opened.session->info().name);
          k->set_session_id(opened.session->info().id);
          k->set_sequence(result.sequence);
          k->set_timestamp_s(result.frame.timestamp);
          to_proto(result.pose_map, k->mutable_pose());
          if (!stream.Write(event)) client_gone = true;
        }
      },
      answer_failed_scan);
  std::vector<map::GnssFix> pending_gnss;
  std::uint64_t index = 0;
  bool drained = false;
  while (!context_.draining()) {
    pb::StreamScansRequest next;
    if (!stream.Read(&next)) break;
    if (next.has_gnss()) {
      pending_gnss.push_back(from_proto(next.gnss(), "gnss after scan " + std::to_string(index)));
      continue;
    }
    if (next.has_start()) throw InvalidRequest("`start` may only be the first message");
    if (!next.has_scan()) throw InvalidRequest("a message without a body");
    // Over the session's rate the scan is refused like a bad one: in order, the stream goes on.
    const std::uint64_t this_scan = index++;
    ScanItem item = rate.limiter().admit(steady_seconds())
                        ? checked_scan_item(next.scan(), context_.limits(), this_scan, pending_gnss,
                                            opened.imu ? &*opened.imu : nullptr)
                        : rate_refused_item(next.scan(), rate.limiter().limit(), this_scan);
    if (!push_crediting_hold(pipeline, std::move(item), rate.limiter())) {
      break;  // the worker failed: finish() says why
    }
  }
  drained = context_.draining();
  pipeline.finish();
  if (client_gone) return;
  if (drained) {
    throw RpcError(grpc::StatusCode::UNAVAILABLE,
                   "the server is shutting down; every acknowledged durable scan is kept: resume"
                   " the session after its last durable sequence");
  }
  // The stream's scans are mapped and tiled when it ends; a client that hung
  // up is not waiting for that, and a drain has its own bound.
  if (!opened.session->close_unless([&] { return context_.draining() || cancelled(); })) {
    if (context_.draining()) throw shutting_down();
  }
}

void UploadScansHandler::handle(const Principal& who, Stream& stream,
                                pb::UploadScansResponse* reply) {
  pb::UploadScansRequest request;
  if (!stream.Read(&request) || !request.has_start()) {
    throw InvalidRequest("the first message of UploadScans must be `start` (a SessionStart)");
  }
  OpenedSession opened = open_session(context_, who, request.start());
  ScanRateBook::Lease rate =
      context_.scan_rates().take(opened.map.id, opened.session->info().name, steady_seconds());
  std::int64_t last_durable = opened.last_durable;
  std::uint64_t processed = 0, duplicates = 0, not_durable = 0;
  SessionPipeline pipeline(*opened.session, context_.limits().session_queue,
                           [&](const mapping::ScanResult& result, const ScanItem&) {
                             if (result.duplicate) {
                               ++duplicates;
                               return;
                             }
                             ++processed;
                             if (result.durable) {
                               last_durable = std::max(last_durable, result.sequence);
                             } else {
                               ++not_durable;
                             }
                           });
  std::vector<map::GnssFix> no_gnss;
  std::uint64_t received = 0;
  bool drained = false;
  while (!context_.draining()) {
    pb::UploadScansRequest next;
    if (!stream.Read(&next)) break;
    if (next.has_start()) throw InvalidRequest("`start` may only be the first message");
    if (!next.has_scan()) throw InvalidRequest("a message without a body");
    ScanItem item = scan_item(next.scan(), context_.limits(), true, received++, no_gnss,
                              opened.imu ? &*opened.imu : nullptr);
    // An upload is a batch, not a sensor: held to the session's rate, never refused for it.
    if (!wait_for_token(context_, rate.limiter())) break;  // draining
    if (!push_crediting_hold(pipeline, std::move(item), rate.limiter())) break;
  }
  drained = context_.draining();
  pipeline.finish();
  if (drained) {
    throw RpcError(grpc::StatusCode::UNAVAILABLE,
                   "the server is shutting down after scan " + std::to_string(last_durable) +
                       " (the last durable one); upload again from " +
                       std::to_string(last_durable + 1));
  }
  if (!opened.session->close_unless([&] { return context_.draining(); })) throw shutting_down();
  describe_session(opened.map, *opened.session, last_durable, opened.resumed,
                   reply->mutable_session());
  reply->set_received(received);
  reply->set_processed(processed);
  reply->set_duplicates(duplicates);
  reply->set_not_durable(not_durable);
}

}  // namespace waymark::server
