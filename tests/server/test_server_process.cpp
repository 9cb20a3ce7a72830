// waymarkd as a child process on 127.0.0.1 (a free port): it drains and
// exits 0 on SIGTERM, an upload killed with the server (SIGKILL) resumes
// after the last durable scan with no scan lost or done twice, and the CLI's
// admin and client commands speak JSON as CLI.md says.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "map/map_store.hpp"
#include "server_test_support.hpp"
#include "test_support.hpp"
#include "waymark_client.hpp"

namespace waymark::test {
namespace {

using nlohmann::json;
namespace pb = ::waymark::v1;

client::Client client_for(const ServerProcess& server, const std::string& key) {
  client::ClientOptions options;
  options.address = server.address();
  options.key = key;
  return client::Client(options);
}

class ServerProcessTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { drive_ = new SimulatedDrive(16); }
  static void TearDownTestSuite() {
    delete drive_;
    drive_ = nullptr;
  }
  static inline SimulatedDrive* drive_ = nullptr;
  TempDir dir_;
  std::string store_ = "sqlite:" + dir_.file("store.db");
};

TEST_F(ServerProcessTest, ServerDrainsOnSigtermAndExitsZero) {
  const Keys keys = make_keys(store_);
  ServerProcess server(store_);
  client::Client ingest = client_for(server, keys.acme_ingest);
  ingest.open_map("site");
  // A watch is a stream that never ends by itself: the drain must end it.
  grpc::StatusCode watch_end = grpc::StatusCode::OK;
  std::thread watcher([&] {
    try {
      client_for(server, keys.acme_read).watch("site", false, [](const pb::MapEvent&) {
        return true;
      });
    } catch (const client::ClientError& e) {
      watch_end = e.code();
    }
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(server.stop(SIGTERM, 20.0), 0);
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  watcher.join();
  EXPECT_LT(took, 10.0);
  EXPECT_EQ(watch_end, grpc::StatusCode::UNAVAILABLE);
}

TEST_F(ServerProcessTest, ServerUploadKilledWithSigkillResumesWithNoScanLostOrTwice) {
  const Keys keys = make_keys(store_);
  const std::size_t n = drive_->sequence().size();
  ASSERT_GE(n, 12u);
  const auto scan = [&](std::size_t i) { return drive_->sequence().read(i).cloud; };
  std::int64_t durable_before_kill = -1;
  {
    ServerProcess server(store_);
    client::Client ingest = client_for(server, keys.acme_ingest);
    ingest.open_map("site");
    std::thread uploader([&] {
      try {
        ingest.upload("site", "run", {}, n, scan);
      } catch (const client::ClientError&) {
        // the server dies under it
      }
    });
    // Kill once a few scans are durable (the store says so), mid-upload.
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(120);
    while (std::chrono::steady_clock::now() < give_up) {
      auto store = map::open_map_store(store_);
      const auto site = store->find_map("site");
      const auto sessions = site ? store->list_sessions(site->id) : std::vector<map::SessionInfo>{};
      if (!sessions.empty() && store->list_scans(sessions[0].id).size() >= 4) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    kill(server.pid(), SIGKILL);
    uploader.join();
    auto store = map::open_map_store(store_);
    const auto site = store->find_map("site");
    ASSERT_TRUE(site);
    const auto scans = store->list_scans(store->list_sessions(site->id).at(0).id);
    ASSERT_FALSE(scans.empty());
    durable_before_kill = scans.back().sequence;
    ASSERT_LT(durable_before_kill + 1, static_cast<std::int64_t>(n)) << "the kill came too late";
  }
  ServerProcess restarted(store_);
  client::Client ingest = client_for(restarted, keys.acme_ingest);
  const client::UploadOutcome outcome = ingest.upload("site", "run", {}, n, scan);
  EXPECT_EQ(outcome.resumed_from, durable_before_kill + 1);
  EXPECT_EQ(outcome.reply.duplicates(), 0u);
  EXPECT_EQ(outcome.reply.session().last_durable_sequence(), static_cast<std::int64_t>(n) - 1);
  EXPECT_EQ(restarted.stop(SIGTERM, 20.0), 0);
  auto store = map::open_map_store(store_);
  const auto site = store->find_map("site");
  const auto sessions = store->list_sessions(site->id);
  ASSERT_EQ(sessions.size(), 1u);
  const auto scans = store->list_scans(sessions[0].id);
  ASSERT_EQ(scans.size(), n);
  for (std::size_t i = 0; i < n; ++i) EXPECT_EQ(scans[i].sequence, static_cast<std::int64_t>(i));
}

json cli_json(const std::string& args) {
  const CommandResult r = run_cli(args + " --json");
  EXPECT_EQ(r.exit_code, 0) << args << "\n" << r.err;
  return r.exit_code == 0 ? json::parse(r.out) : json::object();
}

TEST_F(ServerProcessTest, ServerCliAdminAndClientCommands) {
  const std::string store = "'" + store_ + "'";
  const json made = cli_json("admin create-key --store " + store + " --tenant acme --role ingest");
  ASSERT_TRUE(made.contains("key"));
  EXPECT_EQ(made["tenant"], "acme");
  EXPECT_EQ(made["role"], "ingest");
  const std::string key = made["key"];
  const json reader = cli_json("admin create-key --store " + store + " --tenant acme --role read");
  const json listed = cli_json("admin list-keys --store " + store);
  ASSERT_EQ(listed["keys"].size(), 2u);
  // The list never shows a key, only ids.
  EXPECT_EQ(listed.dump().find(key), std::string::npos);
  EXPECT_EQ(listed["keys"][0]["id"], made["id"]);
  EXPECT_EQ(run_cli("admin create-key --store " + store + " --tenant acme --role root").exit_code,
            2);

  ServerProcess server(store_);
  const std::string server_flags = " --server " + server.address() + " --key " + key;
  const std::string input = "'" + drive_->folder() + "'";
  const json up = cli_json("upload" + server_flags + " --map site --session walk " + input);
  EXPECT_EQ(up["session"], "walk");
  EXPECT_EQ(up["scans"], drive_->sequence().size());
  EXPECT_EQ(up["sent"], drive_->sequence().size());
  EXPECT_EQ(up["acked"], drive_->sequence().size());
  EXPECT_EQ(up["resumed_from"], 0);
  EXPECT_TRUE(up.contains("ms_total"));
  const json again = cli_json("upload" + server_flags + " --map site --session walk " + input);
  EXPECT_EQ(again["sent"], 0);
  EXPECT_EQ(again["resumed_from"], drive_->sequence().size());

  const json streamed = cli_json("stream" + server_flags +
                                 " --map site --session live --rate 20 --max-scans 8 " + input);
  EXPECT_EQ(streamed["acked"], 8);
  EXPECT_EQ(streamed["session"], "live");
  EXPECT_GT(streamed["ms_per_scan_median"].get<double>(), 0.0);
  EXPECT_GE(streamed["ms_per_scan_p99"].get<double>(),
            streamed["ms_per_scan_median"].get<double>());
  EXPECT_GE(streamed["behind_max_s"].get<double>(), 0.0);

  const std::string las = dir_.file("site.las");
  const json exported =
      cli_json("export --server " + server.address() + " --key " +
               reader["key"].get<std::string>() + " --map site --format las --out '" + las + "'");
  EXPECT_GT(exported["points"].get<std::uint64_t>(), 1000u);
  EXPECT_EQ(exported["bytes"].get<std::uint64_t>(), std::filesystem::file_size(las));
  const json info = cli_json("info '" + las + "'");
  EXPECT_EQ(info["points"], exported["points"]);

  // An ingest key cannot revoke; revoking takes the store.
  const json revoked =
      cli_json("admin revoke-key --store " + store + " --id " + made["id"].get<std::string>());
  EXPECT_EQ(revoked["revoked"], true);
  const CommandResult refused =
      run_cli("upload" + server_flags + " --map site --session walk " + input + " --json");
  EXPECT_EQ(refused.exit_code, 1);
  EXPECT_NE(refused.err.find("UNAUTHENTICATED"), std::string::npos) << refused.err;
  EXPECT_EQ(refused.err.find(key), std::string::npos);
  EXPECT_EQ(server.stop(SIGTERM, 20.0), 0);
}

}  // namespace
}  // namespace waymark::test
