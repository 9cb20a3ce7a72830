// The HTTP side's own pieces: signed links (what breaks a signature, when a
// link expires) and the zip writer (read back by Python's zipfile module,
// an independent reader).
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>

#include "http/signed_link.hpp"
#include "http/zip_writer.hpp"

namespace {

using waymark::server::http::LinkSigner;

// The decoded query of a signed link, as a server sees it.
std::multimap<std::string, std::string> parse_query(const std::string& query) {
  std::multimap<std::string, std::string> params;
  std::size_t at = 0;
  while (at < query.size()) {
    const std::size_t end = std::min(query.find('&', at), query.size());
    const std::string pair = query.substr(at, end - at);
    const std::size_t eq = pair.find('=');
    params.emplace(pair.substr(0, eq), pair.substr(eq + 1));
    at = end + 1;
  }
  return params;
}

TEST(SignedLink, ValidUntilItsExpiryForItsPathAndQueryOnly) {
  const LinkSigner signer(std::string(32, 'k'));
  const std::string path = "/api/v1/maps/site/export";
  const std::string query =
      signer.sign(path, {{"format", "las"}, {"version", "1.2"}}, "abcd", 1000);
  auto params = parse_query(query);
  std::string key;
  EXPECT_EQ(signer.verify(path, params, 999, &key), LinkSigner::Check::kValid);
  EXPECT_EQ(key, "abcd");
  EXPECT_EQ(signer.verify(path, params, 1001, &key), LinkSigner::Check::kExpired);
  EXPECT_EQ(signer.verify("/api/v1/maps/other/export", params, 999, &key),
            LinkSigner::Check::kBadSignature);

  auto changed = params;
  changed.find("version")->second = "1.4";
  EXPECT_EQ(signer.verify(path, changed, 999, &key), LinkSigner::Check::kBadSignature);
  auto later = params;
  later.find("expires")->second = "99999";
  EXPECT_EQ(signer.verify(path, later, 999, &key), LinkSigner::Check::kBadSignature);
  auto added = params;
  added.emplace("frame", "utm");
  EXPECT_EQ(signer.verify(path, added, 999, &key), LinkSigner::Check::kBadSignature);
  auto repeated = params;
  repeated.emplace("format", "ply");
  EXPECT_EQ(signer.verify(path, repeated, 999, &key), LinkSigner::Check::kBadSignature);
  auto unsigned_params = params;
  unsigned_params.erase("sig");
  EXPECT_EQ(signer.verify(path, unsigned_params, 999, &key), LinkSigner::Check::kUnsigned);

  // Another server process (another secret) does not accept it.
  const LinkSigner other;
  EXPECT_EQ(other.verify(path, params, 999, &key), LinkSigner::Check::kBadSignature);
}

TEST(SignedLink, QueryValuesArePercentEncoded) {
  EXPECT_EQ(waymark::server::http::url_encode("las&version=1.2 x/y"),
            "las%26version%3D1.2%20x%2Fy");
}

TEST(ZipWriter, PythonZipfileReadsEveryFileBack) {
  namespace fs = std::filesystem;
  const fs::path root =
      fs::temp_directory_path() / ("waymark-zip-test-" + std::to_string(::getpid()));
  fs::create_directories(root / "tiles");
  const std::map<std::string, std::string> files = {
      {"tiles/L0_0_0_0.pnts", std::string(100000, 'a') + "end"},
      {"tiles/L1_-1_2_0.pnts", std::string("\0\x01\x02binary", 9)},
      {"tileset.json", "{\"asset\": {\"version\": \"1.0\"}}"}};
  for (const auto& [name, data] : files) {
    std::ofstream(root / name, std::ios::binary) << data;
  }
  const fs::path zip = root / "out.zip";
  waymark::server::http::write_zip(
      root, {"tiles/L0_0_0_0.pnts", "tiles/L1_-1_2_0.pnts", "tileset.json"}, zip);
  // testzip() checks every CRC; the listing and sizes must match what went in.
  const std::string script =
      "import sys, zipfile\n"
      "z = zipfile.ZipFile(sys.argv[1])\n"
      "assert z.testzip() is None\n"
      "print(';'.join('%s=%d' % (i.filename, i.file_size) for i in z.infolist()))\n";
  const fs::path py = root / "check.py";
  std::ofstream(py) << script;
  const fs::path out = root / "listing.txt";
  const std::string command =
      "/usr/bin/python3 " + py.string() + " " + zip.string() + " > " + out.string();
  ASSERT_EQ(std::system(command.c_str()), 0);
  std::ifstream listing(out);
  std::string line;
  std::getline(listing, line);
  std::string expected;
  for (const std::string name : {"tiles/L0_0_0_0.pnts", "tiles/L1_-1_2_0.pnts", "tileset.json"}) {
    expected += (expected.empty() ? "" : ";") + name + "=" + std::to_string(files.at(name).size());
  }
  EXPECT_EQ(line, expected);
  fs::remove_all(root);
}

}  // namespace
