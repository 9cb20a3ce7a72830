#include "mapping/session.hpp"

#include <cmath>
#include <utility>

#include "common/error.hpp"
#include "common/fault.hpp"
#include "geo/geo_frame.hpp"
#include "mapping/events.hpp"
#include "mapping/map_work.hpp"
#include "odometry/voxel_hash.hpp"

namespace waymark::mapping {

namespace {

// The keyframe's copy of the scan: the first point of every voxel, every
// field kept (tiles take intensity, labels and colour from it).
PointCloud keyframe_cloud(const PointCloud& scan, double voxel_m) {
  if (!(voxel_m > 0.0)) return scan;
  std::vector<std::uint32_t> all(scan.size());
  for (std::size_t i = 0; i < all.size(); ++i) all[i] = static_cast<std::uint32_t>(i);
  odometry::VoxelIndexTable table;
  const std::vector<std::uint32_t> kept =
      odometry::voxel_downsample(scan.xyz, all, static_cast<float>(voxel_m), table);
  PointCloud out = scan.empty_like();
  out.reserve(kept.size());
  for (const std::uint32_t i : kept) out.push_back_from(scan, i);
  return out;
}

// Whether the session's scan `sequence` is stored, read in a transaction of
// its own: its begin reconnects a cut connection and its commit meets the
// session fence.
bool scan_stored(map::MapStore& store, map::SessionId session, std::int64_t sequence) {
  map::Transaction transaction(store);
  const std::vector<map::ScanPose> scans = store.list_scans(session);
  transaction.commit();
  return !scans.empty() && scans.back().sequence >= sequence;
}

odometry::OdometryConfig session_config(const SessionOptions& options) {
  if (options.odometry) return *options.odometry;
  const auto config = odometry::config_for_profile(options.profile);
  if (!config) {
    throw InputError(
        "session", "unknown odometry profile '" + options.profile + "' (spinning or solid-state)");
  }
  return *config;
}

}  // namespace

Session::Session(std::unique_ptr<map::MapStore> store, const map::SessionInfo& info,
                 const SessionOptions& options, MapWorker& worker, const EventBus& events,
                 const SharedOwnership* shared)
    : store_(std::move(store)),
      info_(info),
      options_(options),
      worker_(worker),
      events_(events),
      odometry_(options.imu ? nullptr
                            : std::make_unique<odometry::Odometry>(session_config(options))),
      inertial_(options.imu ? std::make_unique<odometry::LidarInertialOdometry>(
                                  session_config(options), *options.imu)
                            : nullptr) {
  if (options_.segment) segmenter_ = std::make_unique<segment::Segmenter>(*options_.segment);
  step_noise_ = OdometryStepNoise(options_.odometry_noise);
  take_writer(shared);
  resume();
}

// On a store other processes share, a client may have left another replica
// that still holds this session (paused, or slow to see the client go): this
// connection becomes the session's writer first, so the other's commits of
// it fail from now on (map::SessionMoved) and what resume() reads next is
// final.
void Session::take_writer(const SharedOwnership* shared) {
  map::MapOwnership* ownership = store_->ownership();
  if (ownership == nullptr) return;  // one process: the server's registry is enough
  ownership->own_session(info_.id, shared ? shared->replica : std::string("local"),
                         shared ? shared->timeout_seconds : 0.0);
}

Session::~Session() = default;

void Session::resume() {
  const std::vector<map::ScanPose> scans = store_->list_scans(info_.id);
  if (scans.empty()) return;
  map::KeyframeFilter mine;
  mine.session = info_.id;
  const std::vector<map::KeyframeMeta> keyframes = store_->list_keyframes(info_.map, mine);
  if (keyframes.empty()) {
    throw InputError(store_->location(),
                     "session " + std::to_string(info_.id) + " holds scans but no keyframe");
  }
  keyframes_ = keyframes.size();
  next_sequence_ = scans.back().sequence + 1;
  resumed_from_ = next_sequence_;

  // Odometry starts again on the newest keyframe's cloud, whose frame becomes
  // the odometry's world.
  map::Keyframe last = store_->get_keyframe(keyframes.back().id);
  last_keyframe_ = last.id;
  last_keyframe_odometry_ = Eigen::Isometry3d::Identity();
  step_noise_.restart(last_keyframe_odometry_);
  map_T_odometry_ = last.pose;
  PointCloud seed = std::move(last.cloud);
  seed.timestamp = last.timestamp;
  ScanResult ignored;
  register_scan(seed, ScanExtras{}, std::nullopt, ignored);

  // The next two scans start from the motion of the last two durable ones,
  // until the odometry has measured a velocity of its own.
  const auto map_pose = [&](const map::ScanPose& s) {
    for (const map::KeyframeMeta& k : keyframes)
      if (k.id == s.keyframe) return k.pose * s.keyframe_T_scan;
    throw InputError(store_->location(), "scan " + std::to_string(s.sequence) +
                                             " refers to a keyframe of another session");
  };
  const Eigen::Isometry3d newest = map_pose(scans.back());
  resume_pose_ = map_T_odometry_.inverse() * newest;
  resume_step_ = scans.size() > 1 ? map_pose(scans[scans.size() - 2]).inverse() * newest
                                  : Eigen::Isometry3d::Identity();
  resume_scans_left_ = 2;
}

ScanResult Session::add_scan(const PointCloud& scan, const ScanExtras& extras) {
  ScanResult result;
  if (extras.sequence) {
    if (*extras.sequence < next_sequence_) {
      result.sequence = *extras.sequence;
      result.duplicate = true;
      return result;
    }
    if (*extras.sequence > next_sequence_) {
      throw InputError("session " + std::to_string(info_.id),
                       "scan " + std::to_string(*extras.sequence) + " arrives before scan " +
                           std::to_string(next_sequence_) + " (sequence numbers are consecutive)");
    }
  }
  result.sequence = next_sequence_;
  check_fixes(extras.gnss, result.sequence);
  check_imu(extras, result.sequence);
  pending_gnss_.insert(pending_gnss_.end(), extras.gnss.begin(), extras.gnss.end());

  odometry::FrameResult frame;
  if (extras.prior) {
    odometry::PosePrior prior = *extras.prior;
    prior.pose = map_T_odometry_.inverse() * prior.pose;
    frame = register_scan(scan, extras, prior, result);
  } else if (resume_scans_left_ > 0) {
    frame = register_scan(scan, extras, odometry::PosePrior{resume_pose_ * resume_step_}, result);
    resume_pose_ = frame.pose;
    --resume_scans_left_;
  } else {
    frame = register_scan(scan, extras, std::nullopt, result);
  }
  follow_moved_keyframe();
  result.pose_map = map_T_odometry_ * frame.pose;
  commit(scan, frame, result);
  ++next_sequence_;
  result.frame = std::move(frame);
  return result;
}

// The LiDAR odometry, or with an IMU the LiDAR-inertial one (`prior` then
// serves only frames the IMU does not: a resumed session's first scans).
odometry::FrameResult Session::register_scan(const PointCloud& scan, const ScanExtras& extras,
                                             const std::optional<odometry::PosePrior>& prior,
                                             ScanResult& result) {
  if (!inertial_) {
    return prior ? odometry_->register_scan(scan, *prior) : odometry_->register_scan(scan);
  }
  inertial_->add_samples(extras.imu);
  odometry::LioFrameResult r = inertial_->register_scan(scan, prior);
  result.imu_flags = r.imu_flags;
  result.imu_problem = std::move(r.imu_problem);
  result.imu_samples = r.imu_samples;
  r.frame.ms.cpu_ms += r.imu_cpu_ms;
  return std::move(r.frame);
}

// Samples only where the session has an IMU; and not with an outside prior,
// which would be a second prediction of the same pose.
void Session::check_imu(const ScanExtras& extras, std::int64_t sequence) const {
  const std::string what =
      "session " + std::to_string(info_.id) + ", scan " + std::to_string(sequence);
  if (!inertial_ && !extras.imu.empty()) {
    throw InputError(what, "carries IMU samples, but the session was opened without an IMU");
  }
  if (inertial_ && extras.prior) {
    throw InputError(what,
                     "has a prior, but the session's IMU predicts each scan's pose: send one"
                     " or the other");
  }
}

// Checked before anything of the scan is used, so a refused scan leaves the
// session as it was (the sender may send it again with the fixes mended).
void Session::check_fixes(const std::vector<map::GnssFix>& fixes, std::int64_t sequence) {
  std::optional<double> last = last_fix_time_;
  for (std::size_t i = 0; i < fixes.size(); ++i) {
    const map::GnssFix& fix = fixes[i];
    const std::string what = "session " + std::to_string(info_.id) + ", scan " +
                             std::to_string(sequence) + ", gnss fix " + std::to_string(i);
    if (!std::isfinite(fix.time)) throw InputError(what, "time is not finite");
    geo::check_geodetic(fix.position, what);
    if (!fix.sigma_enu_m.allFinite() || fix.sigma_enu_m.minCoeff() <= 0.0)
      throw InputError(what, "sigma must be finite positive metres");
    if (last && fix.time < *last) {
      throw InputError(what, "time " + std::to_string(fix.time) +
                                 " s goes back before the previous fix's " + std::to_string(*last) +
                                 " s");
    }
    last = fix.time;
  }
  last_fix_time_ = last;
}

void Session::follow_moved_keyframe() {
  // When map-level work moved the newest keyframe (a loop closure), the
  // odometry's world moves with it, so what comes next joins it seamlessly.
  if (!last_keyframe_) return;
  if (const auto moved = worker_.moved_pose(*last_keyframe_))
    map_T_odometry_ = *moved * last_keyframe_odometry_.inverse();
}

void Session::commit(const PointCloud& scan, const odometry::FrameResult& frame,
                     ScanResult& result) {
  const bool usable = !frame.failed() && !scan.empty();
  const bool becomes_keyframe = usable && (frame.keyframe || !last_keyframe_);
  if (!becomes_keyframe && !last_keyframe_) return;  // nothing to hang the scan on yet
  // A failed frame's pose is a prediction: it counts as unobserved.
  if (last_keyframe_) step_noise_.add_scan(frame.pose, usable ? frame.information[0] : 0.0);

  // The keyframe's cloud (segmentation, voxel thinning) is made before the
  // write transaction: the store's writers take turns, and CPU work inside a
  // turn would hold up every other session's commit.
  std::optional<map::Keyframe> keyframe;
  if (becomes_keyframe) keyframe = make_keyframe(scan, frame, result);
  // On a shared store the transaction runs once more when it failed without
  // the session moving: a writer stopped inside it past the store's timeout
  // had its connection cut, and the store reconnects. Nothing of the scan
  // changed this session's state before the commit, so the retry is the
  // same transaction; a failure that is not the connection's fails again.
  const auto commit_once = [&] {
    map::Transaction transaction(*store_);
    if (!becomes_keyframe) {
      const Eigen::Isometry3d keyframe_T_scan = last_keyframe_odometry_.inverse() * frame.pose;
      store_->put_scans(info_.id,
                        {{result.sequence, frame.timestamp, *last_keyframe_, keyframe_T_scan}});
      WAYMARK_FAULT_POINT("scan.before_commit");
      transaction.commit();
      WAYMARK_FAULT_POINT("scan.after_commit");
      result.durable = true;
      return;
    }
    const map::KeyframeId id = store_->add_keyframe(*keyframe);
    std::optional<map::Edge> edge;
    if (last_keyframe_) {
      edge.emplace();
      edge->from = *last_keyframe_;
      edge->to = id;
      edge->from_T_to = last_keyframe_odometry_.inverse() * frame.pose;
      edge->information = step_noise_.information();
      edge->id = store_->add_edge(*edge);
    }
    store_->put_scans(info_.id,
                      {{result.sequence, frame.timestamp, id, Eigen::Isometry3d::Identity()}});
    WAYMARK_FAULT_POINT("scan.before_commit");
    const KeyframeCommitted event{info_.map,       info_.id,        id,  result.sequence,
                                  frame.timestamp, result.pose_map, edge};
    // Other replicas sharing the store hear of it when it commits (the map's
    // owner may be one of them; their watchers too).
    if (map::MapOwnership* shared = store_->ownership()) {
      for (const std::string& payload : encode_remote_event(event)) shared->notify(payload);
    }
    transaction.commit();
    WAYMARK_FAULT_POINT("scan.after_commit");

    pending_gnss_.clear();
    last_keyframe_ = id;
    last_keyframe_odometry_ = frame.pose;
    step_noise_.restart(frame.pose);
    ++keyframes_;
    result.durable = true;
    result.keyframe = id;
    events_.publish(event);
    worker_.keyframe_committed(event);
  };
  if (store_->ownership() == nullptr) {
    commit_once();
    return;
  }
  try {
    commit_once();
  } catch (const map::OwnershipLost&) {
    throw;
  } catch (const InputError&) {
    // Unless the first try's commit went through before its answer was lost.
    if (scan_stored(*store_, info_.id, result.sequence)) throw;
    commit_once();
  }
}

map::Keyframe Session::make_keyframe(const PointCloud& scan, const odometry::FrameResult& frame,
                                     const ScanResult& result) {
  map::Keyframe keyframe;
  keyframe.session = info_.id;
  keyframe.sequence = result.sequence;
  keyframe.timestamp = frame.timestamp;
  keyframe.pose = result.pose_map;
  if (segmenter_) {
    PointCloud labelled = scan;
    segment::apply_las_labels(segmenter_->segment(scan), labelled);
    keyframe.cloud = keyframe_cloud(labelled, options_.keyframe_voxel_m);
  } else {
    keyframe.cloud = keyframe_cloud(scan, options_.keyframe_voxel_m);
  }
  keyframe.gnss = pending_gnss_;
  return keyframe;
}

void Session::close() {
  worker_.flush();
}

bool Session::close_unless(const std::function<bool()>& give_up) {
  return worker_.flush_unless(give_up);
}

}  // namespace waymark::mapping
