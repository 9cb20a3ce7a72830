// PLY codec: the real CloudCompare exports checked against PCL's reader and
// against the PCD copies of the same scans, round trips in every encoding
// (also read back by PCL), every scalar type, and malformed input.
#include <gtest/gtest.h>
#include <pcl/PCLPointCloud2.h>
#include <pcl/io/ply_io.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "cloud/formats.hpp"
#include "cloud/io.hpp"
#include "common/error.hpp"
#include "test_support.hpp"

namespace waymark::io {
namespace {

const std::array<std::string, 3> kEncodings{"ascii", "binary_little_endian", "binary_big_endian"};

// Hand-made PLY bodies: values in the given encoding.
class BodyWriter {
 public:
  explicit BodyWriter(const std::string& encoding)
      : ascii_(encoding == "ascii"), big_endian_(encoding == "binary_big_endian") {}

  template <typename T>
  BodyWriter& put(T value) {
    if (ascii_) {
      std::ostringstream text;
      text.precision(17);
      if constexpr (sizeof(T) == 1) {
        text << static_cast<int>(value);
      } else {
        text << value;
      }
      body_ += text.str() + " ";
      return *this;
    }
    std::array<char, sizeof(T)> raw;
    std::memcpy(raw.data(), &value, sizeof(T));
    if (big_endian_ != (std::endian::native == std::endian::big)) {
      std::reverse(raw.begin(), raw.end());
    }
    body_.append(raw.data(), raw.size());
    return *this;
  }

  BodyWriter& end_row() {
    if (ascii_) body_ += "\n";
    return *this;
  }

  const std::string& bytes() const { return body_; }

 private:
  bool ascii_;
  bool big_endian_;
  std::string body_;
};

std::string header(const std::string& encoding, const std::string& declarations) {
  return "ply\nformat " + encoding + " 1.0\ncomment made by test_ply\n" + declarations +
         "end_header\n";
}

// A little-endian file of n float x y z points at (i, 2i, 3i).
std::string small_binary_file(int n) {
  BodyWriter body("binary_little_endian");
  for (int i = 0; i < n; ++i) body.put(float(i)).put(float(2 * i)).put(float(3 * i));
  return header("binary_little_endian", "element vertex " + std::to_string(n) +
                                            "\nproperty float x\nproperty float y\n"
                                            "property float z\n") +
         body.bytes();
}

// A cloud carrying every optional field, with values at the edges of their
// ranges.
PointCloud every_field_cloud(bool eight_bit_colour) {
  PointCloud cloud;
  cloud.xyz = {{0.0f, 0.0f, 0.0f},
               {1.5f, -2.25f, 3.125f},
               {-40.123456f, 75.5f, 1e-7f},
               {1234.5678f, -0.001f, 9.75f}};
  cloud.enable(kIntensity | kRing | kTime | kRgb | kLabel | kInstance);
  cloud.intensity = {0.0f, 0.5f, 255.0f, 1e-3f};
  cloud.ring = {0, 31, 127, 65535};
  cloud.time = {0.0, 0.05, 1.0e9 + 0.123456789, -1.5};
  if (eight_bit_colour) {
    cloud.rgb = {{0, 0, 0}, {65535, 257, 514}, {255 * 257, 128 * 257, 0}, {257, 257, 257}};
  } else {
    cloud.rgb = {{0, 1, 2}, {65535, 1000, 40000}, {12345, 54321, 7}, {300, 600, 900}};
  }
  cloud.label = {0, 1, 40, 65535};
  cloud.instance = {7, 0, 65535, 3};
  return cloud;
}

void expect_same_fields(const PointCloud& expected, const PointCloud& actual) {
  ASSERT_EQ(actual.size(), expected.size());
  EXPECT_EQ(actual.fields, expected.fields);
  for (std::size_t i = 0; i < expected.size(); ++i) {
    EXPECT_EQ(actual.xyz[i], expected.xyz[i]) << "point " << i;
  }
  EXPECT_EQ(actual.intensity, expected.intensity);
  EXPECT_EQ(actual.ring, expected.ring);
  EXPECT_EQ(actual.time, expected.time);
  EXPECT_EQ(actual.rgb, expected.rgb);
  EXPECT_EQ(actual.label, expected.label);
  EXPECT_EQ(actual.instance, expected.instance);
}

std::string encode(const PointCloud& cloud, const std::string& encoding) {
  std::ostringstream out;
  encode_ply(out, cloud, encoding);
  return out.str();
}

ReadResult decode(const std::string& bytes, const ReadOptions& options = {}) {
  return decode_ply(bytes, "test.ply", options);
}

// ---------------------------------------------------------------------------
// Real data

struct RealScan {
  const char* file;
  std::size_t points;  // see the comment where the table is filled
};

// Point counts: the "element vertex" lines of the two files' headers, which
// agree with their body sizes (1116672 and 1105408 bytes at 16 bytes a
// point) and with POINTS in 251371071.pcd / 251370668.pcd.
constexpr std::array<RealScan, 2> kRealScans{{
    {"hdl32-pair/source.ply", 69792},
    {"hdl32-pair/target.ply", 69088},
}};

void check_against_pcl(const std::string& path, std::size_t expected_points) {
  const ReadResult ours = read_cloud(path);
  pcl::PointCloud<pcl::PointXYZ> theirs;
  ASSERT_EQ(pcl::io::loadPLYFile(path, theirs), 0) << path;

  EXPECT_EQ(ours.cloud.size(), expected_points);
  EXPECT_EQ(theirs.size(), expected_points);
  EXPECT_TRUE(ours.cloud.has_intensity());  // from scalar_intensity
  EXPECT_EQ(ours.cloud.meta.source_format, "ply");
  EXPECT_EQ(ours.cloud.origin, Vec3d::Zero());  // float coordinates stay as they are

  Vec3d lo = Vec3d::Constant(std::numeric_limits<double>::infinity());
  Vec3d hi = -lo;
  for (const pcl::PointXYZ& p : theirs) {
    lo = lo.cwiseMin(Vec3d(p.x, p.y, p.z));
    hi = hi.cwiseMax(Vec3d(p.x, p.y, p.z));
  }
  const Bounds bounds = ours.cloud.bounds();
  for (int axis = 0; axis < 3; ++axis) {
    EXPECT_EQ(bounds.min[axis], lo[axis]) << path << " axis " << axis;
    EXPECT_EQ(bounds.max[axis], hi[axis]) << path << " axis " << axis;
  }
  // A scan spans tens of metres; a misread stride would give garbage here.
  EXPECT_GT((hi - lo).minCoeff(), 5.0);
  EXPECT_LT((hi - lo).maxCoeff(), 200.0);
}

TEST(PlyRealData, CloudCompareScansMatchPcl) {
  for (const RealScan& scan : kRealScans) {
    WAYMARK_SHARED_FILE(path, scan.file);
    check_against_pcl(path.string(), scan.points);
  }
}

TEST(PlyRealData, SameScansAsThePcdCopies) {
  const std::array<std::pair<const char*, const char*>, 2> twins{{
      {"hdl32-pair/source.ply", "hdl32-pair/251371071.pcd"},
      {"hdl32-pair/target.ply", "hdl32-pair/251370668.pcd"},
  }};
  for (const auto& [ply_name, pcd_name] : twins) {
    WAYMARK_SHARED_FILE(ply_path, ply_name);
    WAYMARK_SHARED_FILE(pcd_path, pcd_name);
    const ReadResult from_ply = read_cloud(ply_path.string());
    // A reader error fails the test (it is no reason to skip).
    const ReadResult from_pcd = read_cloud(pcd_path.string());
    ASSERT_EQ(from_ply.cloud.size(), from_pcd.cloud.size()) << ply_name;
    for (std::size_t i = 0; i < from_ply.cloud.size(); ++i) {
      ASSERT_EQ(from_ply.cloud.position(i), from_pcd.cloud.position(i)) << ply_name << " " << i;
    }
    ASSERT_TRUE(from_pcd.cloud.has_intensity());
    EXPECT_EQ(from_ply.cloud.intensity, from_pcd.cloud.intensity) << ply_name;
  }
}

// ---------------------------------------------------------------------------
// Round trips

class PlyEncoding : public ::testing::TestWithParam<std::string> {};

TEST_P(PlyEncoding, RoundTripKeepsEveryField) {
  for (bool eight_bit : {true, false}) {
    const PointCloud cloud = every_field_cloud(eight_bit);
    const std::string bytes = encode(cloud, GetParam());
    EXPECT_NE(bytes.find("format " + GetParam() + " 1.0"), std::string::npos);
    EXPECT_NE(bytes.find(eight_bit ? "property uchar red" : "property ushort red"),
              std::string::npos);
    const ReadResult back = decode(bytes);
    EXPECT_EQ(back.cloud.origin, Vec3d::Zero());
    expect_same_fields(cloud, back.cloud);
  }
}

TEST_P(PlyEncoding, PclReadsWhatWeWrite) {
  const waymark::test::TempDir dir;
  const std::string path = dir.file("written.ply");
  const PointCloud cloud = every_field_cloud(true);
  write_cloud(path, cloud, WriteOptions{Format::kPly, GetParam(), 0.0});

  pcl::PointCloud<pcl::PointXYZ> theirs;
  ASSERT_EQ(pcl::io::loadPLYFile(path, theirs), 0);
  ASSERT_EQ(theirs.size(), cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    EXPECT_EQ(Vec3f(theirs[i].x, theirs[i].y, theirs[i].z), cloud.xyz[i]) << "point " << i;
  }
}

TEST_P(PlyEncoding, FarOriginIsWrittenAsAbsoluteDoubles) {
  PointCloud cloud;
  cloud.origin = {512345.678, 4123456.789, 123.25};  // UTM-like
  cloud.xyz = {{0.0f, 0.0f, 0.0f}, {10.5f, -20.25f, 1.0f}, {-300.125f, 400.0f, -2.5f}};
  cloud.enable(kIntensity);
  cloud.intensity = {1.0f, 2.0f, 3.0f};
  const std::string bytes = encode(cloud, GetParam());
  EXPECT_NE(bytes.find("property double x"), std::string::npos);

  const ReadResult back = decode(bytes);
  ASSERT_EQ(back.cloud.size(), cloud.size());
  // The reader keeps the doubles relative to an origin near the first point.
  EXPECT_LT((back.cloud.origin - cloud.position(0)).norm(), 1.0);
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    EXPECT_LT((back.cloud.position(i) - cloud.position(i)).norm(), 1e-4) << "point " << i;
  }

  const waymark::test::TempDir dir;
  const std::string path = dir.file("far.ply");
  write_cloud(path, cloud, WriteOptions{Format::kPly, GetParam(), 0.0});
  // PCL keeps double coordinates as FLOAT64 fields (a PointXYZ would not
  // map them), so check the raw blob.
  pcl::PCLPointCloud2 theirs;
  ASSERT_EQ(pcl::io::loadPLYFile(path, theirs), 0);
  ASSERT_EQ(std::size_t{theirs.width} * theirs.height, cloud.size());
  const auto x_field = std::find_if(theirs.fields.begin(), theirs.fields.end(),
                                    [](const pcl::PCLPointField& f) { return f.name == "x"; });
  ASSERT_NE(x_field, theirs.fields.end());
  ASSERT_EQ(x_field->datatype, pcl::PCLPointField::FLOAT64);
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    double x = 0.0;
    std::memcpy(&x, theirs.data.data() + i * theirs.point_step + x_field->offset, sizeof(x));
    EXPECT_EQ(x, cloud.position(i).x()) << "point " << i;
  }
}

INSTANTIATE_TEST_SUITE_P(AllEncodings, PlyEncoding, ::testing::ValuesIn(kEncodings));

TEST(PlyWriter, EmptyEncodingIsBinaryLittleEndian) {
  const std::string bytes = encode(every_field_cloud(true), "");
  EXPECT_NE(bytes.find("format binary_little_endian 1.0"), std::string::npos);
  EXPECT_EQ(decode(bytes).cloud.size(), 4u);
}

TEST(PlyWriter, UnknownEncodingIsRefused) {
  EXPECT_THROW(encode(every_field_cloud(true), "binary"), InputError);
}

TEST(PlyWriter, EmptyCloudReadsBackEmpty) {
  const ReadResult back = decode(encode(PointCloud{}, "ascii"));
  EXPECT_TRUE(back.cloud.empty());
}

// ---------------------------------------------------------------------------
// Every scalar type, and elements before and after the vertices

// A "camera" element with a list before the vertices and a "face" element
// after them; the vertex element uses all eight scalar types.
std::string every_type_file(const std::string& encoding) {
  const std::string declarations =
      "element camera 2\n"
      "property uchar id\n"
      "property list uint8 double params\n"
      "element vertex 3\n"
      "property float32 x\n"
      "property float y\n"
      "property float64 z\n"
      "property char junk\n"
      "property uint8 label\n"
      "property short ring\n"
      "property ushort instance\n"
      "property int32 t\n"
      "property uint reflectance\n"
      "property uchar red\n"
      "property uchar green\n"
      "property uchar blue\n"
      "property list uchar int vertex_indices\n"
      "element face 2\n"
      "property list uchar int vertex_indices\n"
      "property float quality\n";
  BodyWriter body(encoding);
  body.put(std::uint8_t{1}).put(std::uint8_t{2}).put(0.5).put(1.5).end_row();
  body.put(std::uint8_t{2}).put(std::uint8_t{0}).end_row();
  for (int i = 0; i < 3; ++i) {
    body.put(float(i) + 0.5f).put(float(-i)).put(100.0 + i).put(std::int8_t(-100));
    body.put(std::uint8_t(250 + i)).put(std::int16_t(30000 + i)).put(std::uint16_t(65530 + i));
    body.put(std::int32_t(1000000 + i)).put(std::uint32_t(4000000000u + i));
    body.put(std::uint8_t(255)).put(std::uint8_t(i)).put(std::uint8_t(128));
    body.put(std::uint8_t(i));  // a list in a vertex row: i items
    for (int k = 0; k < i; ++k) body.put(std::int32_t(k));
    body.end_row();
  }
  body.put(std::uint8_t{3}).put(0).put(1).put(2).put(0.25f).end_row();
  body.put(std::uint8_t{4}).put(0).put(1).put(2).put(3).put(0.75f).end_row();
  return header(encoding, declarations) + body.bytes();
}

TEST_P(PlyEncoding, EveryScalarTypeAndSurroundingElements) {
  const ReadResult result = decode(every_type_file(GetParam()));
  const PointCloud& c = result.cloud;
  ASSERT_EQ(c.size(), 3u);
  ASSERT_EQ(c.fields, kIntensity | kRing | kTime | kRgb | kLabel | kInstance);
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(c.position(i), Vec3d(i + 0.5, -double(i), 100.0 + i));
    EXPECT_EQ(c.label[i], 250 + i);
    EXPECT_EQ(c.ring[i], 30000 + i);
    EXPECT_EQ(c.instance[i], 65530 + i);
    EXPECT_EQ(c.time[i], 1000000.0 + i);
    EXPECT_EQ(c.intensity[i], float(4000000000.0 + i));
    EXPECT_EQ(c.rgb[i], (std::array<std::uint16_t, 3>{65535, std::uint16_t(257 * i), 128 * 257}));
  }
}

TEST(PlyReader, DoubleCoordinatesFarFromZeroGetAnOrigin) {
  BodyWriter body("binary_big_endian");
  body.put(6378137.123).put(-1.25).put(4000000.5);
  body.put(6378138.623).put(-0.25).put(4000001.0);
  const ReadResult r = decode(header("binary_big_endian",
                                     "element vertex 2\nproperty double x\nproperty double y\n"
                                     "property double z\n") +
                              body.bytes());
  ASSERT_EQ(r.cloud.size(), 2u);
  EXPECT_NE(r.cloud.origin, Vec3d::Zero());
  EXPECT_NEAR(r.cloud.position(0).x(), 6378137.123, 1e-6);
  EXPECT_NEAR(r.cloud.position(1).x(), 6378138.623, 1e-6);
  EXPECT_NEAR(r.cloud.position(1).z(), 4000001.0, 1e-6);
}

TEST(PlyReader, CrLfHeaderAndEmptyVertexElement) {
  const std::string bytes =
      "ply\r\nformat ascii 1.0\r\nelement vertex 0\r\nproperty float x\r\nproperty float y\r\n"
      "property float z\r\nend_header\r\n";
  EXPECT_TRUE(decode(bytes).cloud.empty());
}

// ---------------------------------------------------------------------------
// Bad input: every refusal is an InputError naming the source.

void expect_refused(const std::string& bytes, const std::string& fragment,
                    const ReadOptions& options = {}) {
  try {
    decode_ply(bytes, "bad.ply", options);
    ADD_FAILURE() << "accepted input that should fail with '" << fragment << "'";
  } catch (const InputError& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("bad.ply"), std::string::npos) << message;
    EXPECT_NE(message.find(fragment), std::string::npos) << message;
    EXPECT_EQ(message.find('\n'), std::string::npos) << message;
  }
}

const std::string kXyzFloat = "property float x\nproperty float y\nproperty float z\n";

TEST(PlyBadInput, EmptyFile) {
  expect_refused("", "empty");
}

TEST(PlyBadInput, WrongMagic) {
  expect_refused("plz\nformat ascii 1.0\nend_header\n", "not a PLY");
}

TEST(PlyBadInput, MissingEndHeader) {
  expect_refused("ply\nformat ascii 1.0\nelement vertex 1\n" + kXyzFloat + "1 2 3\n",
                 "end_header line missing");
  expect_refused("ply\nformat ascii 1.0\nelement vertex 1\n" + kXyzFloat, "no end_header");
}

TEST(PlyBadInput, TruncatedBinary) {
  const std::string whole = small_binary_file(10);
  expect_refused(whole.substr(0, whole.size() - 6), "header promises 10 vertices");
}

TEST(PlyBadInput, TruncatedAscii) {
  // Short rows: the up-front size check already sees there is no room.
  expect_refused(header("ascii", "element vertex 3\n" + kXyzFloat) + "1 2 3\n4 5 6\n",
                 "header promises 3 vertices, body holds at most 2");
  // Long rows: the data runs out while reading.
  expect_refused(header("ascii", "element vertex 3\n" + kXyzFloat) +
                     "1.000000 2.000000 3.000000\n4.000000 5.000000 6.000000\n",
                 "header promises 3 vertices, body holds 2");
}

TEST(PlyBadInput, ListLengthOverrun) {
  BodyWriter body("binary_little_endian");
  body.put(1.0f).put(2.0f).put(3.0f);
  body.put(std::uint8_t{200}).put(std::int32_t{0}).put(std::int32_t{1});  // 2 of 200 items
  expect_refused(header("binary_little_endian", "element vertex 1\n" + kXyzFloat +
                                                    "element face 1\n"
                                                    "property list uchar int vertex_indices\n") +
                     body.bytes(),
                 "list property 'vertex_indices' of face 0 holds 200 items");
}

TEST(PlyBadInput, HugeVertexCount) {
  for (const std::string count : {"18446744073709551615", "4611686018427387904", "1000000"}) {
    const std::string declarations = "element vertex " + count + "\n" + kXyzFloat;
    expect_refused(header("binary_little_endian", declarations) + "0123456789ab", "truncated");
    expect_refused(header("ascii", declarations) + "1 2 3\n", "truncated");
  }
  expect_refused(header("ascii", "element vertex 99999999999999999999999\n" + kXyzFloat),
                 "element count");
}

TEST(PlyBadInput, HugeCountOfPropertylessElementIsHarmless) {
  // Rows with no properties hold no bytes, so any count is consistent.
  const std::string bytes = header("ascii",
                                   "element nothing 18446744073709551615\n"
                                   "element vertex 1\n" +
                                       kXyzFloat) +
                            "1 2 3\n";
  EXPECT_EQ(decode(bytes).cloud.size(), 1u);
}

TEST(PlyBadInput, NanPointIsRefusedOrDropped) {
  for (const std::string& encoding : kEncodings) {
    BodyWriter body(encoding);
    const float nan = std::numeric_limits<float>::quiet_NaN();
    body.put(1.0f).put(2.0f).put(3.0f).end_row();
    body.put(4.0f).put(5.0f).put(6.0f).end_row();
    body.put(7.0f).put(nan).put(9.0f).end_row();
    body.put(10.0f).put(11.0f).put(12.0f).end_row();
    const std::string bytes = header(encoding, "element vertex 4\n" + kXyzFloat) + body.bytes();
    expect_refused(bytes, "vertex 2 has a NaN or infinite coordinate");

    ReadOptions drop;
    drop.drop_invalid = true;
    const ReadResult r = decode_ply(bytes, "bad.ply", drop);
    EXPECT_EQ(r.dropped_invalid, 1u) << encoding;
    ASSERT_EQ(r.cloud.size(), 3u) << encoding;
    EXPECT_EQ(r.cloud.xyz[2], Vec3f(10, 11, 12)) << encoding;
  }
}

TEST(PlyBadInput, HeaderProblems) {
  expect_refused(header("ascii", "element vertex 1\nproperty int64 x\n"), "unknown property type");
  expect_refused(header("binary_middle_endian", ""), "unknown encoding");
  expect_refused("ply\nelement vertex 0\n" + kXyzFloat + "end_header\n", "no format line");
  expect_refused(header("ascii", "property float x\n"), "property before any element");
  expect_refused(header("ascii", "element face 0\nproperty list uchar int v\n"),
                 "no 'vertex' element");
  expect_refused(header("ascii", "element vertex 0\nproperty float x\nproperty float y\n"),
                 "no 'z' property");
  expect_refused(header("ascii",
                        "element vertex 0\nproperty int x\nproperty int y\n"
                        "property int z\n"),
                 "expected float or double");
  expect_refused(header("ascii", "element vertex 0\nproperty list float int x\n"), "integer type");
  expect_refused(header("ascii", "bogus line\n"), "unknown keyword");
}

TEST(PlyBadInput, BadAscii) {
  const std::string declarations = "element vertex 2\n" + kXyzFloat + "property uchar label\n";
  expect_refused(header("ascii", declarations) + "1 2 3 4\n5 6 abc 7\n",
                 "bad ascii value 'abc' for property 'z' of vertex 1");
  expect_refused(header("ascii", declarations) + "1 2 3 4\n5 6 7 256\n", "bad ascii value '256'");
  expect_refused(header("ascii", declarations) + "1 2 3 4\n5 6 7 1.5\n", "bad ascii value '1.5'");
  expect_refused(header("ascii", declarations) + "1 2 3 4 9\n5 6 7 8\n",
                 "extra value '9' at the end of vertex 0");
  expect_refused(header("ascii", declarations) + "1 2 3\n4 5 6 7 8\n", "at the end of vertex 0");
}

// Fuzz-style: every prefix and many single-byte corruptions of a file with
// lists either decode or fail with InputError, and nothing else.
TEST(PlyBadInput, CorruptionsFailCleanly) {
  for (const std::string& encoding : kEncodings) {
    const std::string good = every_type_file(encoding);
    std::size_t refused = 0;
    for (std::size_t cut = 0; cut < good.size(); ++cut) {
      try {
        decode(good.substr(0, cut));
      } catch (const InputError&) {
        ++refused;
      }
    }
    EXPECT_GT(refused, good.size() / 2) << encoding;  // most prefixes are truncated files
    for (std::size_t at = 0; at < good.size(); ++at) {
      for (char replacement : {'\0', '\xff', '9', ' '}) {
        std::string bad = good;
        bad[at] = replacement;
        try {
          decode(bad);
        } catch (const InputError&) {
        }
      }
    }
  }
}

}  // namespace
}  // namespace waymark::io
