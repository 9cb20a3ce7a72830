// No API key, key secret or signed-link token in any log: waymarkd (a child
// process, gRPC's logging at DEBUG) and the CLI go through key creation,
// streaming, refused keys (forged, revoked, read-only), errors, signed
// links used, tampered and refused; every byte written to stdout, stderr and
// the store's files is then searched for every secret. The one place a key is
// meant to appear, `admin create-key`'s stdout, is left out of the search.
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "http/httplib_include.hpp"
#include "server_test_support.hpp"
#include "test_support.hpp"

namespace waymark {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::string slurp(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream bytes;
  bytes << in.rdbuf();
  return bytes.str();
}

// waymarkd with its stdout and stderr in files, gRPC logging at DEBUG.
class LoggedServer {
 public:
  LoggedServer(const std::string& store_uri, const fs::path& dir)
      : out_(dir / "waymarkd.out"), err_(dir / "waymarkd.err") {
    pid_ = fork();
    if (pid_ == 0) {
      const int out = open(out_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
      const int err = open(err_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
      dup2(out, STDOUT_FILENO);
      dup2(err, STDERR_FILENO);
      setenv("GRPC_VERBOSITY", "DEBUG", 1);
      execl(WAYMARKD_PATH, WAYMARKD_PATH, "--grpc", "127.0.0.1:0", "--http", "127.0.0.1:0",
            "--store", store_uri.c_str(), "--drain-seconds", "2", static_cast<char*>(nullptr));
      _exit(127);
    }
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (std::chrono::steady_clock::now() < give_up && (grpc_port_ == 0 || http_port_ == 0)) {
      std::istringstream lines(slurp(out_));
      for (std::string line; std::getline(lines, line);) {
        if (line.rfind("port ", 0) == 0) grpc_port_ = std::stoi(line.substr(5));
        if (line.rfind("http port ", 0) == 0) http_port_ = std::stoi(line.substr(10));
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    if (grpc_port_ == 0 || http_port_ == 0) throw std::runtime_error("waymarkd did not start");
  }
  ~LoggedServer() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
  }
  std::string address() const { return "127.0.0.1:" + std::to_string(grpc_port_); }
  int http_port() const { return http_port_; }
  // SIGTERM, the drain, the exit code.
  int stop() {
    kill(pid_, SIGTERM);
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  }
  std::string log() const { return slurp(out_) + slurp(err_); }

 private:
  fs::path out_, err_;
  pid_t pid_ = -1;
  int grpc_port_ = 0;
  int http_port_ = 0;
};

struct MadeKey {
  std::string key, id;
};

TEST(SecretsInLogs, NoKeyOrSignedTokenInAnyLogOrStoreFile) {
  test::TempDir dir;
  const test::SimulatedDrive drive(6);
  const std::string store_uri = "sqlite:" + dir.file("store.db");
  std::string logs;  // everything a process wrote that an operator may keep
  const auto cli = [&](const std::string& args, const std::string& env = "") {
    test::CommandResult r = test::run_cli(args, "GRPC_VERBOSITY=DEBUG " + env);
    logs += r.out + r.err;
    return r;
  };
  const auto create_key = [&](const std::string& tenant, const std::string& role) {
    const test::CommandResult r = test::run_cli("admin create-key --store " + store_uri +
                                                " --tenant " + tenant + " --role " + role);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    logs += r.err;  // stdout is where the key is shown, once, by design
    std::string key = r.out.substr(0, r.out.find('\n'));
    return MadeKey{key, key.substr(4, 16)};
  };
  const MadeKey ingest = create_key("acme", "ingest");
  const MadeKey reader = create_key("acme", "read");
  const MadeKey revoked = create_key("acme", "ingest");
  ASSERT_EQ(cli("admin revoke-key --store " + store_uri + " --id " + revoked.id).exit_code, 0);
  ASSERT_EQ(cli("admin list-keys --store " + store_uri + " --json").exit_code, 0);
  std::string forged = ingest.key;
  forged.back() = forged.back() == 'a' ? 'b' : 'a';

  LoggedServer server(store_uri, dir.path());
  const std::string remote = "--server " + server.address();
  // Streaming, with the key on the command line and in the environment.
  EXPECT_EQ(
      cli("stream " + remote + " --key " + ingest.key + " --map site " + drive.folder()).exit_code,
      0);
  EXPECT_EQ(cli("export " + remote + " --map site --format ply --out " + dir.file("map.ply"),
                "WAYMARK_KEY=" + reader.key)
                .exit_code,
            0);
  // Refusals and errors, each of which prints a message.
  const test::CommandResult forged_call =
      cli("export " + remote + " --key " + forged + " --map site --out " + dir.file("x.ply"));
  EXPECT_NE(forged_call.exit_code, 0);
  EXPECT_NE(forged_call.err.find(ingest.id), std::string::npos)
      << "the refusal names the key id: " << forged_call.err;
  EXPECT_NE(
      cli("stream " + remote + " --key " + revoked.key + " --map site " + drive.folder()).exit_code,
      0);
  EXPECT_NE(
      cli("stream " + remote + " --key " + reader.key + " --map site " + drive.folder()).exit_code,
      0);
  EXPECT_NE(
      cli("export " + remote + " --key " + ingest.key + " --map nosuch --out " + dir.file("y.ply"))
          .exit_code,
      0);
  EXPECT_NE(cli("stream " + remote + " --key " + ingest.key + " --map site " + dir.file("none"))
                .exit_code,
            0);
  EXPECT_NE(cli("stream --server 127.0.0.1:1 --key " + ingest.key + " --map site " + drive.folder())
                .exit_code,
            0);

  // Signed links: made, used, tampered with, refused.
  httplib::Client http("127.0.0.1", server.http_port());
  http.set_read_timeout(60, 0);
  const httplib::Headers bearer = {{"Authorization", "Bearer " + reader.key}};
  const auto made = http.Get("/api/v1/maps/site/export-link?format=ply", bearer);
  ASSERT_TRUE(made && made->status == 200) << (made ? made->body : "no reply");
  const std::string url = json::parse(made->body).at("url").get<std::string>();
  const std::string query = url.substr(url.find('?') + 1);
  const std::size_t sig_at = query.find("sig=");
  ASSERT_NE(sig_at, std::string::npos) << url;
  const std::string signature = query.substr(sig_at + 4, query.find('&', sig_at) - sig_at - 4);
  const auto used = http.Get(url);
  ASSERT_TRUE(used);
  EXPECT_EQ(used->status, 200);
  std::string tampered = url;
  tampered.back() = tampered.back() == '0' ? '1' : '0';
  const auto refused = http.Get(tampered);
  ASSERT_TRUE(refused);
  EXPECT_EQ(refused->status, 401);
  logs += refused->body;
  for (const std::string& key : {forged, revoked.key}) {
    const auto r = http.Get("/api/v1/maps/site", {{"Authorization", "Bearer " + key}});
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 401);
    logs += r->body;
  }
  const auto missing = http.Get("/api/v1/maps/nosuch/export-link", bearer);
  ASSERT_TRUE(missing);
  EXPECT_EQ(missing->status, 404);
  logs += missing->body;

  EXPECT_EQ(server.stop(), 0);
  const std::string server_log = server.log();
  EXPECT_NE(server_log.find("draining"), std::string::npos) << server_log;
  logs += server_log;
  // A store URI's password is a secret too: a store that cannot be reached
  // is named without it.
  const test::CommandResult no_store =
      cli("admin list-keys --store postgresql://waymark:pw-9d2e41@127.0.0.1:1/waymark");
  EXPECT_NE(no_store.exit_code, 0);
  EXPECT_FALSE(no_store.err.empty());

  std::string stored;
  for (const auto& entry : fs::directory_iterator(dir.path())) {
    if (entry.path().filename().string().rfind("store.db", 0) == 0) stored += slurp(entry.path());
  }
  ASSERT_FALSE(stored.empty());

  std::map<std::string, std::string> secrets = {{"the signed link's query", query},
                                                {"the signed link's signature", signature},
                                                {"a store password", "pw-9d2e41"}};
  for (const auto& [name, k] : std::map<std::string, std::string>{{"ingest", ingest.key},
                                                                  {"read", reader.key},
                                                                  {"revoked", revoked.key},
                                                                  {"forged", forged}}) {
    secrets["the " + name + " key"] = k;
    secrets["the " + name + " key's secret"] = k.substr(k.rfind('_') + 1);
  }
  EXPECT_GT(logs.size(), 1000u) << "the runs wrote almost nothing: " << logs;
  for (const auto& [name, secret] : secrets) {
    ASSERT_GE(secret.size(), 8u) << name;
    EXPECT_EQ(logs.find(secret), std::string::npos) << name << " is in a log";
    if (name.find("store password") == std::string::npos) {
      EXPECT_EQ(stored.find(secret), std::string::npos) << name << " is in the store's files";
    }
  }
}

}  // namespace
}  // namespace waymark
