// PCD reader/writer: real files checked against PCL's own reader, round
// trips through every encoding, field mapping, and hostile input.
#include <gtest/gtest.h>
#include <pcl/PCLPointCloud2.h>
#include <pcl/io/pcd_io.h>
#include <pcl/point_types.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "cloud/formats.hpp"
#include "cloud/io.hpp"
#include "common/error.hpp"
#include "test_support.hpp"

namespace waymark::io {
namespace {

using waymark::test::TempDir;

// ------------------------------------------------------------ PCL oracle

struct Summary {
  std::size_t points = 0;
  Vec3d min = Vec3d::Constant(std::numeric_limits<double>::infinity());
  Vec3d max = -Vec3d::Constant(std::numeric_limits<double>::infinity());
};

// PCL's own reader into PointXYZ, counting finite points.
Summary pcl_summary(const std::string& path) {
  pcl::PointCloud<pcl::PointXYZ> cloud;
  EXPECT_EQ(pcl::io::loadPCDFile(path, cloud), 0) << path;
  Summary s;
  for (const pcl::PointXYZ& p : cloud.points) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) continue;
    const Vec3d q(p.x, p.y, p.z);
    s.min = s.min.cwiseMin(q);
    s.max = s.max.cwiseMax(q);
    ++s.points;
  }
  return s;
}

// Reads with our reader and checks count and bounding box against PCL.
ReadResult expect_agrees_with_pcl(const std::filesystem::path& path) {
  ReadResult ours = read_cloud(path.string());
  const Summary pcl = pcl_summary(path.string());
  EXPECT_EQ(ours.cloud.size(), pcl.points) << path;
  const Bounds b = ours.cloud.bounds();
  EXPECT_FALSE(b.empty) << path;
  // Both hold the same float32 values, so the boxes agree exactly.
  EXPECT_EQ(b.min, pcl.min) << path;
  EXPECT_EQ(b.max, pcl.max) << path;
  EXPECT_EQ(ours.cloud.meta.source_format, "pcd");
  return ours;
}

TEST(Pcd, Hdl32BinaryAgreesWithPcl) {
  WAYMARK_SHARED_FILE(target, "hdl32-pair/251370668.pcd");
  WAYMARK_SHARED_FILE(source, "hdl32-pair/251371071.pcd");
  const ReadResult t = expect_agrees_with_pcl(target);
  expect_agrees_with_pcl(source);
  // Hard numbers, from the file's header (WIDTH/POINTS 69088) and a one-off
  // run of pcl::io::loadPCDFile + pcl::getMinMax3D on this file.
  EXPECT_EQ(t.cloud.size(), 69088u);
  EXPECT_EQ(t.dropped_invalid, 0u);
  EXPECT_TRUE(t.cloud.has_intensity());
  EXPECT_NEAR(t.cloud.bounds().min.x(), -23.3374786, 1e-4);
  EXPECT_NEAR(t.cloud.bounds().max.z(), 10.7959356, 1e-4);
}

TEST(Pcd, OusterBinaryAgreesWithPcl) {
  WAYMARK_SHARED_FILE(folder, "ouster-handheld");
  // The frames the shared data's README names (0-9, 20-29, 40-79); the folder
  // may hold more, and every full*.pcd in it must read the same way as well.
  std::set<int> expected;
  for (const auto& [first, last] : {std::pair{0, 9}, std::pair{20, 29}, std::pair{40, 79}})
    for (int i = first; i <= last; ++i) expected.insert(i);
  std::set<int> seen;
  for (const auto& entry : std::filesystem::directory_iterator(folder)) {
    const std::string name = entry.path().filename().string();
    if (name.rfind("full", 0) != 0 || entry.path().extension() != ".pcd") continue;
    const ReadResult r = expect_agrees_with_pcl(entry.path());
    EXPECT_TRUE(r.cloud.has_intensity()) << name;
    // normal_x ... curvature are not PointCloud fields.
    EXPECT_EQ(r.cloud.field_names(), (std::vector<std::string>{"x", "y", "z", "intensity"}));
    seen.insert(std::stoi(entry.path().stem().string().substr(4)));
  }
  for (int frame : expected) EXPECT_TRUE(seen.contains(frame)) << "full" << frame << ".pcd missing";
}

TEST(Pcd, KinectCompressedOrganisedAgreesWithPcl) {
  WAYMARK_SHARED_FILE(folder, "rgbd/kinect");
  int files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(folder)) {
    if (entry.path().extension() != ".pcd") continue;
    const ReadResult r = expect_agrees_with_pcl(entry.path());
    // 640 x 480 organised: every point is either kept or dropped as NaN.
    EXPECT_EQ(r.cloud.size() + r.dropped_invalid, 640u * 480u);
    EXPECT_GT(r.dropped_invalid, 0u);
    EXPECT_TRUE(r.cloud.has_rgb());
    ++files;
  }
  EXPECT_EQ(files, 3);
}

TEST(Pcd, KinectFrameHardNumbers) {
  WAYMARK_SHARED_FILE(path, "rgbd/kinect/frame_20121214T142255.814212.pcd");
  const ReadResult r = read_cloud(path.string());
  // Counted once with pcl::io::loadPCDFile<pcl::PointXYZ> and std::isfinite.
  EXPECT_EQ(r.cloud.size(), 271575u);
  EXPECT_EQ(r.dropped_invalid, 307200u - 271575u);
  EXPECT_NEAR(r.cloud.bounds().min.z(), 0.671, 1e-6);  // pcl::getMinMax3D
}

TEST(Pcd, KinectColourMatchesPcl) {
  WAYMARK_SHARED_FILE(path, "rgbd/kinect/frame_20121214T142256.068683.pcd");
  pcl::PointCloud<pcl::PointXYZRGBA> pcl_cloud;
  ASSERT_EQ(pcl::io::loadPCDFile(path.string(), pcl_cloud), 0);
  const ReadResult r = read_cloud(path.string());
  std::size_t k = 0;  // our index: NaN points are skipped
  for (const auto& p : pcl_cloud.points) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) continue;
    ASSERT_LT(k, r.cloud.size());
    ASSERT_EQ(r.cloud.xyz[k], Vec3f(p.x, p.y, p.z)) << k;
    ASSERT_EQ(r.cloud.rgb[k][0], p.r * 257) << k;
    ASSERT_EQ(r.cloud.rgb[k][1], p.g * 257) << k;
    ASSERT_EQ(r.cloud.rgb[k][2], p.b * 257) << k;
    ++k;
  }
  EXPECT_EQ(k, r.cloud.size());
}

// ------------------------------------------------------------ round trips

PointCloud cloud_with_every_field() {
  PointCloud c;
  const std::size_t n = 500;
  c.resize(n);
  c.enable(kIntensity | kRing | kTime | kRgb | kLabel | kInstance);
  for (std::size_t i = 0; i < n; ++i) {
    const float f = static_cast<float>(i);
    c.xyz[i] = Vec3f(f * 0.137f - 30.0f, std::sin(f) * 25.0f, f * 1e-3f + 1.0f / 3.0f);
    c.intensity[i] = f / 7.0f;
    c.ring[i] = static_cast<std::uint16_t>(i % 128);
    c.time[i] = 1.7e9 + static_cast<double>(i) * 1.234567e-5;
    const auto channel = [&](std::size_t k) {
      return static_cast<std::uint16_t>((i * k % 256) * 257);
    };
    c.rgb[i] = {channel(3), channel(5), channel(11)};
    c.label[i] = static_cast<std::uint16_t>(i % 20);
    c.instance[i] = static_cast<std::uint16_t>(60000 + i % 17);
  }
  c.check_consistent();
  return c;
}

void expect_same_cloud(const PointCloud& a, const PointCloud& b) {
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(a.fields, b.fields);
  EXPECT_EQ(a.xyz, b.xyz);
  EXPECT_EQ(a.intensity, b.intensity);
  EXPECT_EQ(a.ring, b.ring);
  EXPECT_EQ(a.time, b.time);
  EXPECT_EQ(a.rgb, b.rgb);
  EXPECT_EQ(a.label, b.label);
  EXPECT_EQ(a.instance, b.instance);
}

class PcdEncoding : public ::testing::TestWithParam<const char*> {};

TEST_P(PcdEncoding, EveryFieldRoundTrips) {
  TempDir dir;
  const std::string path = dir.file("all.pcd");
  const PointCloud original = cloud_with_every_field();
  WriteOptions options;
  options.encoding = GetParam();
  write_cloud(path, original, options);
  const ReadResult back = read_cloud(path);
  expect_same_cloud(original, back.cloud);
  EXPECT_EQ(back.cloud.origin, Vec3d::Zero());
}

TEST_P(PcdEncoding, PclReadsWhatWeWrite) {
  TempDir dir;
  const std::string path = dir.file("all.pcd");
  const PointCloud original = cloud_with_every_field();
  WriteOptions options;
  options.encoding = GetParam();
  write_cloud(path, original, options);
  EXPECT_EQ(pcl_summary(path).points, original.size());
  // Typed loads check the fields PCL knows: colour, intensity, label.
  pcl::PointCloud<pcl::PointXYZRGB> coloured;
  ASSERT_EQ(pcl::io::loadPCDFile(path, coloured), 0);
  pcl::PointCloud<pcl::PointXYZI> with_intensity;
  ASSERT_EQ(pcl::io::loadPCDFile(path, with_intensity), 0);
  pcl::PointCloud<pcl::PointXYZL> labelled;
  ASSERT_EQ(pcl::io::loadPCDFile(path, labelled), 0);
  ASSERT_EQ(coloured.size(), original.size());
  for (std::size_t i = 0; i < original.size(); ++i) {
    ASSERT_EQ(coloured[i].getVector3fMap(), original.xyz[i]) << i;
    ASSERT_EQ(coloured[i].r * 257, original.rgb[i][0]) << i;
    ASSERT_EQ(coloured[i].g * 257, original.rgb[i][1]) << i;
    ASSERT_EQ(coloured[i].b * 257, original.rgb[i][2]) << i;
    ASSERT_EQ(with_intensity[i].intensity, original.intensity[i]) << i;
    ASSERT_EQ(labelled[i].label, original.label[i]) << i;
  }
}

TEST_P(PcdEncoding, WeReadWhatPclWrites) {
  pcl::PointCloud<pcl::PointXYZRGB> pcl_cloud;
  for (int i = 0; i < 300; ++i) {
    pcl::PointXYZRGB p;
    p.x = static_cast<float>(i) * 0.25f;
    p.y = -static_cast<float>(i) / 3.0f;
    p.z = 1.5f;
    p.r = static_cast<std::uint8_t>(i);
    p.g = static_cast<std::uint8_t>(255 - i % 256);
    p.b = 7;
    pcl_cloud.push_back(p);
  }
  TempDir dir;
  const std::string path = dir.file("pcl.pcd");
  const std::string encoding = GetParam();
  pcl::PCDWriter writer;
  if (encoding == "ascii") {
    ASSERT_EQ(writer.writeASCII(path, pcl_cloud, 9), 0);
  } else if (encoding == "binary") {
    ASSERT_EQ(writer.writeBinary(path, pcl_cloud), 0);
  } else {
    ASSERT_EQ(writer.writeBinaryCompressed(path, pcl_cloud), 0);
  }
  const ReadResult r = read_cloud(path);
  ASSERT_EQ(r.cloud.size(), pcl_cloud.size());
  ASSERT_TRUE(r.cloud.has_rgb());
  for (std::size_t i = 0; i < pcl_cloud.size(); ++i) {
    ASSERT_EQ(r.cloud.xyz[i], pcl_cloud[i].getVector3fMap()) << i;
    ASSERT_EQ(r.cloud.rgb[i][0], pcl_cloud[i].r * 257) << i;
    ASSERT_EQ(r.cloud.rgb[i][1], pcl_cloud[i].g * 257) << i;
    ASSERT_EQ(r.cloud.rgb[i][2], pcl_cloud[i].b * 257) << i;
  }
}

INSTANTIATE_TEST_SUITE_P(Pcd, PcdEncoding,
                         ::testing::Values("ascii", "binary", "binary_compressed"));

TEST(Pcd, DefaultEncodingIsBinary) {
  std::ostringstream out;
  encode_pcd(out, cloud_with_every_field(), "");
  EXPECT_NE(out.str().find("\nDATA binary\n"), std::string::npos);
}

TEST(Pcd, UnknownEncodingIsRefused) {
  std::ostringstream out;
  EXPECT_THROW(encode_pcd(out, cloud_with_every_field(), "zip"), InputError);
}

TEST(Pcd, FarOriginIsWrittenAsDoubles) {
  PointCloud c = cloud_with_every_field();
  c.origin = {512345.25, 4123456.5, 87.0};  // UTM-like
  for (const char* encoding : {"ascii", "binary", "binary_compressed"}) {
    std::ostringstream out;
    encode_pcd(out, c, encoding);
    const std::string bytes = out.str();
    EXPECT_NE(bytes.find("\nSIZE 8 8 8 "), std::string::npos) << encoding;
    const ReadResult back = decode_pcd(bytes, "far.pcd", {});
    ASSERT_EQ(back.cloud.size(), c.size());
    // The reader picks its own origin near the data; absolute positions hold.
    EXPECT_GT(back.cloud.origin.norm(), 1e5);
    for (std::size_t i = 0; i < c.size(); ++i) {
      ASSERT_LT((back.cloud.position(i) - c.position(i)).norm(), 1e-5) << encoding << " " << i;
    }
    // PCL's untyped reader accepts the file.
    TempDir dir;
    const std::string path = dir.file("far.pcd");
    std::ofstream(path, std::ios::binary) << bytes;
    pcl::PCLPointCloud2 blob;
    ASSERT_EQ(pcl::io::loadPCDFile(path, blob), 0) << encoding;
    EXPECT_EQ(blob.width * blob.height, c.size());
  }
}

TEST(Pcd, EmptyCloudRoundTrips) {
  std::ostringstream out;
  encode_pcd(out, PointCloud{}, "binary");
  EXPECT_TRUE(decode_pcd(out.str(), "empty.pcd", {}).cloud.empty());
}

// ------------------------------------------------------------ field mapping

template <typename T>
void put(std::string& s, T v) {
  s.append(reinterpret_cast<const char*>(&v), sizeof(T));
}

std::string header(const std::string& fields, const std::string& sizes, const std::string& types,
                   const std::string& counts, std::size_t width, std::size_t height,
                   const std::string& data) {
  const std::size_t points = width * height;
  return "# a comment\nVERSION 0.7\nFIELDS " + fields + "\nSIZE " + sizes + "\nTYPE " + types +
         "\nCOUNT " + counts + "\nWIDTH " + std::to_string(width) + "\nHEIGHT " +
         std::to_string(height) + "\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " + std::to_string(points) +
         "\nDATA " + data + "\n";
}

TEST(Pcd, AliasesAndCountedFieldsInBinary) {
  // A COUNT 3 field between y and z must be skipped with its 12 bytes.
  std::string bytes = header("x y normal z i t rgb classification object", "4 4 4 8 2 4 4 1 2",
                             "F F F F U U F U U", "1 1 3 1 1 1 1 1 1", 2, 1, "binary");
  for (int i = 0; i < 2; ++i) {
    put<float>(bytes, 1.0f + i);
    put<float>(bytes, 2.0f);
    for (int k = 0; k < 3; ++k) put<float>(bytes, 99.0f);
    put<double>(bytes, 3.5);
    put<std::uint16_t>(bytes, 400);
    put<std::uint32_t>(bytes, 250000000u * i);  // Ouster-style nanoseconds
    const std::uint32_t packed = 0xff102030u;
    float as_float;
    std::memcpy(&as_float, &packed, 4);
    put<float>(bytes, as_float);
    put<std::uint8_t>(bytes, 9);
    put<std::uint16_t>(bytes, 1234);
  }
  const ReadResult r = decode_pcd(bytes, "alias.pcd", {});
  const PointCloud& c = r.cloud;
  ASSERT_EQ(c.size(), 2u);
  EXPECT_EQ(c.xyz[1], Vec3f(2.0f, 2.0f, 3.5f));
  EXPECT_EQ(c.intensity[1], 400.0f);
  EXPECT_DOUBLE_EQ(c.time[1], 0.25);
  EXPECT_EQ(c.rgb[0], (std::array<std::uint16_t, 3>{0x10 * 257, 0x20 * 257, 0x30 * 257}));
  EXPECT_EQ(c.label[0], 9);
  EXPECT_EQ(c.instance[0], 1234);
  EXPECT_FALSE(c.has_ring());
}

TEST(Pcd, AsciiWithCommentsBlankLinesAndCounts) {
  const std::string bytes =
      header("x y z normal ring", "4 4 4 4 2", "F F F F U", "1 1 1 2 1", 3, 1, "ascii") +
      "1 2 3 0 0 5\n\n  4.5 -5 6e1 nan nan 7\r\n7 8 9 1 1 63";
  const ReadResult r = decode_pcd(bytes, "a.pcd", {});
  ASSERT_EQ(r.cloud.size(), 3u);
  EXPECT_EQ(r.cloud.xyz[1], Vec3f(4.5f, -5.0f, 60.0f));
  EXPECT_EQ(r.cloud.ring, (std::vector<std::uint16_t>{5, 7, 63}));
}

TEST(Pcd, CompressedWithCountedField) {
  // Field-major layout: all x, then all 2-element "pair" values, then y, z.
  const std::string fields = "x pair y z";
  std::string records;
  for (float v : {1.0f, 2.0f}) put<float>(records, v);
  for (int k = 0; k < 4; ++k) put<std::uint8_t>(records, 0xee);
  for (float v : {3.0f, 4.0f}) put<float>(records, v);
  for (float v : {5.0f, 6.0f}) put<float>(records, v);
  std::string bytes = header(fields, "4 1 4 4", "F U F F", "1 2 1 1", 2, 1, "binary_compressed");
  // A literal-only LZF stream (control byte = run length - 1) keeps this test
  // independent of our compressor.
  std::string stream;
  stream.push_back(static_cast<char>(records.size() - 1));
  stream += records;
  put<std::uint32_t>(bytes, static_cast<std::uint32_t>(stream.size()));
  put<std::uint32_t>(bytes, static_cast<std::uint32_t>(records.size()));
  bytes += stream;
  const ReadResult r = decode_pcd(bytes, "c.pcd", {});
  ASSERT_EQ(r.cloud.size(), 2u);
  EXPECT_EQ(r.cloud.xyz[0], Vec3f(1.0f, 3.0f, 5.0f));
  EXPECT_EQ(r.cloud.xyz[1], Vec3f(2.0f, 4.0f, 6.0f));
}

TEST(Pcd, LegacyVersionWithoutWidthHeight) {
  const std::string bytes =
      "VERSION .5\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 2\nDATA ascii\n1 2 3\n4 5 6\n";
  EXPECT_EQ(decode_pcd(bytes, "old.pcd", {}).cloud.size(), 2u);
}

TEST(Pcd, OrganisedNanPointsAreDropped) {
  std::string bytes = header("x y z", "4 4 4", "F F F", "1 1 1", 2, 2, "binary");
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (float v : {1.f, 1.f, 1.f, nan, nan, nan, 2.f, 2.f, 2.f, nan, nan, nan}) put(bytes, v);
  const ReadResult r = decode_pcd(bytes, "org.pcd", {});
  EXPECT_EQ(r.cloud.size(), 2u);
  EXPECT_EQ(r.dropped_invalid, 2u);
  EXPECT_EQ(r.cloud.xyz[1], Vec3f(2.f, 2.f, 2.f));
}

TEST(Pcd, UnorganisedNanDroppedOnlyWhenAsked) {
  std::string bytes = header("x y z intensity", "4 4 4 4", "F F F F", "1 1 1 1", 3, 1, "binary");
  const float inf = std::numeric_limits<float>::infinity();
  for (float v : {1.f, 1.f, 1.f, 10.f, 0.f, inf, 0.f, 20.f, 3.f, 3.f, 3.f, 30.f}) put(bytes, v);
  ReadOptions options;
  options.drop_invalid = true;
  const ReadResult r = decode_pcd(bytes, "inf.pcd", options);
  EXPECT_EQ(r.dropped_invalid, 1u);
  EXPECT_EQ(r.cloud.intensity, (std::vector<float>{10.f, 30.f}));
}

// ------------------------------------------------------------ bad input

// The message of the InputError decoding `bytes` throws ("accepted" if none).
std::string rejection(const std::string& bytes) {
  try {
    decode_pcd(bytes, "bad.pcd", {});
  } catch (const InputError& e) {
    return e.what();
  }
  return "accepted";
}

#define EXPECT_REJECTED(bytes, words)                                            \
  do {                                                                           \
    const std::string message = rejection(bytes);                                \
    EXPECT_NE(message.find("bad.pcd: "), std::string::npos) << message;          \
    EXPECT_NE(message.find(words), std::string::npos) << message;                \
    EXPECT_EQ(message.find('\n'), std::string::npos) << "one line: " << message; \
  } while (0)

std::string xyz_binary(std::size_t points, std::size_t points_in_body) {
  std::string bytes = header("x y z", "4 4 4", "F F F", "1 1 1", points, 1, "binary");
  for (std::size_t i = 0; i < points_in_body * 3; ++i) put<float>(bytes, 1.0f);
  return bytes;
}

TEST(PcdBadInput, EmptyFile) {
  EXPECT_REJECTED("", "empty file");
}

TEST(PcdBadInput, ZeroByteBody) {
  EXPECT_REJECTED(xyz_binary(3, 0), "no data after the PCD header");
}

TEST(PcdBadInput, TruncatedBinaryBody) {
  std::string bytes = xyz_binary(3, 2);
  bytes += "abc";  // a partial third point does not count
  EXPECT_REJECTED(bytes, "truncated: header promises 3 points, body holds 2");
}

TEST(PcdBadInput, AsciiHeaderClaimsMorePoints) {
  const std::string bytes =
      header("x y z", "4 4 4", "F F F", "1 1 1", 5, 1, "ascii") + "1 2 3\n4 5 6\n7 8 9\n";
  EXPECT_REJECTED(bytes, "truncated: header promises 5 points, body holds 3");
}

TEST(PcdBadInput, AsciiBodyHoldsMorePoints) {
  const std::string bytes =
      header("x y z", "4 4 4", "F F F", "1 1 1", 1, 1, "ascii") + "1 2 3\n4 5 6\n";
  EXPECT_REJECTED(bytes, "more points than");
}

TEST(PcdBadInput, HugePointsIsNotAllocated) {
  // Each would need terabytes if the header were believed.
  const std::size_t huge = 4000000000000ull;
  EXPECT_REJECTED(xyz_binary(huge, 1), "header promises 4000000000000 points, body holds 1");
  EXPECT_REJECTED(header("x y z", "4 4 4", "F F F", "1 1 1", huge, 1, "ascii") + "1 2 3\n",
                  "header promises 4000000000000 points, body holds 1");
  std::string compressed = header("x y z", "4 4 4", "F F F", "1 1 1", huge, 1, "binary_compressed");
  put<std::uint32_t>(compressed, 2);
  put<std::uint32_t>(compressed, 0xffffffffu);
  compressed += "\x00\x01";
  EXPECT_REJECTED(compressed, "unpacks to 4294967295 bytes");
}

TEST(PcdBadInput, NanPointNamesItsIndex) {
  std::string bytes = header("x y z", "4 4 4", "F F F", "1 1 1", 3, 1, "binary");
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (float v : {1.f, 1.f, 1.f, 2.f, nan, 2.f, 3.f, 3.f, 3.f}) put(bytes, v);
  EXPECT_REJECTED(bytes, "point 1 has a NaN");
}

TEST(PcdBadInput, GarbageHeader) {
  EXPECT_REJECTED(std::string("\x89PNG\r\n\x1a\n\0\0\0\rIHDR", 16), "unknown PCD header line");
  EXPECT_REJECTED("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\n", "header ends before its DATA line");
  EXPECT_REJECTED("VERSION 9\n", "unsupported PCD VERSION");
}

TEST(PcdBadInput, InconsistentHeader) {
  EXPECT_REJECTED(header("x y z", "4 4", "F F F", "1 1 1", 1, 1, "ascii") + "1 2 3\n",
                  "lists 3 FIELDS but 2 SIZE values");
  const std::string wrong_points =
      "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nHEIGHT 2\nPOINTS 3\n"
      "DATA ascii\n1 2 3\n";
  EXPECT_REJECTED(wrong_points, "POINTS 3 is not WIDTH 2 x HEIGHT 2");
  const std::string no_points =
      "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nDATA ascii\n1 2 3\n";
  EXPECT_REJECTED(no_points, "no POINTS line");
  EXPECT_REJECTED(header("x y", "4 4", "F F", "1 1", 1, 1, "ascii") + "1 2\n", "no 'z' field");
}

TEST(PcdBadInput, BadHeaderNumbers) {
  const std::string bad_width =
      "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1e3\nHEIGHT 1\nPOINTS 1000\n"
      "DATA ascii\n";
  EXPECT_REJECTED(bad_width, "bad WIDTH value '1e3'");
  EXPECT_REJECTED(header("x y z", "4 3 4", "F F F", "1 1 1", 1, 1, "ascii") + "1 2 3\n", "SIZE 3");
  EXPECT_REJECTED(header("x y z", "4 4 4", "F F Q", "1 1 1", 1, 1, "ascii") + "1 2 3\n",
                  "TYPE 'Q'");
  EXPECT_REJECTED(header("x y z", "4 4 4", "F F F", "1 0 1", 1, 1, "ascii") + "1 2 3\n", "COUNT 0");
}

TEST(PcdBadInput, BadAsciiTokens) {
  const std::string h = header("x y z ring", "4 4 4 2", "F F F U", "1 1 1 1", 1, 1, "ascii");
  EXPECT_REJECTED(h + "1 2 zz 4\n", "bad value 'zz' for field 'z'");
  EXPECT_REJECTED(h + "1 2 3 70000\n", "bad value '70000' for field 'ring'");
  EXPECT_REJECTED(h + "1 2 3\n", "3 values, the PCD header declares 4");
  EXPECT_REJECTED(h + "1 2 3 4 5\n", "5 values, the PCD header declares 4");
}

TEST(PcdBadInput, CorruptCompressedBody) {
  const std::string h = header("x y z", "4 4 4", "F F F", "1 1 1", 1, 1, "binary_compressed");
  std::string bad_stream = h;
  put<std::uint32_t>(bad_stream, 2);
  put<std::uint32_t>(bad_stream, 12);
  bad_stream += std::string("\x20\x05", 2);  // back-reference into nothing
  EXPECT_REJECTED(bad_stream, "LZF");
  std::string cut = h;
  put<std::uint32_t>(cut, 100);
  put<std::uint32_t>(cut, 12);
  cut += "abc";
  EXPECT_REJECTED(cut, "truncated: binary_compressed data is 100 bytes, body holds 3");
  EXPECT_REJECTED(h + "abc", "truncated");
  EXPECT_REJECTED(h, "no data after the PCD header");
}

TEST(PcdBadInput, ThroughReadCloudTheMessageNamesThePath) {
  TempDir dir;
  const std::string path = dir.file("short.pcd");
  std::ofstream(path, std::ios::binary) << xyz_binary(10, 4);
  try {
    read_cloud(path);
    FAIL() << "accepted a truncated file";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("body holds 4"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace waymark::io
