#pragma once
// The odometry pipeline behind Odometry (odometry.hpp): internal. Its
// members are defined by seam: odometry.cpp (the per-frame flow, ICP and
// the map), preprocess.cpp (validation, crop, sampling, deskew),
// report_frame.cpp (the reported vs the internal frame) and recovery.cpp
// (self-assessment and re-registration, frame_check.hpp).
#include <Eigen/Core>
#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "cloud/point_cloud.hpp"
#include "odometry/adaptive_threshold.hpp"
#include "odometry/frame_check.hpp"
#include "odometry/keyframe_selector.hpp"
#include "odometry/local_map.hpp"
#include "odometry/odometry.hpp"
#include "odometry/range_image.hpp"
#include "odometry/voxel_hash.hpp"

namespace waymark::odometry {

namespace detail {
using Clock = std::chrono::steady_clock;
double elapsed_ms(Clock::time_point since);
double thread_cpu_ms();  // CPU time of the calling thread
LocalMapConfig map_config(const OdometryConfig& c);
std::string percent(double ratio);
}  // namespace detail

class OdometryEngine {
 public:
  explicit OdometryEngine(const OdometryConfig& config);

  // prior_at_solve: caller_prior->pose is internal (pose()), not reported.
  FrameResult register_impl(const PointCloud& scan, const PosePrior* caller_prior,
                            bool prior_at_solve = false);
  const OdometryConfig& config() const { return config_; }
  const LocalMap& local_map() const { return map_; }
  const Pose& pose() const { return last_pose_; }
  std::size_t frames() const { return frame_count_; }
  const OdometryConfig& requested() const { return requested_; }

 private:
  struct Prepared {
    const PointCloud* scan = nullptr;      // as given
    std::vector<Eigen::Vector3f> shifted;  // only when the scan's origin is not zero
    const std::vector<Eigen::Vector3f>* positions = nullptr;  // sensor frame, every input point
    std::vector<std::uint32_t> valid;                         // finite and within the range crop
    std::vector<std::uint32_t> map_indices;  // the map's sample of the valid points
    std::vector<std::uint32_t> source_indices;
    std::vector<Eigen::Vector3f> map_raw;  // as measured, sensor frame
    std::vector<Eigen::Vector3f> source_raw;
    std::vector<Eigen::Vector3f> map_points;  // deskewed (or raw), sensor frame
    std::vector<Eigen::Vector3f> source_points;
    SweepTiming map_timing;  // empty fractions: nothing to deskew by
    SweepTiming source_timing;
    Pose deskew_motion = Pose::Identity();  // the frame motion the points are deskewed for
    double sweep_ratio = 1.0;               // sweep duration over the frame interval
    std::size_t invalid = 0;
    float fov_rad = 0.0f;
    bool can_deskew() const { return !map_timing.fractions.empty(); }
    // Becomes `other` (a preparation of the same scan with another crop);
    // `positions` must follow when it pointed into other's own copy.
    void take(Prepared&& other) {
      const bool own_copy = other.positions == &other.shifted;
      *this = std::move(other);
      if (own_copy) positions = &this->shifted;
    }
  };

  bool check_timestamp(const PointCloud& scan, FrameResult& out);
  void sample(Prepared& prepared);
  void fit_grid_to_scan(Prepared& prepared);
  bool prepare(const PointCloud& scan, const Pose& initial, double max_range_m, Prepared& prepared,
               FrameResult& out);
  void register_wide(const PointCloud& scan, const Pose& initial, const PosePrior* motion_prior,
                     Prepared& prepared, FrameResult& out);
  std::optional<PosePrior> motion_prior(const PointCloud& scan, const Pose& predicted) const;
  Pose predict(const PointCloud& scan) const;
  double sweep_ratio(const PointCloud& scan, const Prepared& prepared) const;
  void deskew(Prepared& prepared, const Pose& frame_motion) const;
  void register_frame(Prepared& prepared, const Pose& initial, const PosePrior* motion_prior,
                      FrameResult& out);
  // Self-assessment of `icp` (accepted, from `initial`) and, when it fails
  // or its step is far from the prediction, re-registration from other
  // starts; `icp` becomes the best-fitting result and `out` gets the flags.
  void check_and_recover(Prepared& prepared, const PlaneTarget& target, const Pose& initial,
                         double max_distance, double kernel_scale, IcpResult& icp,
                         FrameResult& out);
  FitScore score(const Prepared& prepared, const PlaneTarget& target, const Pose& pose) const;
  bool map_wants_update(const Pose& pose) const;
  void restart_map(Prepared& prepared, const Pose& pose, FrameResult& out);
  void widen_first_frame_if_degenerate(const PointCloud& scan, const Pose& pose, Prepared& prepared,
                                       FrameResult& out);
  void update_map(Prepared& prepared, const Pose& pose);
  void redeskew_first_frame(const Pose& frame_motion);
  void check_sensor(const PointCloud& scan, const Prepared& prepared, FrameResult& out);
  void advance(const Pose& pose, const PointCloud& scan, bool measured);
  double solve_fraction() const;
  // The internal pose (at the solve fraction, in the frame of the first
  // scan at that fraction) as reported: at deskew.reference, in the frame of
  // the first scan at deskew.reference.
  Pose reported(const Pose& solved, const Pose& frame_motion, double sweep_ratio) const;
  // A caller's prior (reported convention) as the internal initial value.
  Pose internal_from_reported(const Pose& at_reference) const;
  void set_report_origin(const Pose& frame_motion, double sweep_ratio);

  OdometryConfig requested_;  // as given; config_ may hold a finer grid (min_source_points)
  OdometryConfig config_;
  bool grid_fixed_ = false;  // the session's grid is chosen (first usable scan)
  LocalMap map_;
  AdaptiveThreshold threshold_;
  VoxelIndexTable scratch_table_;
  RangeImage image_;

  std::size_t frame_count_ = 0;
  Pose last_pose_ = Pose::Identity();
  Pose last_motion_ = Pose::Identity();  // last_pose of the previous frame ^-1 * last_pose
  Pose last_map_update_pose_ = Pose::Identity();
  double last_timestamp_ = 0.0;
  double last_interval_s_ = 0.0;  // timestamp step of the last measured motion
  std::uint32_t map_stamp_ = 0;
  int failures_in_a_row_ = 0;
  bool have_timestamp_ = false;
  bool have_pose_ = false;
  bool map_needs_update_ = false;  // the next registered frame updates the map whatever it moved
  bool wide_ = false;              // a frame was degenerate within the crop: use wide_max_range_m

  // World of the reported poses: the first scan at deskew.reference, found
  // from the first measured motion when the solve fraction differs.
  Pose report_origin_ = Pose::Identity();
  Pose report_origin_inverse_ = Pose::Identity();
  bool report_origin_set_ = false;

  KeyframeSelector keyframes_;

  // The first scan goes into the map before any motion is known to deskew
  // it; its map points are kept (sensor frame, with their sweep fractions)
  // until the second scan gives the motion, then re-inserted deskewed.
  struct PendingFirstFrame {
    std::vector<Eigen::Vector3f> points;
    std::vector<Eigen::Vector3f> normals;
    std::vector<float> fractions;
    double sweep_ratio = 1.0;
    Pose pose = Pose::Identity();
  };
  std::optional<PendingFirstFrame> pending_first_;

  // Self-assessment: the accepted frames' fits, and the last accepted
  // frame's map sample (sensor frame, deskewed; moved, not copied, from its
  // preparation) with its internal pose, for global recovery.
  FitHistory fit_history_;
  std::vector<Eigen::Vector3f> previous_points_;
  Pose previous_pose_ = Pose::Identity();

  std::uint32_t session_fields_ = 0;
  float session_fov_rad_ = 0.0f;
  bool have_session_sensor_ = false;
};

}  // namespace waymark::odometry
