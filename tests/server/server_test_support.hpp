#pragma once
// Shared by the server tests: a simulated drive on disk, and API keys made
// straight in a store.
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>

#include "auth/api_key.hpp"
#include "cloud/sequence.hpp"
#include "map/map_store.hpp"
#include "sim/simulator.hpp"
#include "test_support.hpp"

namespace waymark::test {

// A short 32-beam drive through the urban scene in KITTI layout.
class SimulatedDrive {
 public:
  explicit SimulatedDrive(long frames) {
    sim::SimConfig config;
    config.scene = "urban";
    config.sensor = "hdl32";
    config.trajectory = "loop";
    config.length_m = 120.0;
    config.max_frames = frames;
    config.seed = 3;
    config.threads = 2;
    config.out = dir_.file("drive");
    sim::run_simulation(config, nullptr);
    sequence_ = std::make_unique<io::ScanSequence>(config.out);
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

}  // namespace waymark::test
