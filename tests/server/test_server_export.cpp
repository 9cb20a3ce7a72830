// ExportMap over gRPC in every format and frame, against a real waymarkd on
// 127.0.0.1: each export's files arrive whole (every file's size as
// announced, the totals' bytes their sum), each file reads as its format
// says, and the UTM frame really moves the points to the UTM grid.
#include <gtest/gtest.h>

#include <cstring>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "server.hpp"
#include "server_test_support.hpp"
#include "test_support.hpp"
#include "waymark_client.hpp"

namespace waymark::server {
namespace {

using client::Client;
namespace pb = ::waymark::v1;

struct Export {
  std::map<std::string, std::string> files;  // path -> bytes, in arrival order of paths
  std::string last_path;
  pb::ExportChunk totals;
};

Export fetch(Client& reader, const std::string& format, const std::string& frame) {
  Export out;
  std::map<std::string, std::uint64_t> announced;
  std::string current;
  out.totals = reader.export_map("site", format, frame, [&](const pb::ExportChunk& chunk) {
    if (!chunk.path().empty()) {
      current = chunk.path();
      out.last_path = current;
      announced[current] = chunk.file_bytes();
      out.files[current];
    }
    out.files[current] += chunk.data();
  });
  for (const auto& [path, bytes] : announced) {
    EXPECT_EQ(out.files[path].size(), bytes) << format << " " << frame << " " << path;
  }
  return out;
}

std::uint64_t total_bytes(const Export& e) {
  std::uint64_t n = 0;
  for (const auto& [path, bytes] : e.files) n += bytes.size();
  return n;
}

// The number after `key` in a text header (the writers zero-pad it).
std::uint64_t count_after(const std::string& text, const std::string& key) {
  const std::size_t at = text.find(key);
  if (at == std::string::npos) return 0;
  return std::stoull(text.substr(at + key.size(), 20));
}

double las_double(const std::string& las, std::size_t at) {
  double v = 0.0;
  std::memcpy(&v, las.data() + at, 8);
  return v;
}

class ServerExportTest : public ::testing::Test {
 protected:
  void SetUp() override {
    store_uri_ = "sqlite:" + dir_.file("store.db");
    keys_ = test::make_keys(store_uri_);
    ServerOptions options;
    options.grpc_address = "127.0.0.1:0";
    options.store_uri = store_uri_;
    options.retile_idle_seconds = 0.2;
    server_ = std::make_unique<WaymarkServer>(options);
    server_->start();
    client::ClientOptions c;
    c.address = "127.0.0.1:" + std::to_string(server_->port());
    c.key = keys_.acme_ingest;
    ingest_ = std::make_unique<Client>(c);
    c.key = keys_.acme_read;
    reader_ = std::make_unique<Client>(c);
  }
  void TearDown() override { server_->shutdown(); }

  test::TempDir dir_;
  std::string store_uri_;
  test::Keys keys_;
  std::unique_ptr<WaymarkServer> server_;
  std::unique_ptr<Client> ingest_, reader_;
};

TEST_F(ServerExportTest, ServerExportsEveryFormatInTheMapAndTheUtmFrame) {
  {  // A map with a geodetic origin (Karlsruhe, UTM zone 32), so UTM is defined.
    pb::CreateMapRequest request;
    request.set_name("site");
    request.mutable_origin()->set_latitude_deg(49.0110);
    request.mutable_origin()->set_longitude_deg(8.4240);
    request.mutable_origin()->set_height_m(115.0);
    pb::MapInfo info;
    auto context = ingest_->context();
    ASSERT_TRUE(ingest_->stub().CreateMap(context.get(), request, &info).ok());
  }
  test::SimulatedDrive drive(6);
  {
    auto session = ingest_->open_session("site", "drive");
    for (std::size_t i = 0; i < drive.sequence().size(); ++i) {
      session->add_scan(drive.sequence().read(i).cloud);
    }
    session->close();  // waits for the re-tiling
  }

  std::map<std::string, Export> by_key;
  for (const char* format : {"las", "ply", "pcd", "drc", "3dtiles"}) {
    for (const char* frame : {"map", "enu", "utm"}) {
      const bool tiled = std::string(format) == "drc" || std::string(format) == "3dtiles";
      if (tiled && std::string(frame) == "utm") {
        // Tiles stay in the map frame (they carry the origin): refused, not ignored.
        try {
          fetch(*reader_, format, frame);
          ADD_FAILURE() << format << " in utm was not refused";
        } catch (const client::ClientError& e) {
          EXPECT_EQ(e.code(), grpc::StatusCode::INVALID_ARGUMENT) << e.what();
        }
        continue;
      }
      SCOPED_TRACE(std::string(format) + " " + frame);
      Export e = fetch(*reader_, format, frame);
      EXPECT_GT(e.totals.points(), 1000u);
      EXPECT_EQ(e.totals.bytes(), total_bytes(e));
      ASSERT_FALSE(e.files.empty());
      const std::string fmt = format;
      if (fmt == "las" || fmt == "ply" || fmt == "pcd") {
        ASSERT_EQ(e.files.size(), 1u);
        EXPECT_EQ(e.files.begin()->first, "map." + fmt);
      }
      const std::string& first = e.files.begin()->second;
      if (fmt == "las") {
        ASSERT_GT(first.size(), 375u);
        EXPECT_EQ(first.substr(0, 4), "LASF");
        std::uint64_t points = 0;
        std::memcpy(&points, first.data() + 247, 8);
        EXPECT_EQ(points, e.totals.points());
      } else if (fmt == "ply") {
        EXPECT_EQ(first.substr(0, 4), "ply\n");
        EXPECT_EQ(count_after(first, "element vertex "), e.totals.points());
      } else if (fmt == "pcd") {
        EXPECT_EQ(count_after(first, "\nPOINTS "), e.totals.points());
      } else if (fmt == "drc") {
        EXPECT_EQ(e.last_path, "tiles.json");  // the index last
        EXPECT_EQ(e.files.size(), e.totals.tiles() + 1);
        for (const auto& [path, bytes] : e.files) {
          if (path != "tiles.json") {
            EXPECT_EQ(bytes.substr(0, 5), "DRACO") << path;
          }
        }
        const auto index = nlohmann::json::parse(e.files.at("tiles.json"), nullptr, false);
        ASSERT_FALSE(index.is_discarded());
        EXPECT_EQ(index["tiles"].size(), e.totals.tiles());
      } else {
        EXPECT_EQ(e.last_path, "tileset.json");  // the index last
        const auto tileset = nlohmann::json::parse(e.files.at("tileset.json"), nullptr, false);
        ASSERT_FALSE(tileset.is_discarded());
        EXPECT_TRUE(tileset.contains("asset"));
        EXPECT_TRUE(tileset.contains("root"));
        EXPECT_GE(e.files.size(), e.totals.tiles());
      }
      by_key[fmt + "/" + frame] = std::move(e);
    }
  }
  // enu is another name of the map frame: the same bytes.
  for (const char* format : {"las", "ply", "pcd", "drc", "3dtiles"}) {
    EXPECT_TRUE(by_key[std::string(format) + "/map"].files ==
                by_key[std::string(format) + "/enu"].files)
        << format;
  }
  // LAS bounds: metres around the origin in the map frame, UTM zone 32
  // coordinates (easting about 457 km, northing about 5 429 km) in UTM.
  const std::string& map_las = by_key["las/map"].files.begin()->second;
  const std::string& utm_las = by_key["las/utm"].files.begin()->second;
  const double map_min_x = las_double(map_las, 187), map_min_y = las_double(map_las, 203);
  const double utm_min_x = las_double(utm_las, 187), utm_min_y = las_double(utm_las, 203);
  EXPECT_LT(std::abs(map_min_x), 1000.0);
  EXPECT_LT(std::abs(map_min_y), 1000.0);
  EXPECT_NEAR(utm_min_x, 457'000.0, 3'000.0);
  EXPECT_NEAR(utm_min_y, 5'429'000.0, 3'000.0);
  // The other flat formats move too (and say so in their CRS comment).
  for (const char* format : {"ply", "pcd"}) {
    EXPECT_FALSE(by_key[std::string(format) + "/map"].files ==
                 by_key[std::string(format) + "/utm"].files)
        << format;
  }
}

}  // namespace
}  // namespace waymark::server
