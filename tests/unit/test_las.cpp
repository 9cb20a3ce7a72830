// LAS reader and writer: the real airborne files, synthetic files built byte
// by byte here, round trips through LasWriter, an independent Python reader
// (tests/tools/las_check.py) and malformed input.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "cloud/formats.hpp"
#include "cloud/io.hpp"
#include "cloud/las.hpp"
#include "common/error.hpp"
#include "test_support.hpp"

namespace waymark::io {
namespace {

using test::TempDir;

// ------------------------------------------------------------- helpers

template <typename T>
void put(std::string& bytes, std::size_t at, T value) {
  std::memcpy(bytes.data() + at, &value, sizeof(T));
}

template <typename T>
T get(const std::string& bytes, std::size_t at) {
  T v;
  std::memcpy(&v, bytes.data() + at, sizeof(T));
  return v;
}

// Runs `action`, expecting an InputError whose message names `source` and
// contains `fragment`.
template <typename Action>
void expect_input_error(Action&& action, const std::string& source, const std::string& fragment) {
  try {
    action();
    ADD_FAILURE() << "expected InputError containing '" << fragment << "'";
  } catch (const InputError& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find(source), std::string::npos) << message;
    EXPECT_NE(message.find(fragment), std::string::npos) << message;
    EXPECT_EQ(message.find('\n'), std::string::npos) << "multi-line message: " << message;
  }
}

// The bbox computed from the decoded points equals the header's to within
// half a quantum (both describe the same integers).
void expect_bbox_matches_header(const PointCloud& cloud, const LasHeader& header) {
  const Bounds b = cloud.bounds();
  ASSERT_FALSE(b.empty);
  for (int a = 0; a < 3; ++a) {
    EXPECT_NEAR(b.min[a], header.min[a], header.scale[a] / 2) << "axis " << a;
    EXPECT_NEAR(b.max[a], header.max[a], header.scale[a] / 2) << "axis " << a;
  }
}

// The integer coordinates stored in record i of a LAS file.
std::array<std::int32_t, 3> raw_xyz(const std::string& bytes, const LasHeader& h, std::size_t i) {
  const std::size_t at = h.point_data_offset + i * h.point_record_length;
  return {get<std::int32_t>(bytes, at), get<std::int32_t>(bytes, at + 4),
          get<std::int32_t>(bytes, at + 8)};
}

// Number of points whose decoded position does not re-quantise to exactly
// the integers stored in the file.
std::size_t count_requantise_mismatches(const PointCloud& cloud, const std::string& bytes,
                                        const LasHeader& h) {
  std::size_t mismatches = 0;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const Vec3d p = cloud.position(i);
    const auto raw = raw_xyz(bytes, h, i);
    for (int a = 0; a < 3; ++a) {
      const double q = std::round((p[a] - h.offset[a]) / h.scale[a]);
      if (q != raw[a]) ++mismatches;
    }
  }
  return mismatches;
}

struct ReadBack {
  std::string bytes;
  LasHeader header;
  PointCloud cloud;
};

ReadBack read_back(const std::string& path) {
  ReadBack r;
  r.bytes = read_file_bytes(path);
  r.header = parse_las_header(r.bytes, path);
  r.cloud = read_cloud(path).cloud;
  return r;
}

// A georeferenced test cloud far from (0,0,0), with every LAS field.
PointCloud make_cloud(std::size_t n, const Vec3d& origin, unsigned seed) {
  PointCloud c;
  c.origin = origin;
  c.enable(kIntensity | kTime | kRgb | kLabel);
  c.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const float t = static_cast<float>(i + seed);
    c.xyz[i] = Vec3f(std::sin(t) * 200.0f, std::cos(t * 1.3f) * 150.0f, std::sin(t * 0.7f) * 20.0f);
    c.intensity[i] = static_cast<float>((i * 37 + seed) % 65536);
    c.time[i] = 1.0e9 + 0.001 * static_cast<double>(i) + seed;
    c.rgb[i] = {static_cast<std::uint16_t>(i * 13 % 65536), static_cast<std::uint16_t>(seed),
                static_cast<std::uint16_t>(65535 - i)};
    c.label[i] = static_cast<std::uint16_t>((i + seed) % 20);
  }
  return c;
}

const char* const kTestWkt =
    "PROJCS[\"WGS 84 / UTM zone 32N\",GEOGCS[\"WGS 84\",DATUM[\"WGS_1984\",SPHEROID[\"WGS "
    "84\",6378137,298.257223563]],PRIMEM[\"Greenwich\",0],UNIT[\"degree\",0.0174532925199433]],"
    "PROJECTION[\"Transverse_Mercator\"],PARAMETER[\"central_meridian\",9],UNIT[\"metre\",1],"
    "AUTHORITY[\"EPSG\",\"32632\"]]";

// ---------------------------------------------- the real airborne files

void check_airborne(const std::filesystem::path& path, std::size_t expected_points) {
  const ReadBack r = read_back(path.string());
  EXPECT_EQ(r.cloud.size(), expected_points);
  EXPECT_EQ(r.header.point_count, expected_points);
  EXPECT_EQ(r.cloud.meta.source_format, "las");
  EXPECT_EQ(r.cloud.meta.las_point_format, 3);
  EXPECT_EQ(r.cloud.meta.las_scale, r.header.scale);
  EXPECT_EQ(r.cloud.field_names(), (std::vector<std::string>{"x", "y", "z", "intensity", "time",
                                                             "red", "green", "blue", "label"}));
  expect_bbox_matches_header(r.cloud, r.header);
  // 0.01 ft data comes back on the file's quantum, point for point.
  EXPECT_EQ(count_requantise_mismatches(r.cloud, r.bytes, r.header), 0u);
}

TEST(LasRead, AutzenTrim) {
  WAYMARK_SHARED_FILE(path, "airborne/autzen_trim.las");
  check_airborne(path, 110000);
  const PointCloud cloud = read_cloud(path.string()).cloud;
  // First record, dumped with Python struct ('<3iHBBbBHdHHH') from the raw
  // bytes: X 63717798, Y 84939395, Z 41119 at scale 0.01, intensity 4,
  // class 1, GPS time 245379.39843682514, RGB 84 102 93.
  const Vec3d first = cloud.position(0);
  EXPECT_NEAR(first.x(), 637177.98, 0.005);
  EXPECT_NEAR(first.y(), 849393.95, 0.005);
  EXPECT_NEAR(first.z(), 411.19, 0.005);
  EXPECT_EQ(cloud.intensity[0], 4.0f);
  EXPECT_EQ(cloud.label[0], 1);
  EXPECT_DOUBLE_EQ(cloud.time[0], 245379.39843682514);
  EXPECT_EQ(cloud.rgb[0], (std::array<std::uint16_t, 3>{84, 102, 93}));
  // Class histogram from the same Python dump: 83,893 class 1, 26,107 class 2.
  std::size_t unclassified = 0, ground = 0;
  for (const auto label : cloud.label) {
    unclassified += label == 1;
    ground += label == 2;
  }
  EXPECT_EQ(unclassified, 83893u);
  EXPECT_EQ(ground, 26107u);
  // CRS: the file carries both an OGC WKT VLR and GeoTIFF keys (NAD83 HARN
  // Lambert, US feet: unit code 9002, false easting 1312335.958005249).
  EXPECT_NE(cloud.meta.crs_wkt.find("NAD_1983_HARN_Lambert_Conformal_Conic"), std::string::npos);
  ASSERT_FALSE(cloud.meta.crs_wkt.empty());
  EXPECT_EQ(cloud.meta.crs_wkt.back(), ']');  // no trailing NUL kept
  const std::string& keys = cloud.meta.crs_geokeys;
  EXPECT_NE(keys.find("GTModelTypeGeoKey=1"), std::string::npos) << keys;
  EXPECT_NE(keys.find("ProjLinearUnitsGeoKey=9002"), std::string::npos) << keys;
  EXPECT_NE(keys.find("ProjFalseOriginEastingGeoKey=1312335.958005249"), std::string::npos) << keys;
  EXPECT_NE(keys.find("GTCitationGeoKey=\"NAD_1983_HARN_Lambert_Conformal_Conic\""),
            std::string::npos)
      << keys;
}

TEST(LasRead, AutzenThin) {
  WAYMARK_SHARED_FILE(path, "airborne/autzen-thin.las");
  check_airborne(path, 10653);
}

TEST(LasRead, Simple) {
  WAYMARK_SHARED_FILE(path, "airborne/simple.las");
  check_airborne(path, 1065);
}

TEST(LasRead, WithColor) {
  WAYMARK_SHARED_FILE(path, "airborne/1.2-with-color.las");
  check_airborne(path, 1065);
  const PointCloud cloud = read_cloud(path.string()).cloud;
  // Last record (index 1064), dumped with Python struct from the raw bytes:
  // X 63734285 Y 85324032 Z 42392, intensity 116, RGB 138 107 136.
  const Vec3d last = cloud.position(1064);
  EXPECT_NEAR(last.x(), 637342.85, 0.005);
  EXPECT_NEAR(last.y(), 853240.32, 0.005);
  EXPECT_NEAR(last.z(), 423.92, 0.005);
  EXPECT_EQ(cloud.intensity[1064], 116.0f);
  EXPECT_EQ(cloud.rgb[1064], (std::array<std::uint16_t, 3>{138, 107, 136}));
}

TEST(LasRead, RefusesLazClearly) {
  WAYMARK_SHARED_FILE(simple_laz, "airborne/simple.laz");
  WAYMARK_SHARED_FILE(trim_laz, "airborne/autzen_trim.laz");
  // Through read_cloud the extension already decides.
  expect_input_error([&] { read_cloud(simple_laz.string()); }, simple_laz.string(), "LAZ");
  expect_input_error([&] { read_cloud(trim_laz.string()); }, trim_laz.string(), "LAZ");
  // Forced through the LAS decoder, the format byte's compression bit does.
  const std::string bytes = read_file_bytes(trim_laz.string());
  EXPECT_TRUE(parse_las_header(bytes, "autzen_trim.laz").compressed);
  expect_input_error([&] { decode_cloud(bytes, Format::kLas, "autzen_trim.laz"); },
                     "autzen_trim.laz", "compressed");
}

TEST(LasRead, HeaderOnlyFromPath) {
  WAYMARK_SHARED_FILE(path, "airborne/autzen_trim.las");
  const LasHeader h = read_las_header(path.string());
  EXPECT_EQ(h.version_major, 1);
  EXPECT_EQ(h.version_minor, 2);
  EXPECT_EQ(h.point_format, 3);
  EXPECT_EQ(h.point_record_length, 34);
  EXPECT_EQ(h.point_count, 110000u);
  EXPECT_EQ(h.vlr_count, 5u);
  EXPECT_EQ(h.system_id, "PDAL");
  EXPECT_FALSE(h.compressed);
}

// --------------------------------- synthetic files built byte by byte

struct RawPoint {
  std::int32_t x, y, z;
  std::uint16_t intensity;
  std::uint8_t class_byte;
  double time;
  std::array<std::uint16_t, 3> rgb;
};

const std::vector<RawPoint> kRawPoints = {
    {100, -200, 300, 7, 2, 12.5, {1, 2, 3}},
    {-2000000, 1500000, 0, 65535, 0x80 | 6, -1.0, {65535, 0, 300}},
    {5, 6, 7, 0, 17, 1e9, {9, 8, 7}},
};

// Assembles a LAS file per the 1.4 specification's tables, independent of
// LasWriter. Bytes of fields not set here (and extra bytes) hold 0xAB so a
// reader looking in the wrong place sees garbage.
std::string build_las(int minor, int format, std::size_t record_length,
                      const std::vector<RawPoint>& points, const std::string& wkt_evlr = "") {
  const std::size_t header_size = minor >= 4 ? 375 : minor == 3 ? 235 : 227;
  std::string b(header_size, '\0');
  std::memcpy(b.data(), "LASF", 4);
  b[24] = 1;
  b[25] = static_cast<char>(minor);
  put<std::uint16_t>(b, 94, static_cast<std::uint16_t>(header_size));
  put<std::uint32_t>(b, 96, static_cast<std::uint32_t>(header_size));
  b[104] = static_cast<char>(format);
  put<std::uint16_t>(b, 105, static_cast<std::uint16_t>(record_length));
  put<std::uint32_t>(b, 107, minor >= 4 ? 0u : static_cast<std::uint32_t>(points.size()));
  const double scale[3] = {0.01, 0.01, 0.001};
  const double offset[3] = {1000.0, 2000.0, -5.0};
  for (int a = 0; a < 3; ++a) {
    put<double>(b, 131 + 8 * a, scale[a]);
    put<double>(b, 155 + 8 * a, offset[a]);
  }
  if (minor >= 4) put<std::uint64_t>(b, 247, points.size());
  const bool extended = format >= 6;
  const bool has_time = extended || format == 1 || format == 3;
  const std::size_t time_at = extended ? 22 : 20;
  const std::size_t rgb_at = extended ? 30 : format == 2 ? 20 : 28;
  const bool has_rgb = format == 2 || format == 3 || format == 7 || format == 8;
  for (const RawPoint& p : points) {
    std::string rec(record_length, static_cast<char>(0xAB));
    put<std::int32_t>(rec, 0, p.x);
    put<std::int32_t>(rec, 4, p.y);
    put<std::int32_t>(rec, 8, p.z);
    put<std::uint16_t>(rec, 12, p.intensity);
    rec[extended ? 16 : 15] = static_cast<char>(p.class_byte);
    if (has_time) put<double>(rec, time_at, p.time);
    if (has_rgb) {
      for (int c = 0; c < 3; ++c) put<std::uint16_t>(rec, rgb_at + 2 * c, p.rgb[c]);
    }
    b += rec;
  }
  if (!wkt_evlr.empty()) {
    put<std::uint64_t>(b, 235, b.size());
    put<std::uint32_t>(b, 243, 1);
    std::string evlr(60, '\0');
    std::memcpy(evlr.data() + 2, "LASF_Projection", 15);
    put<std::uint16_t>(evlr, 18, 2112);
    put<std::uint64_t>(evlr, 20, wkt_evlr.size() + 1);
    b += evlr + wkt_evlr + '\0';
  }
  return b;
}

void expect_raw_points(const PointCloud& cloud, int format) {
  ASSERT_EQ(cloud.size(), kRawPoints.size());
  const bool extended = format >= 6;
  for (std::size_t i = 0; i < kRawPoints.size(); ++i) {
    const RawPoint& p = kRawPoints[i];
    const Vec3d pos = cloud.position(i);
    EXPECT_NEAR(pos.x(), p.x * 0.01 + 1000.0, 0.005) << i;
    EXPECT_NEAR(pos.y(), p.y * 0.01 + 2000.0, 0.005) << i;
    EXPECT_NEAR(pos.z(), p.z * 0.001 - 5.0, 0.0005) << i;
    EXPECT_EQ(cloud.intensity[i], p.intensity) << i;
    // Formats 0-5 keep flags in the top 3 bits of the class byte.
    EXPECT_EQ(cloud.label[i], extended ? p.class_byte : (p.class_byte & 0x1F)) << i;
    if (cloud.has_time()) {
      EXPECT_EQ(cloud.time[i], p.time) << i;
    }
    if (cloud.has_rgb()) {
      EXPECT_EQ(cloud.rgb[i], p.rgb) << i;
    }
  }
}

TEST(LasRead, EveryPointFormatWithExtraBytes) {
  struct Case {
    int minor, format;
    std::size_t length;
    bool time, rgb;
  };
  const Case cases[] = {{2, 0, 20, false, false}, {2, 1, 31, true, false}, {3, 2, 26, false, true},
                        {3, 3, 40, true, true},   {4, 6, 30, true, false}, {4, 7, 44, true, true},
                        {4, 8, 38, true, true},   {4, 8, 50, true, true}};
  for (const Case& c : cases) {
    SCOPED_TRACE("LAS 1." + std::to_string(c.minor) + " format " + std::to_string(c.format) +
                 " record " + std::to_string(c.length));
    const std::string bytes = build_las(c.minor, c.format, c.length, kRawPoints);
    const PointCloud cloud = decode_cloud(bytes, Format::kLas, "synthetic.las").cloud;
    EXPECT_EQ(cloud.meta.las_point_format, c.format);
    EXPECT_EQ(cloud.has_time(), c.time);
    EXPECT_EQ(cloud.has_rgb(), c.rgb);
    expect_raw_points(cloud, c.format);
  }
}

TEST(LasRead, ExtremeIntegersDoNotOverflow) {
  const std::vector<RawPoint> extremes = {{std::numeric_limits<std::int32_t>::min(),
                                           0,
                                           std::numeric_limits<std::int32_t>::max(),
                                           0,
                                           0,
                                           0.0,
                                           {}},
                                          {std::numeric_limits<std::int32_t>::max(),
                                           0,
                                           std::numeric_limits<std::int32_t>::min(),
                                           0,
                                           0,
                                           0.0,
                                           {}}};
  const PointCloud cloud =
      decode_cloud(build_las(2, 0, 20, extremes), Format::kLas, "extremes.las").cloud;
  ASSERT_EQ(cloud.size(), 2u);
  // 2^32 steps of 1 cm span 43,000 km: floats around the middle resolve ~2 m.
  EXPECT_NEAR(cloud.position(0).x(), -2147483648.0 * 0.01 + 1000.0, 2.0);
  EXPECT_NEAR(cloud.position(1).x(), 2147483647.0 * 0.01 + 1000.0, 2.0);
  EXPECT_NEAR(cloud.position(0).z(), 2147483647.0 * 0.001 - 5.0, 0.2);
}

TEST(LasRead, Las14CountAndWktFromExtendedVlr) {
  const std::string bytes = build_las(4, 6, 30, kRawPoints, kTestWkt);
  const LasHeader h = parse_las_header(bytes, "evlr.las");
  EXPECT_EQ(h.legacy_point_count, 0u);  // 1.4 formats 6-10 leave it zero
  EXPECT_EQ(h.point_count, kRawPoints.size());
  EXPECT_EQ(h.evlr_count, 1u);
  const auto vlrs = parse_las_vlrs(bytes, h, "evlr.las");
  ASSERT_EQ(vlrs.size(), 1u);
  EXPECT_TRUE(vlrs[0].extended);
  const PointCloud cloud = decode_cloud(bytes, Format::kLas, "evlr.las").cloud;
  EXPECT_EQ(cloud.meta.crs_wkt, kTestWkt);
  expect_raw_points(cloud, 6);
}

TEST(LasRead, GeoKeysRenderedAsText) {
  // A 1.2 file whose only VLRs are a GeoKeyDirectory (with one inline key,
  // one double and one ascii key) plus their parameter records.
  std::string bytes = build_las(2, 0, 20, {});
  const auto add_vlr = [&](std::uint16_t id, const std::string& payload) {
    std::string vlr(54, '\0');
    std::memcpy(vlr.data() + 2, "LASF_Projection", 15);
    put<std::uint16_t>(vlr, 18, id);
    put<std::uint16_t>(vlr, 20, static_cast<std::uint16_t>(payload.size()));
    bytes += vlr + payload;
  };
  const std::uint16_t directory[] = {1,    1,     0, 3, 3072, 0,     1, 26910,
                                     3082, 34736, 1, 0, 1026, 34737, 6, 0};
  const double false_easting = 500000.5;
  add_vlr(34735, std::string(reinterpret_cast<const char*>(directory), sizeof(directory)));
  add_vlr(34736, std::string(reinterpret_cast<const char*>(&false_easting), sizeof(double)));
  add_vlr(34737, "UTM10|");
  put<std::uint32_t>(bytes, 96, static_cast<std::uint32_t>(bytes.size()));
  put<std::uint32_t>(bytes, 100, 3);
  const PointCloud cloud = decode_cloud(bytes, Format::kLas, "geokeys.las").cloud;
  EXPECT_TRUE(cloud.empty());
  EXPECT_EQ(cloud.meta.crs_geokeys,
            "ProjectedCSTypeGeoKey=26910; ProjFalseEastingGeoKey=500000.5; "
            "GTCitationGeoKey=\"UTM10\"");
}

// ----------------------------------------------------------- LasWriter

TEST(LasWriter, RoundTripInTwoChunks) {
  TempDir dir;
  const std::string path = dir.file("map.las");
  // Two chunks with different origins, as a map export streams tiles.
  const PointCloud a = make_cloud(700, {512345.25, 5403210.5, 80.0}, 1);
  const PointCloud b = make_cloud(500, {512600.0, 5403000.0, 95.0}, 2);
  LasWriterOptions options;
  options.crs_wkt = kTestWkt;
  LasWriter writer;
  writer.open(path, options);
  writer.write(a);
  writer.write(b);
  EXPECT_EQ(writer.points_written(), 1200u);
  writer.finish();

  const ReadBack r = read_back(path);
  EXPECT_EQ(r.header.version_minor, 4);
  EXPECT_EQ(r.header.point_format, 7);  // RGB present
  EXPECT_EQ(r.header.point_record_length, 36);
  EXPECT_EQ(r.header.point_count, 1200u);
  EXPECT_EQ(r.header.legacy_point_count, 0u);
  EXPECT_TRUE(r.header.wkt_crs());
  EXPECT_EQ(r.cloud.meta.crs_wkt, kTestWkt);
  ASSERT_EQ(r.cloud.size(), 1200u);

  // Half of the 1 mm quantum, plus float rounding of positions a few hundred
  // metres from the origin (half an ulp at 512 m is 3e-5 m).
  const double tolerance = 0.0005 + 3.1e-5;
  std::size_t i = 0;
  for (const PointCloud* chunk : {&a, &b}) {
    for (std::size_t k = 0; k < chunk->size(); ++k, ++i) {
      ASSERT_LE((r.cloud.position(i) - chunk->position(k)).cwiseAbs().maxCoeff(), tolerance) << i;
      ASSERT_EQ(r.cloud.intensity[i], chunk->intensity[k]) << i;
      ASSERT_EQ(r.cloud.time[i], chunk->time[k]) << i;
      ASSERT_EQ(r.cloud.rgb[i], chunk->rgb[k]) << i;
      ASSERT_EQ(r.cloud.label[i], chunk->label[k]) << i;
    }
  }
  // The header's bbox is that of the written points.
  const Bounds ba = a.bounds(), bb = b.bounds();
  for (int axis = 0; axis < 3; ++axis) {
    EXPECT_NEAR(r.header.min[axis], std::min(ba.min[axis], bb.min[axis]), tolerance);
    EXPECT_NEAR(r.header.max[axis], std::max(ba.max[axis], bb.max[axis]), tolerance);
  }
  expect_bbox_matches_header(r.cloud, r.header);
}

TEST(LasWriter, WritesFromTheStreamPositionAndRanges) {
  const PointCloud cloud = make_cloud(300, {100.0, 200.0, 0.0}, 3);
  std::ostringstream out;
  out << "PREFIX";  // the LAS starts where the stream stands
  LasWriter writer;
  writer.open(out, {}, "stream");
  writer.write(cloud, 0, 120);
  writer.write(cloud, 120, 180);
  writer.finish();
  const std::string all = out.str();
  ASSERT_EQ(all.substr(0, 6), "PREFIX");
  const PointCloud back = decode_cloud(all.substr(6), Format::kLas, "stream").cloud;
  ASSERT_EQ(back.size(), cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    ASSERT_LE((back.position(i) - cloud.position(i)).cwiseAbs().maxCoeff(), 0.0005 + 3.1e-5) << i;
  }
  EXPECT_EQ(writer.header().point_count, 300u);
}

TEST(LasWriter, Las12Formats) {
  TempDir dir;
  LasWriterOptions options;
  options.version_minor = 2;
  options.scale = {0.01, 0.01, 0.01};
  options.offset = Vec3d(0, 0, 0);
  PointCloud cloud = make_cloud(50, {1000.0, 2000.0, 10.0}, 4);
  {
    LasWriter writer;
    writer.open(dir.file("f3.las"), options);
    writer.write(cloud);
    writer.finish();
  }
  const ReadBack r = read_back(dir.file("f3.las"));
  EXPECT_EQ(r.header.version_minor, 2);
  EXPECT_EQ(r.header.header_size, 227);
  EXPECT_EQ(r.header.point_format, 3);  // time and RGB
  EXPECT_EQ(r.header.legacy_point_count, 50u);
  EXPECT_FALSE(r.header.wkt_crs());
  EXPECT_EQ(r.cloud.label, cloud.label);
  EXPECT_EQ(r.cloud.rgb, cloud.rgb);

  // Without time and RGB the writer picks format 0.
  PointCloud plain;
  plain.xyz = {{1, 2, 3}, {4, 5, 6}};
  {
    LasWriter writer;
    writer.open(dir.file("f0.las"), options);
    writer.write(plain);
    writer.finish();
  }
  EXPECT_EQ(read_las_header(dir.file("f0.las")).point_format, 0);
  EXPECT_EQ(read_las_header(dir.file("f0.las")).point_record_length, 20);
}

TEST(LasWriter, RefusesWhatLasCannotHold) {
  TempDir dir;
  LasWriterOptions las12;
  las12.version_minor = 2;
  PointCloud labelled;
  labelled.xyz = {{0, 0, 0}};
  labelled.enable(kLabel);
  labelled.label = {40};  // formats 0-5 hold classes 0-31
  LasWriter writer;
  writer.open(dir.file("label.las"), las12);
  expect_input_error([&] { writer.write(labelled); }, dir.file("label.las"), "label 40");

  LasWriterOptions fixed_offset;
  fixed_offset.offset = Vec3d(0, 0, 0);
  PointCloud far;
  far.origin = {5.0e6, 0, 0};  // 5000 km from the offset: beyond int32 at 1 mm
  far.xyz = {{0, 0, 0}};
  LasWriter far_writer;
  far_writer.open(dir.file("far.las"), fixed_offset);
  expect_input_error([&] { far_writer.write(far); }, dir.file("far.las"), "2^31");

  LasWriterOptions bad_scale;
  bad_scale.scale = {0.0, 0.001, 0.001};
  LasWriter bad_writer;
  expect_input_error([&] { bad_writer.open(dir.file("scale.las"), bad_scale); },
                     dir.file("scale.las"), "scale");
}

TEST(LasWriter, AnUnfinishedFileLeavesNothingAtItsPath) {
  TempDir dir;
  {
    LasWriter writer;
    writer.open(dir.file("out.las"));
    writer.write(make_cloud(10, {0, 0, 0}, 5));
    // While written, the points go to a temporary name beside the path.
    EXPECT_FALSE(std::filesystem::exists(dir.file("out.las")));
  }  // destroyed without finish(): a failed export
  EXPECT_TRUE(std::filesystem::is_empty(dir.path()));
  {
    LasWriter writer;
    writer.open(dir.file("out.las"));
    writer.write(make_cloud(10, {0, 0, 0}, 5));
    writer.finish();
  }
  EXPECT_EQ(read_cloud(dir.file("out.las")).cloud.size(), 10u);
  EXPECT_FALSE(std::filesystem::exists(dir.file("out.las.partial")));
}

TEST(LasWriter, EncodeKeepsTheSourceQuantisation) {
  WAYMARK_SHARED_FILE(path, "airborne/autzen_trim.las");
  TempDir dir;
  const ReadBack source = read_back(path.string());
  write_cloud(dir.file("copy.las"), source.cloud);
  const ReadBack copy = read_back(dir.file("copy.las"));
  EXPECT_EQ(copy.header.point_format, 7);
  EXPECT_EQ(copy.header.scale, source.header.scale);
  EXPECT_EQ(copy.header.offset, source.header.offset);
  EXPECT_EQ(copy.cloud.meta.crs_wkt, source.cloud.meta.crs_wkt);
  ASSERT_EQ(copy.header.point_count, source.header.point_count);
  std::size_t differing = 0;
  for (std::size_t i = 0; i < source.cloud.size(); ++i) {
    differing += raw_xyz(copy.bytes, copy.header, i) != raw_xyz(source.bytes, source.header, i);
  }
  EXPECT_EQ(differing, 0u);  // the very same integers
  EXPECT_EQ(copy.cloud.label, source.cloud.label);
  EXPECT_EQ(copy.cloud.time, source.cloud.time);
}

// ------------------------------------------- independent Python reader

nlohmann::json run_las_check(const std::string& las_path) {
  const std::string script = std::string(WAYMARK_SOURCE_DIR) + "/tests/tools/las_check.py";
  const std::string command = "/usr/bin/python3 '" + script + "' '" + las_path + "' 2>&1";
  FILE* pipe = popen(command.c_str(), "r");
  if (!pipe) return {};
  std::string output;
  char buf[4096];
  while (const std::size_t n = std::fread(buf, 1, sizeof(buf), pipe)) output.append(buf, n);
  const int status = pclose(pipe);
  EXPECT_EQ(status, 0) << output;
  return nlohmann::json::parse(output, nullptr, false);
}

void expect_python_agrees(const std::string& path, const PointCloud& ours) {
  const nlohmann::json j = run_las_check(path);
  ASSERT_TRUE(j.is_object()) << j.dump();
  EXPECT_EQ(j["points"].get<std::size_t>(), ours.size());
  const Bounds b = ours.bounds();
  for (int a = 0; a < 3; ++a) {
    const double half_quantum = ours.meta.las_scale[a] / 2;
    EXPECT_NEAR(j["bbox_min"][a].get<double>(), b.min[a], half_quantum) << "axis " << a;
    EXPECT_NEAR(j["bbox_max"][a].get<double>(), b.max[a], half_quantum) << "axis " << a;
  }
}

TEST(LasCheck, PythonReaderAgreesOnWriterOutput) {
  if (!std::filesystem::exists("/usr/bin/python3")) GTEST_SKIP() << "no /usr/bin/python3";
  TempDir dir;
  const std::string path = dir.file("check.las");
  LasWriterOptions options;
  options.crs_wkt = kTestWkt;
  LasWriter writer;
  writer.open(path, options);
  writer.write(make_cloud(400, {700000.0, 4500000.0, 300.0}, 6));
  writer.write(make_cloud(250, {700400.0, 4500100.0, 310.0}, 7));
  writer.finish();
  const nlohmann::json j = run_las_check(path);
  ASSERT_TRUE(j.is_object());
  EXPECT_EQ(j["version"], "1.4");
  EXPECT_EQ(j["point_format"], 7);
  // The header bbox we wrote equals the one Python computes from the points.
  const LasHeader h = read_las_header(path);
  for (int a = 0; a < 3; ++a) {
    EXPECT_NEAR(j["bbox_min"][a].get<double>(), h.min[a], 1e-9);
    EXPECT_NEAR(j["bbox_max"][a].get<double>(), h.max[a], 1e-9);
  }
  expect_python_agrees(path, read_cloud(path).cloud);
}

TEST(LasCheck, PythonReaderReadsExtraBytes) {
  if (!std::filesystem::exists("/usr/bin/python3")) GTEST_SKIP() << "no /usr/bin/python3";
  TempDir dir;
  const std::string path = dir.file("extra.las");
  LasWriterOptions options;
  options.crs_wkt = kTestWkt;
  options.extra_fields = {{"session", "map session id"}, {"frame", "keyframe"}};
  LasWriter writer;
  writer.open(path, options);
  const PointCloud a = make_cloud(300, {700000.0, 4500000.0, 300.0}, 3);
  std::vector<std::uint32_t> extra;
  for (std::uint32_t i = 0; i < a.size(); ++i) extra.insert(extra.end(), {7u, 1000u + 2 * i});
  writer.write(a, extra);
  writer.write(make_cloud(20, {700010.0, 4500000.0, 300.0}, 4));  // zeros in the extra fields
  EXPECT_THROW(writer.write(a, std::vector<std::uint32_t>(3)), std::invalid_argument);
  writer.finish();
  const nlohmann::json j = run_las_check(path);
  ASSERT_TRUE(j.is_object());
  EXPECT_EQ(j["points"], 320);
  ASSERT_EQ(j["extra_bytes"].size(), 2u);
  EXPECT_EQ(j["extra_bytes"][0]["name"], "session");
  EXPECT_EQ(j["extra_bytes"][0]["description"], "map session id");
  EXPECT_EQ(j["extra_bytes"][0]["distinct"], nlohmann::json::array({0, 7}));
  EXPECT_EQ(j["extra_bytes"][1]["min"], 0);
  EXPECT_EQ(j["extra_bytes"][1]["max"], 1000 + 2 * 299);
  // Our reader skips the extra bytes and reads the points as before.
  expect_python_agrees(path, read_cloud(path).cloud);
  const LasHeader h = read_las_header(path);
  EXPECT_EQ(h.point_record_length, las_point_base_size(h.point_format) + 8);
}

TEST(LasWriter, ExtraBytesNeedLas14AndShortNames) {
  TempDir dir;
  LasWriterOptions old;
  old.version_minor = 2;
  old.extra_fields = {{"session", ""}};
  LasWriter writer;
  EXPECT_THROW(writer.open(dir.file("a.las"), old), InputError);
  LasWriterOptions long_name;
  long_name.extra_fields = {{std::string(33, 'n'), ""}};
  EXPECT_THROW(LasWriter().open(dir.file("b.las"), long_name), InputError);
}

TEST(LasCheck, PythonReaderAgreesOnAutzenTrim) {
  if (!std::filesystem::exists("/usr/bin/python3")) GTEST_SKIP() << "no /usr/bin/python3";
  WAYMARK_SHARED_FILE(path, "airborne/autzen_trim.las");
  const PointCloud cloud = read_cloud(path.string()).cloud;
  ASSERT_EQ(cloud.size(), 110000u);
  expect_python_agrees(path.string(), cloud);
}

// ------------------------------------------------------------ bad input

// A small valid LAS 1.4 file with one VLR to damage in the tests below.
std::string valid_las() {
  std::ostringstream out;
  LasWriterOptions options;
  options.crs_wkt = kTestWkt;
  LasWriter writer;
  writer.open(out, options);
  writer.write(make_cloud(20, {10.0, 20.0, 30.0}, 8));
  writer.finish();
  return out.str();
}

void expect_rejected(const std::string& bytes, const std::string& fragment) {
  expect_input_error([&] { decode_cloud(bytes, Format::kLas, "bad.las"); }, "bad.las", fragment);
}

TEST(LasBadInput, ValidBaselineDecodes) {
  EXPECT_EQ(decode_cloud(valid_las(), Format::kLas, "good.las").cloud.size(), 20u);
}

TEST(LasBadInput, EmptyFile) {
  expect_rejected("", "empty");
}

TEST(LasBadInput, WrongSignature) {
  std::string bytes = valid_las();
  bytes[0] = 'X';
  expect_rejected(bytes, "LASF");
}

TEST(LasBadInput, TruncatedHeaderAndPoints) {
  const std::string bytes = valid_las();
  expect_rejected(bytes.substr(0, 100), "truncated");
  expect_rejected(bytes.substr(0, 300), "truncated");  // 1.4 header needs 375 bytes
  expect_rejected(bytes.substr(0, bytes.size() - 10), "truncated");
}

TEST(LasBadInput, LyingPointCount) {
  std::string bytes = valid_las();
  put<std::uint64_t>(bytes, 247, 1ull << 40);  // a trillion points in a 1 kB file
  expect_rejected(bytes, "promises");
}

TEST(LasBadInput, PointDataOffsetPastTheEnd) {
  std::string bytes = valid_las();
  put<std::uint32_t>(bytes, 96, static_cast<std::uint32_t>(bytes.size() + 1));
  expect_rejected(bytes, "past the end");
}

TEST(LasBadInput, VlrOverrunningThePointData) {
  std::string bytes = valid_las();
  put<std::uint16_t>(bytes, 375 + 20, 60000);  // first VLR's payload length
  expect_rejected(bytes, "VLR 1 of 1");
  std::string more_vlrs = valid_las();
  put<std::uint32_t>(more_vlrs, 100, 1000);
  expect_rejected(more_vlrs, "VLR 2 of 1000");
}

TEST(LasBadInput, UnsupportedPointFormatAndShortRecords) {
  std::string format11 = valid_las();
  format11[104] = 11;
  expect_rejected(format11, "unsupported LAS point format 11");
  std::string short_records = valid_las();
  put<std::uint16_t>(short_records, 105, 20);  // format 7 needs 36
  expect_rejected(short_records, "shorter than the 36 bytes");
}

TEST(LasBadInput, BadScaleAndVersion) {
  std::string zero_scale = valid_las();
  put<double>(zero_scale, 131, 0.0);
  expect_rejected(zero_scale, "scale");
  std::string version = valid_las();
  version[25] = 9;
  expect_rejected(version, "version 1.9");
}

}  // namespace
}  // namespace waymark::io
