// The hand-held depth camera walking along a corridor of the simulated
// indoor scene: two side walls, floor and ceiling, and along the axis only
// door jambs, a pillar or a bench now and then. The scan fixes that axis
// weakly, sometimes not at all; the solid-state profile fuses the
// constant-velocity prediction as a prior so it keeps the predicted motion
// there instead of sliding (docs/odometry-sim.md).
#include <gtest/gtest.h>

#include <vector>

#include "eval/metrics.hpp"
#include "odometry/odometry.hpp"
#include "sim/simulator.hpp"

namespace waymark::odometry {
namespace {

struct WalkError {
  double ate_m = 0.0;
  double end_drift_m = 0.0;
  std::size_t failed = 0;
};

// Frames [first, first + count) of the seed-1 60 s walk, registered from a
// fresh session, scored against the simulator's ground truth.
WalkError corridor_walk(const OdometryConfig& config, std::size_t first, std::size_t count) {
  sim::SimConfig sim_config;
  sim_config.scene = "indoor";
  sim_config.sensor = "l515";
  sim_config.trajectory = "random";
  sim_config.length_m = 80.0;
  sim_config.seed = 1;
  sim_config.max_frames = static_cast<long>(first + count);
  sim::Simulation sim(sim_config);
  Odometry odometry(config);
  WalkError error;
  std::vector<Pose> truth, estimate;
  Pose first_inverse = Pose::Identity();
  for (std::size_t i = first; i < first + count && i < sim.frame_count(); ++i) {
    sim::Scan scan = sim.frame(i);
    if (i == first) first_inverse = scan.pose.inverse();
    scan.cloud.timestamp = scan.time;
    const FrameResult r = odometry.register_scan(scan.cloud);
    if (r.failed()) ++error.failed;
    truth.push_back(first_inverse * scan.pose);
    estimate.push_back(r.pose);
  }
  if (truth.size() < 2) return error;
  error.ate_m = eval::absolute_trajectory_error(truth, estimate).rmse_m;
  const Pose end = (truth.front().inverse() * truth.back()).inverse() *
                   (estimate.front().inverse() * estimate.back());
  error.end_drift_m = end.translation().norm();
  return error;
}

// Seed 1, frames 1280-1479: 6.7 s along a corridor, 7.5 m. The weakest
// direction's observability stays at 0.003-0.005, above the eigenvalue
// threshold, so the hard switch alone never engages: without the prior the
// odometry slid by up to 9 cm a frame and ended about 3.3 m off (1.3 m with
// a session map); with it about 0.1 m (bench_odometry_sim --first-frame
// 1280 --trace, docs/odometry-sim.md).
TEST(OdometryCorridor, SolidStateKeepsThePredictedMotionAlongTheCorridor) {
  const OdometryConfig config = OdometryConfig::solid_state();
  ASSERT_GT(config.prediction_acceleration_sigma, 0.0);
  const WalkError fused = corridor_walk(config, 1280, 200);
  EXPECT_EQ(fused.failed, 0u);
  EXPECT_LT(fused.end_drift_m, 0.5);
  EXPECT_LT(fused.ate_m, 0.3);
}

}  // namespace
}  // namespace waymark::odometry
