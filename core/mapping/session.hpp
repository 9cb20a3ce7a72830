#pragma once
// One recording (a robot run, a hand-held walk) being mapped: scans in, one
// pose per scan out, keyframes committed to the store as they are chosen.
//
//   ScanResult r = session.add_scan(scan);      // optionally with a prior, GNSS fixes
//   if (r.durable) acknowledge(r.sequence);      // it survives a crash from here on
//
// Every scan gets the next sequence number of its session. A scan is durable
// once add_scan returns with durable = true: its pose (relative to its
// keyframe) and, for a keyframe, the keyframe cloud and the odometry edge to
// the previous keyframe are committed in one transaction. A session reopened
// after a crash resumes after its last durable scan (next_sequence()), with
// odometry restarted on the last keyframe's cloud at its stored pose.
//
// A Session is used by one thread at a time; sessions of the same map may
// run on different threads (each has its own store connection).
#include <Eigen/Geometry>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "cloud/imu_file.hpp"
#include "cloud/point_cloud.hpp"
#include "map/map_store.hpp"
#include "mapping/odometry_edge.hpp"
#include "odometry/imu_odometry.hpp"
#include "odometry/odometry.hpp"
#include "segment/segment.hpp"

namespace waymark::mapping {

class MapWorker;
class EventBus;
struct SharedOwnership;

struct SessionOptions {
  // Odometry profile ("spinning", "solid-state"); also stored as the
  // session's sensor.
  std::string profile = "spinning";
  // Replaces the profile's configuration when set (benches, tuning).
  std::optional<odometry::OdometryConfig> odometry;
  // Keyframe clouds keep one point per voxel of this size (m; 0: all): they
  // are the map's source of truth, at a density centimetre tiles can use.
  double keyframe_voxel_m = 0.05;
  // When set, every keyframe's scan is segmented (core/segment) after
  // odometry and its cloud carries the labels as LAS classification codes:
  // tiles and exports take them from there.
  std::optional<segment::SegmentProfile> segment;
  // When set, the sensor's IMU: scans carry its samples (ScanExtras::imu)
  // and the odometry is LiDAR-inertial (odometry/imu_odometry.hpp), as
  // `waymark odometry --imu` runs it.
  std::optional<io::ImuCalib> imu;
  // How far the odometry wanders between keyframes: the odometry edges'
  // information (mapping/odometry_edge.hpp), in the units of loop edges.
  OdometryNoise odometry_noise;
};

struct ScanExtras {
  // The scan's pose in the map frame from another source (GNSS/INS, wheel
  // odometry), as the initial value or, with sigmas, fused into ICP.
  std::optional<odometry::PosePrior> prior;
  // Fixes received since the previous scan; stored with the next keyframe.
  // A scan whose fixes are not finite, out of range (geo::check_geodetic), claim a sigma that is
  // not positive or go back in time is refused (InputError naming the fix) and nothing is kept.
  std::vector<map::GnssFix> gnss;
  // The sequence number the sender gives the scan (a resumed upload). A
  // number already held is not processed again (duplicate = true); one
  // beyond next_sequence() is refused (InputError): scans are consecutive.
  std::optional<std::int64_t> sequence;
  // The IMU's samples since the previous scan (IMU clock, as sent), in a
  // session with SessionOptions::imu. Data problems (gaps, saturation) are
  // flagged per frame; a scan with samples in a session without an IMU, or
  // with both samples' prediction and `prior`, is refused (InputError).
  std::vector<io::ImuSample> imu;
};

struct ScanResult {
  std::int64_t sequence = 0;
  bool duplicate = false;  // already held from an earlier run; nothing was done
  // Committed to the store. False for a scan before the session's first
  // keyframe (an unusable scan has nothing to hang on) and for duplicates.
  bool durable = false;
  odometry::FrameResult frame;                                 // flags, timings, errors
  Eigen::Isometry3d pose_map = Eigen::Isometry3d::Identity();  // T_map_scan
  std::optional<map::KeyframeId> keyframe;                     // when the scan became one
  // With an IMU: odometry::ImuFlag bits, why the samples were not used (bad
  // data; empty otherwise) and how many the scan took.
  std::uint32_t imu_flags = 0;
  std::string imu_problem;
  std::size_t imu_samples = 0;
};

class Session {
 public:
  ~Session();
  Session(const Session&) = delete;
  Session& operator=(const Session&) = delete;

  const map::SessionInfo& info() const { return info_; }
  // The next sequence number add_scan gives (the count of scans held).
  std::int64_t next_sequence() const { return next_sequence_; }
  // Where this run started: 0 for a new session, else the first scan after
  // the last durable one.
  std::int64_t resumed_from() const { return resumed_from_; }
  std::size_t keyframes() const { return keyframes_; }

  ScanResult add_scan(const PointCloud& scan, const ScanExtras& extras = {});
  // Waits for the map-level work the session caused (re-tiling included).
  void close();
  // As close(), but stops waiting (the work goes on) once `give_up` says so,
  // checked every 200 ms: a server that drains, a client that went away.
  // False when it gave up.
  bool close_unless(const std::function<bool()>& give_up);

 private:
  friend class MapBuilder;
  // `shared`: the replica's name and timeout when several processes share
  // the store (the session's connection then takes the session's writer
  // token before reading where it stands: MapOwnership::own_session).
  Session(std::unique_ptr<map::MapStore> store, const map::SessionInfo& info,
          const SessionOptions& options, MapWorker& worker, const EventBus& events,
          const SharedOwnership* shared = nullptr);

  void take_writer(const SharedOwnership* shared);
  void resume();
  void check_fixes(const std::vector<map::GnssFix>& fixes, std::int64_t sequence);
  void check_imu(const ScanExtras& extras, std::int64_t sequence) const;
  odometry::FrameResult register_scan(const PointCloud& scan, const ScanExtras& extras,
                                      const std::optional<odometry::PosePrior>& prior,
                                      ScanResult& result);
  void follow_moved_keyframe();
  void commit(const PointCloud& scan, const odometry::FrameResult& frame, ScanResult& result);
  map::Keyframe make_keyframe(const PointCloud& scan, const odometry::FrameResult& frame,
                              const ScanResult& result);

  std::unique_ptr<map::MapStore> store_;
  map::SessionInfo info_;
  SessionOptions options_;
  MapWorker& worker_;
  const EventBus& events_;
  std::unique_ptr<odometry::Odometry> odometry_;               // without an IMU
  std::unique_ptr<odometry::LidarInertialOdometry> inertial_;  // with SessionOptions::imu
  std::unique_ptr<segment::Segmenter> segmenter_;              // with SessionOptions::segment

  // The odometry's world in the map frame: identity for a new session; the
  // last keyframe's pose for a resumed one (odometry restarts on its cloud).
  Eigen::Isometry3d map_T_odometry_ = Eigen::Isometry3d::Identity();
  std::optional<map::KeyframeId> last_keyframe_;
  // The newest keyframe in the odometry's world: scans and edges are stored
  // relative to it, so they follow it when the optimiser moves it.
  Eigen::Isometry3d last_keyframe_odometry_ = Eigen::Isometry3d::Identity();
  // The odometry's noise since the newest keyframe: the next edge's weight.
  OdometryStepNoise step_noise_;
  // A resumed session's first scans start from the motion of the last
  // durable ones (odometry's world frame).
  Eigen::Isometry3d resume_pose_ = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d resume_step_ = Eigen::Isometry3d::Identity();
  int resume_scans_left_ = 0;
  std::vector<map::GnssFix> pending_gnss_;
  std::optional<double> last_fix_time_;  // of this run's fixes (time never goes back)
  std::int64_t next_sequence_ = 0;
  std::int64_t resumed_from_ = 0;
  std::size_t keyframes_ = 0;
};

}  // namespace waymark::mapping
