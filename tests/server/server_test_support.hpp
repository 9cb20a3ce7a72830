#pragma once
// Shared by the server tests: a simulated drive on disk, and API keys made
// straight in a store.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "auth/api_key.hpp"
#include "cloud/sequence.hpp"
#include "map/map_store.hpp"
#include "sim/simulator.hpp"
#include "test_support.hpp"

namespace waymark::test {

// A short 32-beam drive through the urban scene in KITTI layout.
class SimulatedDrive {
 public:
  explicit SimulatedDrive(long frames) : SimulatedDrive(short_drive(frames)) {}
  // Any drive; `config.out` is set to a folder of its own.
  explicit SimulatedDrive(sim::SimConfig config) {
    config.out = dir_.file("drive");
    sim::run_simulation(config, nullptr);
    sequence_ = std::make_unique<io::ScanSequence>(config.out);
  }
  static sim::SimConfig short_drive(long frames) {
    sim::SimConfig config;
    config.scene = "urban";
    config.sensor = "hdl32";
    config.trajectory = "loop";
    config.length_m = 120.0;
    config.max_frames = frames;
    config.seed = 3;
    config.threads = 2;
    return config;
  }
  const io::ScanSequence& sequence() const { return *sequence_; }
  std::string folder() const { return dir_.file("drive"); }
  std::string file_bytes(std::size_t i) const {
    std::ifstream in(sequence_->file(i), std::ios::binary);
    std::ostringstream bytes;
    bytes << in.rdbuf();
    return bytes.str();
  }

 private:
  TempDir dir_;
  std::unique_ptr<io::ScanSequence> sequence_;
};

struct Keys {
  std::string acme_read, acme_ingest, acme_admin, zeta_ingest;
};

inline Keys make_keys(const std::string& store_uri) {
  auto store = map::open_map_store(store_uri);
  const map::TenantInfo acme = store->create_tenant("acme");
  const map::TenantInfo zeta = store->create_tenant("zeta");
  Keys keys;
  const auto add = [&](map::TenantId tenant, map::KeyRole role) {
    const auth::NewKey made = auth::make_api_key(tenant, role);
    store->add_api_key(made.record);
    return made.key;
  };
  keys.acme_read = add(acme.id, map::KeyRole::kRead);
  keys.acme_ingest = add(acme.id, map::KeyRole::kIngest);
  keys.acme_admin = add(acme.id, map::KeyRole::kAdmin);
  keys.zeta_ingest = add(zeta.id, map::KeyRole::kIngest);
  return keys;
}

// A waymarkd child; its port is read from the "port N" line it prints.
class ServerProcess {
 public:
  // `extra`: more waymarkd flags.
  explicit ServerProcess(const std::string& store_uri, const char* drain_seconds = "3",
                         const std::vector<std::string>& extra = {}) {
    std::vector<std::string> args = {WAYMARKD_PATH, "--grpc",          "127.0.0.1:0", "--store",
                                     store_uri,     "--drain-seconds", drain_seconds};
    args.insert(args.end(), extra.begin(), extra.end());
    std::vector<char*> argv;
    for (std::string& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    int out[2];
    if (pipe(out) != 0) throw std::runtime_error("pipe failed");
    pid_ = fork();
    if (pid_ == 0) {
      dup2(out[1], STDOUT_FILENO);
      close(out[0]);
      close(out[1]);
      execv(WAYMARKD_PATH, argv.data());
      _exit(127);
    }
    close(out[1]);
    std::string text;
    char c = 0;
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (std::chrono::steady_clock::now() < give_up && read(out[0], &c, 1) == 1) {
      if (c == '\n') break;
      text += c;
    }
    close(out[0]);
    if (text.rfind("port ", 0) != 0) throw std::runtime_error("waymarkd did not start: " + text);
    port_ = std::stoi(text.substr(5));
  }
  ~ServerProcess() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
  }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }
  pid_t pid() const { return pid_; }
  int port() const { return port_; }

  // Sends the signal and waits (bounded) for the exit; the exit code, or -1
  // for a crash or a time-out.
  int stop(int signal, double timeout_s) {
    kill(pid_, signal);
    const auto give_up =
        std::chrono::steady_clock::now() + std::chrono::milliseconds(long(timeout_s * 1000));
    int status = 0;
    while (std::chrono::steady_clock::now() < give_up) {
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return -1;
  }

 private:
  pid_t pid_ = -1;
  int port_ = 0;
};

}  // namespace waymark::test
