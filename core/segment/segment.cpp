// The segmenter end to end: the scan lines and the levelled range image, the
// stages (segment_detail.hpp), and the per-point labels.
#include "segment/segment.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include "common/enum_names.hpp"
#include "features/angles.hpp"
#include "features/scan_lines.hpp"
#include "segment/segment_detail.hpp"

namespace waymark::segment {

using namespace detail;

namespace {

constexpr EnumNames<Label, kLabelCount> kLabelNames{{{{Label::kGround, "ground"},
                                                      {Label::kWater, "water"},
                                                      {Label::kWall, "wall"},
                                                      {Label::kOverhead, "overhead"},
                                                      {Label::kVegetation, "vegetation"},
                                                      {Label::kNoise, "noise"},
                                                      {Label::kObject, "object"},
                                                      {Label::kUnlabelled, "unlabelled"}}}};

std::vector<SegmentProfile> built_in_profiles() {
  SegmentProfile road;
  road.name = "road";
  SegmentProfile boat;
  boat.name = "boat";
  boat.sensor_height_m = 1.5;
  boat.clearance_m = 3.0;
  boat.water_surface = true;
  SegmentProfile handheld;
  handheld.name = "handheld";
  handheld.sensor_height_m = 1.4;
  handheld.clearance_m = 2.2;
  handheld.min_range_m = 0.5;
  handheld.max_terrain_slope = 0.2;  // ramps and stairs' slope a walker takes
  return {road, boat, handheld};
}

}  // namespace

std::string_view label_name(Label label) {
  return kLabelNames.to_name(label, "unlabelled");
}

std::uint8_t las_classification(Label label, float height_above_surface_m) {
  switch (label) {
    case Label::kGround:
      return 2;
    case Label::kWater:
      return 9;
    case Label::kWall:
      return 6;
    case Label::kOverhead:
      return kLasOverheadObstacle;
    case Label::kVegetation:
      if (height_above_surface_m < 0.5f) return 3;
      return height_above_surface_m < 2.0f ? 4 : 5;
    case Label::kNoise:
      return 7;
    case Label::kObject:
      return 1;
    case Label::kUnlabelled:
      break;
  }
  return 0;
}

std::optional<SegmentProfile> profile_by_name(std::string_view name) {
  for (const SegmentProfile& p : built_in_profiles())
    if (p.name == name) return p;
  return std::nullopt;
}

std::string profile_list() {
  std::string list;
  for (const SegmentProfile& p : built_in_profiles()) list += (list.empty() ? "" : ", ") + p.name;
  return list;
}

namespace detail {

Tolerances tolerances_for(const SegmentProfile& profile) {
  Tolerances t;
  const auto sigma = static_cast<float>(profile.range_sigma_m);
  t.link_noise = 3.0f * std::sqrt(2.0f) * sigma;
  t.steep_max_rho = std::max(0.1f, 2.0f * t.link_noise);
  t.stack_max_rho = std::max(0.5f, static_cast<float>(profile.wall_buffer_m));
  t.line_sigma = 2.0f * sigma + 0.04f;
  return t;
}

}  // namespace detail

struct Segmenter::Work {
  std::vector<Eigen::Vector3f> shifted;
  std::vector<std::pair<float, int>> ring_elevation;  // (elevation, ring), rows in order
  ScanImage image;
  SurfaceGrid grid;
  std::vector<float> scratch_a, scratch_b;
  std::vector<float> wall_rho;  // per column: where the way ends (mark_way_ends)
  std::vector<BankLine> banks;  // boat: lines of faces standing in the water
  std::vector<float> bank_end;  // boat, per column: where it crosses a bank line
};

Segmenter::Segmenter(SegmentProfile profile)
    : profile_(std::move(profile)), work_(std::make_unique<Work>()) {}

Segmenter::~Segmenter() = default;

namespace {

// Mean elevation of a ring from its distant points (near ones carry the
// lasers' offsets from the sensor centre).
float ring_elevation(const std::vector<Eigen::Vector3f>& q, const std::uint32_t* begin,
                     const std::uint32_t* end) {
  const std::size_t n = static_cast<std::size_t>(end - begin);
  const std::size_t stride = std::max<std::size_t>(1, n / 64);
  double sum = 0.0;
  int count = 0;
  for (std::size_t k = 0; k < n; k += stride) {
    const Eigen::Vector3f& p = q[begin[k]];
    const float rho = std::hypot(p.x(), p.y());
    if (rho < 3.0f) continue;
    sum += static_cast<double>(features::fast_atan2(p.z(), rho));
    ++count;
  }
  if (count == 0) {
    for (std::size_t k = 0; k < n; k += stride) {
      const Eigen::Vector3f& p = q[begin[k]];
      sum += static_cast<double>(features::fast_atan2(p.z(), std::hypot(p.x(), p.y())));
      ++count;
    }
  }
  return static_cast<float>(sum / std::max(count, 1));
}

// Places every point of the rows into its pixel (the nearest point wins).
void fill_image(const features::ScanLines& lines,
                const std::vector<std::pair<float, int>>& rows_by_elevation,
                const SegmentProfile& profile, ScanImage& image) {
  const std::size_t pixels = static_cast<std::size_t>(image.rows) * image.cols;
  image.winner.assign(pixels, -1);
  image.rho.assign(pixels, 0.0f);
  image.z.assign(pixels, 0.0f);
  image.range.assign(pixels, std::numeric_limits<float>::infinity());
  image.flags.assign(pixels, 0);
  const float col_scale = static_cast<float>(image.cols) / features::kTwoPi;
  const auto min_range = static_cast<float>(profile.min_range_m);
  for (int row = 0; row < image.rows; ++row) {
    const int ring = rows_by_elevation[static_cast<std::size_t>(row)].second;
    for (std::uint32_t k = lines.ring_begin[ring]; k < lines.ring_begin[ring + 1]; ++k) {
      const std::uint32_t i = lines.order[k];
      const Eigen::Vector3f& p = image.q[i];
      const float range = p.norm();
      if (!(range >= min_range)) continue;
      const float c = (features::kPi - features::fast_atan2(p.y(), p.x())) * col_scale;
      const int col = std::clamp(static_cast<int>(c), 0, image.cols - 1);
      const std::size_t pixel = image.at(row, col);
      image.pixel_of[i] = static_cast<std::int32_t>(pixel);
      if (range < image.range[pixel]) {
        image.range[pixel] = range;
        image.winner[pixel] = static_cast<std::int32_t>(i);
        image.rho[pixel] = std::sqrt(p.x() * p.x() + p.y() * p.y());
        image.z[pixel] = p.z();
      }
    }
  }
}

// Columns: about one per return of a ring, so few points share a pixel.
int column_count(const features::ScanLines& lines,
                 const std::vector<std::pair<float, int>>& rows_by_elevation) {
  std::vector<std::uint32_t> sizes;
  for (const auto& [elevation, ring] : rows_by_elevation) {
    sizes.push_back(lines.ring_begin[ring + 1] - lines.ring_begin[ring]);
  }
  const auto middle = sizes.begin() + static_cast<std::ptrdiff_t>(sizes.size() * 3 / 4);
  std::nth_element(sizes.begin(), middle, sizes.end());
  const int wanted = static_cast<int>(*middle);
  return std::clamp((wanted + 31) / 32 * 32, 256, 4096);
}

// Where each column's ray first crosses a bank line, past the stretch its
// scan line saw by as much again (at most kBankExtension). Far from the boat
// a bank's face is seen at a grazing angle by few beams, and whole columns
// miss it (or see too little of it for a wall); the line seen nearer runs
// on past them. A line is trusted as far as it was seen: a moored boat's
// face seen end-on is not carried across the channel.
void cross_banks(const ScanImage& image, const std::vector<BankLine>& banks,
                 std::vector<float>& bank_end) {
  constexpr float kBankExtension = 80.0f;
  bank_end.assign(static_cast<std::size_t>(image.cols), std::numeric_limits<float>::infinity());
  for (int col = 0; col < image.cols; ++col) {
    // Column 0 looks backwards and columns run clockwise (fill_image).
    const float azimuth = features::kPi - (static_cast<float>(col) + 0.5f) * image.column_angle;
    const float ux = std::cos(azimuth), uy = std::sin(azimuth);
    float& first = bank_end[static_cast<std::size_t>(col)];
    for (const BankLine& bank : banks) {
      const Line2& l = bank.line;
      const float towards = l.nx * ux + l.ny * uy;
      if (std::fabs(towards) < 1e-4f) continue;
      const float t = (l.nx * l.px + l.ny * l.py) / towards;
      if (!(t > 0.0f) || t >= first) continue;
      const float s = l.along(t * ux, t * uy);
      const float reach = std::min(kBankExtension, bank.hi - bank.lo);
      if (s >= bank.lo - reach && s <= bank.hi + reach) first = t;
    }
  }
}

// Per column, where the way ends: the nearest wall line (plus the buffer)
// and, for a boat, the bank lines carried on past where they were seen
// (cross_banks) and the nearest return standing in its clearance envelope
// above the water (a quay's edge, a railing, a revetment no line was found
// on). A wall or a return standing well in front of a bank line is afloat
// (a moored boat, a pier): the channel goes on behind it. Walls are found per scan
// line and not in every column: a column takes the nearest end of its
// neighbours too.
void mark_way_ends(const SegmentProfile& profile, const ScanImage& image, const WaterPlane& water,
                   float clearance, const std::vector<BankLine>& banks,
                   std::vector<float>& bank_end, std::vector<float>& way_end) {
  constexpr int kColumnReach = 4;
  // A facade's relief stands in front of its line; a quay's face is where
  // the channel ends, and a railing just behind it is over the land.
  const auto buffer = profile.water_surface ? 0.0f : static_cast<float>(profile.wall_buffer_m);
  const auto band = static_cast<float>(profile.water_band_m);
  if (profile.water_surface) {
    cross_banks(image, banks, bank_end);
    way_end = bank_end;
  } else {
    way_end.assign(static_cast<std::size_t>(image.cols), std::numeric_limits<float>::infinity());
  }
  // A bank line's crossing is a column's centre's; the bank's own returns
  // spread over the column (and the neighbours it reaches), far along a
  // grazing face.
  const auto afloat = [&](std::size_t p) {
    const float bank = bank_end[static_cast<std::size_t>(image.col_of(p))];
    return image.rho[p] < bank - std::max(2.0f, 0.1f * bank);
  };
  for (std::size_t p = 0; p < image.winner.size(); ++p) {
    const std::uint8_t f = image.flags[p];
    bool ends = (f & kWallSeed) != 0;
    if (!ends && profile.water_surface && image.filled(p) && !(f & kIsolated)) {
      const Eigen::Vector3f& q = image.q[static_cast<std::size_t>(image.winner[p])];
      const float above_water = q.z() - water.height(q.x(), q.y());
      ends = above_water > band && above_water < clearance;
    }
    if (ends && profile.water_surface) ends = !afloat(p);
    if (!ends) continue;
    const float rho = image.rho[p] + buffer;
    const int col = image.col_of(p);
    for (int d = -kColumnReach; d <= kColumnReach; ++d) {
      float& nearest = way_end[static_cast<std::size_t>((col + d + image.cols) % image.cols)];
      nearest = std::min(nearest, rho);
    }
  }
}

// Empties a result for the next scan; its vectors keep their memory.
void reset_keeping_memory(SegmentResult& r) {
  r.counts = {};
  r.rows = 0;
  r.columns = 0;
  r.scan_lines.clear();
  r.problem.clear();
  r.ms = 0.0;
  r.water_level_m = 0.0;
  r.water_slope_x = 0.0;
  r.water_slope_y = 0.0;
}

}  // namespace

const SegmentResult& Segmenter::segment(const PointCloud& scan) {
  const auto start = std::chrono::steady_clock::now();
  Work& w = *work_;
  SegmentResult& r = result_;
  reset_keeping_memory(r);
  r.labels.assign(scan.size(), Label::kUnlabelled);
  r.height_above_surface.assign(scan.size(), 0.0f);

  const std::vector<Eigen::Vector3f>* points = &scan.xyz;
  if (!scan.origin.isZero()) {
    const Eigen::Vector3f origin = scan.origin.cast<float>();
    w.shifted.resize(scan.size());
    for (std::size_t i = 0; i < scan.size(); ++i) w.shifted[i] = scan.xyz[i] + origin;
    points = &w.shifted;
  }
  features::ScanLineOptions line_options;
  line_options.min_range_m = static_cast<float>(profile_.min_range_m);
  const features::ScanLines lines =
      features::derive_scan_lines(*points, scan.has_ring() ? &scan.ring : nullptr, line_options);
  r.scan_lines = features::scan_line_source_name(lines.source);
  if (lines.source == features::ScanLineSource::kNone || lines.occupied_rings < 4) {
    r.problem = lines.problem.empty() ? "fewer than 4 scan lines" : lines.problem;
    r.counts[static_cast<std::size_t>(Label::kUnlabelled)] = scan.size();
    return r;
  }

  ScanImage& image = w.image;
  image.q.resize(scan.size());
  for (std::size_t i = 0; i < scan.size(); ++i) image.q[i] = lines.leveling * (*points)[i];
  image.pixel_of.assign(scan.size(), -1);

  w.ring_elevation.clear();
  for (int ring = 0; ring < lines.rings; ++ring) {
    const std::uint32_t* begin = lines.order.data() + lines.ring_begin[ring];
    const std::uint32_t* end = lines.order.data() + lines.ring_begin[ring + 1];
    if (end - begin < 15) continue;  // a stray ring id, not a laser
    w.ring_elevation.emplace_back(ring_elevation(image.q, begin, end), ring);
  }
  std::sort(w.ring_elevation.begin(), w.ring_elevation.end());
  image.rows = static_cast<int>(w.ring_elevation.size());
  image.cols = column_count(lines, w.ring_elevation);
  image.column_angle = features::kTwoPi / static_cast<float>(image.cols);
  image.row_spacing.assign(static_cast<std::size_t>(image.rows), 0.0f);
  for (int row = 0; row + 1 < image.rows; ++row) {
    image.row_spacing[row] = w.ring_elevation[row + 1].first - w.ring_elevation[row].first;
  }
  if (image.rows > 1) image.row_spacing.back() = image.row_spacing[image.rows - 2];
  fill_image(lines, w.ring_elevation, profile_, image);
  r.rows = image.rows;
  r.columns = image.cols;

  const Tolerances tol = tolerances_for(profile_);
  mark_ground(profile_, tol, image);
  fit_surface(profile_, image, w.grid, w.scratch_a, w.scratch_b);
  WaterPlane water;
  water.level = -static_cast<float>(profile_.sensor_height_m);
  if (profile_.water_surface) water = fit_water(profile_, image, w.scratch_a);
  r.water_level_m = static_cast<double>(water.level);
  r.water_slope_x = static_cast<double>(water.slope_x);
  r.water_slope_y = static_cast<double>(water.slope_y);
  measure_stacks(profile_, tol, w.grid, water, image);
  mark_texture(profile_, tol, image);
  mark_walls(profile_, tol, image, w.banks);

  const auto clearance = static_cast<float>(profile_.clearance_m);
  const auto noise_depth = static_cast<float>(profile_.noise_depth_m);
  const auto water_band = static_cast<float>(profile_.water_band_m);
  const float surface_band = 2.0f * tol.link_noise + 0.05f;
  // Height above the water plane of a point (a boat's reference).
  const auto above_water = [&](const Eigen::Vector3f& q) {
    return q.z() - water.height(q.x(), q.y());
  };
  const auto surface_label = [&](const Eigen::Vector3f& q) {
    return profile_.water_surface && std::fabs(above_water(q)) < water_band ? Label::kWater
                                                                            : Label::kGround;
  };
  // A boat's clearance is its air draft: over the water level, not over
  // the quay a tree stands on.
  const auto clearance_height = [&](float h, const Eigen::Vector3f& q) {
    return profile_.water_surface ? above_water(q) : h;
  };
  // Far below the surface is a multipath return. Over water the surface is
  // the water level too: a landing's face below the plane fitted through
  // its top is still above the water.
  const auto below_surface = [&](float h, const Eigen::Vector3f& q) {
    return h < -noise_depth && !(profile_.water_surface && above_water(q) > -noise_depth);
  };
  const auto pixel_label = [&](std::size_t p, float h) {
    const std::uint8_t f = image.flags[p];
    const Eigen::Vector3f& q = image.q[static_cast<std::size_t>(image.winner[p])];
    if (f & kGroundPixel) return surface_label(q);
    if (f & kWallPixel) return Label::kWall;
    if (below_surface(h, q)) return Label::kNoise;
    if (f & kIsolated) return Label::kNoise;
    // Above the clearance and in front of the column's wall: over where
    // the platform can go (a tree behind a revetment is not in a boat's way).
    if (clearance_height(h, q) >= clearance &&
        image.rho[p] <= w.wall_rho[p % static_cast<std::size_t>(image.cols)])
      return Label::kOverhead;
    if (f & kRough) return Label::kVegetation;
    return Label::kObject;
  };
  mark_way_ends(profile_, image, water, clearance, w.banks, w.bank_end, w.wall_rho);
  for (std::size_t i = 0; i < scan.size(); ++i) {
    const std::int32_t p = image.pixel_of[i];
    if (p < 0) continue;
    const Eigen::Vector3f& q = image.q[i];
    const auto pixel = static_cast<std::size_t>(p);
    // The pixel's nearest return: its horizontal range is the pixel's.
    const bool nearest = image.winner[pixel] == static_cast<std::int32_t>(i);
    const float rho = nearest ? image.rho[pixel] : std::sqrt(q.x() * q.x() + q.y() * q.y());
    const float h =
        q.z() - w.grid.plane_at(image.col_of(pixel), image.cols, rho).height(q.x(), q.y());
    r.height_above_surface[i] = h;
    Label label;
    if (nearest || std::fabs(q.norm() - image.range[pixel]) < std::max(0.3f, 0.02f * rho)) {
      label = pixel_label(pixel, h);
    } else if (std::fabs(h) < surface_band) {
      // Near the surface but not the pixel's nearest return: the surface,
      // unless the pixel is on a wall (its foot at the waterline, the
      // quay's edge above a revetment).
      label = image.flags[pixel] & kWallPixel ? Label::kWall : surface_label(q);
    } else if (below_surface(h, q)) {
      label = Label::kNoise;
    } else {
      const bool in_front = rho <= w.wall_rho[pixel % static_cast<std::size_t>(image.cols)];
      label = clearance_height(h, q) >= clearance && in_front ? Label::kOverhead : Label::kObject;
    }
    r.labels[i] = label;
  }
  for (const Label label : r.labels) ++r.counts[static_cast<std::size_t>(label)];
  r.ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  return r;
}

void apply_las_labels(const SegmentResult& result, PointCloud& cloud) {
  cloud.enable(kLabel);
  const std::size_t n = std::min(cloud.size(), result.labels.size());
  for (std::size_t i = 0; i < n; ++i) {
    cloud.label[i] = las_classification(result.labels[i], result.height_above_surface[i]);
  }
}

}  // namespace waymark::segment
