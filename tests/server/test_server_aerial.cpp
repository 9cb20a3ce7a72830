// AlignAerial over gRPC against a real waymarkd on 127.0.0.1: a synthetic
// airborne trial (a UAV-like cloud in its own frame and scale, a LiDAR-like
// cloud in metres, the true similarity known) sent as whole cloud files; the
// similarity that comes back is the truth within the core's own tolerances,
// and bad files get INVALID_ARGUMENT naming the field.
#include <gtest/gtest.h>

#include <fstream>
#include <memory>
#include <sstream>
#include <string>

#include "cloud/io.hpp"
#include "server.hpp"
#include "server_test_support.hpp"
#include "test_support.hpp"
#include "trials/aerial_trials.hpp"
#include "waymark_client.hpp"

namespace waymark::server {
namespace {

namespace pb = ::waymark::v1;

pb::CloudFile cloud_file(const PointCloud& cloud, const std::string& path) {
  io::write_cloud(path, cloud);
  std::ifstream in(path, std::ios::binary);
  std::ostringstream bytes;
  bytes << in.rdbuf();
  pb::CloudFile file;
  file.set_data(bytes.str());
  file.set_format("ply");
  return file;
}

TEST(ServerAerialTest, ServerAlignsAUavCloudOntoALidarCloud) {
  test::TempDir dir;
  const std::string store = "sqlite:" + dir.file("store.db");
  const test::Keys keys = test::make_keys(store);
  ServerOptions options;
  options.grpc_address = "127.0.0.1:0";
  options.store_uri = store;
  WaymarkServer server(options);
  server.start();
  client::ClientOptions c;
  c.address = "127.0.0.1:" + std::to_string(server.port());
  c.key = keys.acme_read;  // aligning needs the read role only
  client::Client reader(c);

  const aerial::Trial trial = aerial::make_trial(aerial::synthetic_airborne(100), 1);
  pb::AlignAerialRequest request;
  *request.mutable_uav() = cloud_file(trial.source, dir.file("uav.ply"));
  *request.mutable_lidar() = cloud_file(trial.target, dir.file("lidar.ply"));
  pb::AlignAerialResponse reply;
  {
    auto context = reader.context();
    const grpc::Status status = reader.stub().AlignAerial(context.get(), request, &reply);
    ASSERT_TRUE(status.ok()) << status.error_message();
  }
  ASSERT_TRUE(reply.converged()) << reply.reason();
  ASSERT_EQ(reply.transform().m_size(), 16);
  Eigen::Matrix4d estimate;
  for (int k = 0; k < 16; ++k) estimate(k / 4, k % 4) = reply.transform().m(k);
  const aerial::TrialErrors e = aerial::trial_errors(trial, estimate);
  // The core's own bounds for this trial (tests/unit/test_aerial.cpp).
  EXPECT_LT(e.scale, 0.002);
  EXPECT_LT(e.rotation_deg, 0.06);
  EXPECT_LT(e.translation_m, 0.10);
  EXPECT_NEAR(reply.scale(), trial.truth_scale, 0.002 * trial.truth_scale);
  EXPECT_GT(reply.matches(), 10u);

  // A file that is not what its format says: INVALID_ARGUMENT naming the field.
  request.mutable_uav()->set_data("ply\nformat nonsense\n");
  auto context = reader.context();
  const grpc::Status bad = reader.stub().AlignAerial(context.get(), request, &reply);
  EXPECT_EQ(bad.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(bad.error_message().find("uav"), std::string::npos) << bad.error_message();
  server.shutdown();
}

}  // namespace
}  // namespace waymark::server
