#pragma once
// The simulator end to end: plan the route, build the scene around it (kept
// clear of the path), run the sensor along the trajectory and write a KITTI
// style directory with ground truth. Same configuration, same bytes.
//
// DIR/velodyne/NNNNNN.bin  float32 x y z intensity per point (sensor frame)
// DIR/labels/NNNNNN.label  uint32 per point: class (low 16 bits) | object id << 16
// DIR/times/NNNNNN.bin     float32 per point: seconds since the sweep start
// DIR/poses.txt            KITTI: T_frame0_frameN at each sweep start (sensor frame)
// DIR/times.txt            sweep start times, seconds
// DIR/imu.txt, DIR/imu_calib.txt  IMU samples and calibration (with --imu, cloud/imu_file.hpp)
// DIR/gnss.csv             fixes (with --gnss), columns in docs/simulator.md
// DIR/sim.json             what was simulated: scene, sensor, origin, T_world_frame0, classes
// DIR/uav.ply, DIR/truth.json   for the uav sensor (cloud and its similarity)
#include <iosfwd>
#include <memory>
#include <string>

#include "geo/geo_frame.hpp"
#include "cloud/imu_file.hpp"
#include "sim/imu.hpp"
#include "sim/scanner.hpp"
#include "sim/scenes.hpp"
#include "sim/uav.hpp"

namespace waymark::sim {

struct SimConfig {
  std::string scene = "urban";
  bool repeat_blocks = false;  // urban/campus: identical blocks on flat ground (SceneRequest)
  std::string sensor = "hdl64";
  std::string trajectory = "loop";
  double length_m = 200.0;
  std::uint64_t seed = 1;
  std::string out;            // output directory; empty: simulate without writing
  double rate_hz = 0.0;       // 0: the sensor's own
  long max_frames = -1;       // -1: every whole sweep the trajectory allows
  double speed_mps = 0.0;     // 0: the platform's default
  std::string gnss = "none";  // none | standard | rtk
  double gnss_rate_hz = 0.0;  // 0: 1 Hz standard, 5 Hz rtk
  geo::Geodetic origin{49.0110, 8.4240, 115.0};  // the world frame's ENU origin
  bool deskew = false;
  double noise_m = -1.0;    // range noise sigma; < 0: the sensor's own
  double dropout = -1.0;    // random beam loss; < 0: the sensor's own
  std::string preview_png;  // top view of one frame
  long preview_frame = 0;
  double preview_half_extent_m = 0.0;  // 0: 12 m indoors, else min(60 m, sensor range)
  int threads = 2;
  double uav_density_per_m2 = 10.0;
  double uav_margin_m = 40.0;  // area beyond the route's bounds
  // > 0: an IMU (sim/imu.hpp) at this rate; run_simulation writes imu.txt
  // and imu_calib.txt. imu_model's rate is replaced by this one.
  double imu_rate_hz = 0.0;
  ImuModel imu_model;
};

class Simulation {
 public:
  // Throws InputError for an unknown scene, sensor, trajectory or GNSS mode.
  explicit Simulation(const SimConfig& config);
  ~Simulation();

  const SimConfig& config() const { return config_; }
  const SensorModel& sensor() const { return sensor_; }
  const Trajectory& trajectory() const { return trajectory_; }
  Platform platform() const { return plan_.platform; }
  Scene& scene() { return *scene_; }

  std::size_t frame_count() const;
  double frame_time(std::size_t i) const {
    return trajectory_.start_time() + i * sensor_.period_s();
  }
  Pose world_from_frame0() const { return trajectory_.at(frame_time(0)); }

  // Prepares the scene and simulates sweep i (spinning or solid-state sensors).
  Scan frame(std::size_t i);
  // The IMU (config.imu_rate_hz > 0; empty otherwise): every sample, and
  // those whose LiDAR-clock time (stamp - time offset) lies in [t0, t1),
  // e.g. between the starts of sweeps i-1 and i.
  const std::vector<io::ImuSample>& imu() const { return imu_; }
  std::vector<io::ImuSample> imu_between(double t0, double t1) const;
  io::ImuCalib imu_calib() const { return sim::imu_calib(config_.imu_model); }
  const ImuTruth& imu_truth() const { return imu_truth_; }

  // The aerial cloud over the route's bounds (uav sensor), in the UAV frame.
  PointCloud uav(Similarity* uav_from_world);

 private:
  SimConfig config_;
  SensorModel sensor_;
  RoutePlan plan_;
  RouteLayout layout_;
  std::unique_ptr<Scene> scene_;
  Trajectory trajectory_;
  std::vector<io::ImuSample> imu_;
  ImuTruth imu_truth_;
};

struct SimSummary {
  std::size_t frames = 0;
  std::size_t points = 0;
  double points_per_frame = 0.0;
  double seconds = 0.0;
  double frames_per_second = 0.0;
  double travelled_m = 0.0;
  double duration_s = 0.0;
  std::size_t imu_samples = 0;
  std::size_t gnss_fixes = 0, gnss_outages = 0, gnss_outliers = 0;
  std::string out;
};

// Runs the whole simulation and writes config.out. `log` (may be null) gets
// progress lines. Throws InputError on bad configuration or unwritable files.
SimSummary run_simulation(const SimConfig& config, std::ostream* log);

}  // namespace waymark::sim
