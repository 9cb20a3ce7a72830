// IMU samples through waymarkd (a child process on 127.0.0.1): a simulated
// hand-held l515 walk streamed with `waymark stream --imu` runs the session's
// odometry LiDAR-inertial, frame by frame as `waymark odometry --imu` runs it
// locally, near the truth; bad samples and calibrations are refused naming
// the field, and the session goes on.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "cloud/imu_file.hpp"
#include "cloud/sequence.hpp"
#include "eval/metrics.hpp"
#include "eval/trajectory.hpp"
#include "server_test_support.hpp"
#include "test_support.hpp"
#include "waymark_client.hpp"

namespace waymark::test {
namespace {

using nlohmann::json;

// 4 s of an indoor walk (seed 11: not one the odometry was tuned on).
constexpr long kWalkFrames = 120;

sim::SimConfig l515_walk(long frames) {
  sim::SimConfig c;
  c.scene = "indoor";
  c.sensor = "l515";
  c.trajectory = "random";
  c.length_m = 80.0;
  c.seed = 11;
  c.max_frames = frames;
  c.imu_rate_hz = 200.0;
  return c;
}

grpc::StatusCode code_of(const std::function<void()>& call) {
  try {
    call();
  } catch (const client::ClientError& e) {
    return e.code();
  }
  return grpc::StatusCode::OK;
}

std::string message_of(const std::function<void()>& call) {
  try {
    call();
  } catch (const client::ClientError& e) {
    return e.what();
  }
  return "";
}

class ServerImuTest : public ::testing::Test {
 protected:
  void SetUp() override { keys_ = make_keys(store_); }

  client::Client client_of(const ServerProcess& server) const {
    client::ClientOptions options;
    options.address = server.address();
    options.key = keys_.acme_ingest;
    return client::Client(options);
  }

  TempDir dir_;
  std::string store_ = "sqlite:" + dir_.file("store.db");
  Keys keys_;
};

std::vector<Eigen::Isometry3d> poses_in(const std::string& path) {
  return eval::read_trajectory(path, eval::PoseFormat::kKitti).poses;
}

// The largest distance between two trajectories' positions, pose by pose.
double largest_difference_m(const std::vector<Eigen::Isometry3d>& a,
                            const std::vector<Eigen::Isometry3d>& b) {
  double worst = 0.0;
  for (std::size_t i = 0; i < std::min(a.size(), b.size()); ++i) {
    worst = std::max(worst, (a[i].translation() - b[i].translation()).norm());
  }
  return worst;
}

TEST_F(ServerImuTest, StreamedWalkWithImuRunsAsTheLocalOdometryNearTheTruth) {
  const SimulatedDrive walk(l515_walk(kWalkFrames));
  const auto file = [&](const char* name) { return walk.folder() + "/" + name; };
  ServerProcess server(store_);
  const std::string folder = "'" + walk.folder() + "'";
  const std::string imu = " --imu '" + file("imu.txt") + "'";
  const std::string streamed_poses = dir_.file("streamed.txt");
  const CommandResult streamed =
      run_cli("stream --server " + server.address() + " --key " + keys_.acme_ingest +
              " --map site --session walk --profile solid-state" + imu + " --poses '" +
              streamed_poses + "' --json " + folder);
  ASSERT_EQ(streamed.exit_code, 0) << streamed.err;
  const json s = json::parse(streamed.out);
  EXPECT_EQ(s["acked"], kWalkFrames);
  EXPECT_EQ(s["refused"], 0);
  EXPECT_EQ(s["imu"], true);
  // Every frame after the filter's start-up (10 LiDAR-only frames and the
  // first, which has no motion yet) takes its prior from the IMU.
  EXPECT_GE(s["imu_frames"].get<long>(), kWalkFrames - 12) << streamed.out;
  EXPECT_EQ(s["imu_flagged_frames"], 0) << streamed.out;

  const std::string local_poses = dir_.file("local.txt");
  const CommandResult local = run_cli("odometry " + folder + " --profile solid-state" + imu +
                                      " --out '" + local_poses + "' --json");
  ASSERT_EQ(local.exit_code, 0) << local.err;
  const json l = json::parse(local.out);
  EXPECT_EQ(l["imu_frames"], s["imu_frames"]);

  const std::vector<Eigen::Isometry3d> server_path = poses_in(streamed_poses);
  const std::vector<Eigen::Isometry3d> local_path = poses_in(local_poses);
  const std::vector<Eigen::Isometry3d> truth = poses_in(file("poses.txt"));
  ASSERT_EQ(server_path.size(), truth.size());
  ASSERT_EQ(local_path.size(), truth.size());
  // The same scans, samples and filter: the same trajectory (the map frame
  // is the first scan's, as the local odometry's).
  EXPECT_LT(largest_difference_m(server_path, local_path), 1e-3);
  const double ate = eval::absolute_trajectory_error(truth, server_path).rmse_m;
  RecordProperty("ate_m", std::to_string(ate));
  std::printf("streamed with the IMU: ATE %.4f m over %ld frames, %ld with the IMU's prior\n", ate,
              kWalkFrames, s["imu_frames"].get<long>());
  // Measured: 5.1 mm (the LiDAR alone: 3.2 mm on these scans; the IMU's
  // weighing is issue 19's open part). The bound is three times that.
  EXPECT_LT(ate, 0.015) << "ATE of the streamed walk with its IMU";
  EXPECT_EQ(server.stop(SIGTERM, 20.0), 0);
}

TEST_F(ServerImuTest, BadImuSamplesAndCalibrationsAreRefusedNamingTheField) {
  const SimulatedDrive walk(l515_walk(6));
  const auto file = [&](const char* name) { return walk.folder() + "/" + name; };
  ServerProcess server(store_);
  client::Client ingest = client_of(server);
  ingest.open_map("site");
  const io::ImuCalib calib = io::read_imu_calib(file("imu_calib.txt"));
  const std::vector<io::ImuSample> samples = io::read_imu_file(file("imu.txt"));
  const io::ScanSequence sequence(walk.folder());
  std::vector<PointCloud> scans;
  for (std::size_t i = 0; i < 6; ++i) scans.push_back(sequence.read(i).cloud);
  // Scan i's samples: those since scan i-1, on the IMU's clock.
  const auto samples_before = [&](std::size_t i) {
    std::vector<io::ImuSample> out;
    const double to = scans[i].timestamp + calib.time_offset_s;
    const double from = i == 0 ? to - 0.05 : scans[i - 1].timestamp + calib.time_offset_s;
    for (const io::ImuSample& s : samples)
      if (s.t >= from && s.t < to) out.push_back(s);
    return out;
  };
  client::RemoteSessionOptions with_imu;
  with_imu.profile = "solid-state";
  with_imu.imu = calib;

  // A calibration that cannot be: the whole call is refused, naming the field.
  client::RemoteSessionOptions far = with_imu;
  far.imu->lidar_from_imu.translation() = Eigen::Vector3d(20.0, 0.0, 0.0);
  EXPECT_EQ(code_of([&] { ingest.open_session("site", "far", far); }),
            grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(
      message_of([&] { ingest.open_session("site", "far", far); }).find("start.imu.lidar_from_imu"),
      std::string::npos);

  auto session = ingest.open_session("site", "walk", with_imu);
  // The IMU starts with the walk: scan 0 has no samples before it.
  EXPECT_FALSE(session->add_scan(scans[0]).refused);
  client::RemoteScanExtras second;
  second.imu = samples_before(1);
  ASSERT_GT(second.imu.size(), 4u);
  const client::RemoteScanResult taken = session->add_scan(scans[1], second);
  EXPECT_FALSE(taken.refused) << taken.error;

  // Each bad scan is refused with INVALID_ARGUMENT naming the sample and the
  // field (scans counted in the call); it is neither stored nor numbered,
  // and the stream goes on.
  // A limit (too many samples) is RESOURCE_EXHAUSTED, as the server's other limits.
  struct Bad {
    const char* what;
    std::function<void(std::vector<io::ImuSample>&)> spoil;
    const char* named;
    const char* code = "INVALID_ARGUMENT: ";
  };
  const std::vector<Bad> bad = {
      {"NaN", [](auto& v) { v[2].gyro.y() = std::numeric_limits<double>::quiet_NaN(); },
       "scan 2.imu 2.gyro_radps is NaN"},
      {"backward", [](auto& v) { v[3].t = v[1].t; }, "scan 3.imu 3.timestamp_s"},
      {"absurd", [](auto& v) { v[1].accel.x() = 1e5; }, "scan 4.imu 1.accel_mps2 is beyond"},
      {"too many", [](auto& v) { v.resize(5000, v.back()); }, "scan 5.imu: 5000 IMU samples",
       "RESOURCE_EXHAUSTED: "},
      // Samples behind those already taken (scan 1's).
      {"stale", [&](auto& v) { v = samples_before(1); }, "scan 6.imu 0.timestamp_s"},
  };
  for (const Bad& b : bad) {
    client::RemoteScanExtras extras;
    extras.imu = samples_before(2);
    b.spoil(extras.imu);
    const client::RemoteScanResult r = session->add_scan(scans[2], extras);
    EXPECT_TRUE(r.refused) << b.what;
    EXPECT_EQ(r.error.rfind(b.code, 0), 0u) << r.error;
    EXPECT_NE(r.error.find(b.named), std::string::npos) << b.what << ": " << r.error;
  }

  // The session goes on: the next good scan is number 2, and its ack says
  // what the odometry did with the IMU (still starting: LiDAR alone).
  client::RemoteScanExtras good;
  good.imu = samples_before(2);
  const client::RemoteScanResult next = session->add_scan(scans[2], good);
  EXPECT_FALSE(next.refused) << next.error;
  EXPECT_EQ(next.sequence, 2);
  EXPECT_NE(std::find(next.imu_flags.begin(), next.imu_flags.end(), "imu_initialising"),
            next.imu_flags.end());
  session->close();

  // Samples in a session opened without an IMU are refused, not ignored.
  client::RemoteSessionOptions without;
  without.profile = "solid-state";
  auto plain = ingest.open_session("site", "plain", without);
  const client::RemoteScanResult r = plain->add_scan(scans[1], second);
  EXPECT_TRUE(r.refused);
  EXPECT_NE(r.error.find("scan 0.imu: the session was opened without start.imu"), std::string::npos)
      << r.error;
  plain->close();

  EXPECT_EQ(server.stop(SIGTERM, 20.0), 0);
}

}  // namespace
}  // namespace waymark::test
