// Stage 2 of the segmenter: walls. Vertical stacks per column give every
// pixel the height its structure spans; per scan line, the runs of tall
// stacks are fitted with lines by least median of squares (robust to half
// the run being something else: a tree in front, a recess, a corner), and
// the line inliers are buffered up and down their column.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include "segment/segment_detail.hpp"

namespace waymark::segment::detail {

namespace {
// Empty pixels a stack or a buffer reaches across: window glass loses half
// its returns, and whole rows of a window can come back empty.
constexpr int kStackRowGap = 10;
}  // namespace

// A stack: consecutive non-ground pixels of a column (a few empty rows
// skipped) whose horizontal ranges stay within stack_max_rho of each other.
// It is tall when its top is wall_min_height above the surface or it runs
// out of the image at the top with some height already (the sensor sees no
// higher: a facade above a narrow upward field of view).
void measure_stacks(const SegmentProfile& profile, const Tolerances& tol, const SurfaceGrid& grid,
                    const WaterPlane& water, ScanImage& image) {
  const auto min_height = static_cast<float>(profile.wall_min_height_m);
  const auto clearance = static_cast<float>(profile.clearance_m);
  const float kerb = static_cast<float>(profile.max_step_m) + tol.link_noise;
  // The lowest return of a bank's face: at the waterline, or a step above it
  // where the water in front of it took the lower beams.
  const auto foot_limit = static_cast<float>(profile.water_band_m + profile.max_step_m);
  image.foot_at_water.assign(profile.water_surface ? image.winner.size() : 0, 0);
  std::vector<std::size_t> stack;
  stack.reserve(static_cast<std::size_t>(image.rows));
  int top_row = 0;
  bool on_ground = false;  // the stack started right above a ground pixel
  const auto close_stack = [&](bool ground_above) {
    // A low step between ground below and ground above is a kerb's face.
    if (on_ground && ground_above && !stack.empty() &&
        image.z[stack.back()] - image.z[stack.front()] <= kerb) {
      for (const std::size_t p : stack) image.flags[p] |= kGroundPixel;
      stack.clear();
      return;
    }
    if (stack.size() >= 2) {
      std::size_t top = stack[0];
      std::size_t bottom = stack[0];
      for (const std::size_t p : stack) {
        if (image.z[p] > image.z[top]) top = p;
        if (image.z[p] < image.z[bottom]) bottom = p;
      }
      const auto height_of = [&](std::size_t p) { return image.height_above(p, grid); };
      const auto water_at = [&](std::size_t p) {
        const Eigen::Vector3f& q = image.q[static_cast<std::size_t>(image.winner[p])];
        return water.height(q.x(), q.y());
      };
      const bool leaves_view = top_row >= image.rows - 2 && image.z[top] - image.z[bottom] >= 0.5f;
      // A face whose lowest return is above the clearance (a bridge deck's
      // edge) hangs over the way: an overhead obstacle, not a wall. (A
      // facade whose foot hides behind a quay's edge is not a wall either
      // then, but it stands behind the revetment, out of the way.)
      // (A boat's clearance counts from the water: over a quay the bridge's
      // deck is lower above the surface than over the channel.)
      const float bottom_height =
          profile.water_surface ? image.z[bottom] - water_at(bottom) : height_of(bottom);
      const bool grounded = bottom_height < clearance;
      // A face standing in the water: a bank's (revetment, quay wall).
      if (profile.water_surface && bottom_height < foot_limit) {
        for (const std::size_t p : stack) image.foot_at_water[p] = 1;
      }
      // Over water the top counts from the water too (whichever is lower):
      // a moored boat stands 1.5 m above the water, however high a surface
      // carried far out from a few near returns puts it.
      const float top_height = profile.water_surface
                                   ? std::min(height_of(top), image.z[top] - water_at(top))
                                   : height_of(top);
      if (grounded && (top_height >= min_height || leaves_view)) {
        for (const std::size_t p : stack) image.flags[p] |= kTallStack;
      }
    }
    stack.clear();
  };
  for (int col = 0; col < image.cols; ++col) {
    int last_row = -100;
    bool last_ground = false;
    for (int row = 0; row < image.rows; ++row) {
      const std::size_t p = image.at(row, col);
      if (!image.filled(p)) continue;
      if (image.flags[p] & kGroundPixel) {
        close_stack(row - last_row <= 2);
        last_ground = true;
        last_row = row;
        continue;
      }
      if (!stack.empty() &&
          (row - last_row > kStackRowGap ||
           std::fabs(image.rho[p] - image.rho[stack.back()]) > tol.stack_max_rho)) {
        close_stack(false);
      }
      if (stack.empty()) on_ground = last_ground && row - last_row <= 2;
      stack.push_back(p);
      last_ground = false;
      last_row = row;
      top_row = row;
    }
    close_stack(false);
  }
}

namespace {

// Small deterministic generator for the sampled pairs (same scan, same labels).
struct SplitMix {
  std::uint64_t state;
  std::uint64_t next() {
    std::uint64_t z = (state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  std::size_t below(std::size_t n) { return static_cast<std::size_t>(next() % n); }
};

struct LineFit {
  Line2 line;
  float median_sq = std::numeric_limits<float>::infinity();
};

// Least median of squares: the line through a sampled pair whose median
// squared distance over the run (a subsample of at most ~48 points) is least.
LineFit lmeds_line(const std::vector<Eigen::Vector2f>& pts, float good_enough, SplitMix& rng,
                   std::vector<float>& residual) {
  const float good_enough_sq = good_enough * good_enough;
  LineFit best;
  const std::size_t n = pts.size();
  const std::size_t stride = std::max<std::size_t>(1, n / 48);
  constexpr int kTrials = 20;  // P(no all-inlier pair) = (1 - 0.5^2)^20 < 0.4% at half outliers
  for (int t = 0; t < kTrials; ++t) {
    const std::size_t i = rng.below(n);
    const std::size_t j = rng.below(n);
    const Eigen::Vector2f d = pts[j] - pts[i];
    const float length = d.norm();
    if (length < 0.2f) continue;
    Line2 line{pts[i].x(), pts[i].y(), -d.y() / length, d.x() / length};
    residual.clear();
    std::size_t below_best = 0;
    for (std::size_t k = 0; k < n; k += stride) {
      const float r = line.distance(pts[k].x(), pts[k].y());
      residual.push_back(r * r);
      below_best += r * r < best.median_sq;
    }
    // The median (element size/2 in order) is below the best so far exactly
    // when more than size/2 residuals are: most trials lose, and need no
    // selection to know it.
    const std::size_t half = residual.size() / 2;
    if (below_best > half) {
      auto middle = residual.begin() + static_cast<std::ptrdiff_t>(half);
      std::nth_element(residual.begin(), middle, residual.end());
      best.median_sq = *middle;
      best.line = line;
    }
    // Half the points already lie within the sensor's noise of this line:
    // no other line can be much better.
    if (t >= 3 && best.median_sq <= good_enough_sq) break;
  }
  return best;
}

struct RowRun {
  std::vector<std::size_t> pixel;
  std::vector<Eigen::Vector2f> xy;
};

struct WallContext {
  const SegmentProfile& profile;
  const Tolerances& tol;
  ScanImage& image;
  std::vector<Line2>& lines;
  std::vector<std::int32_t>& line_of;  // per pixel
  std::vector<BankLine>& banks;
  SplitMix rng;
  std::vector<float> residual;
  std::vector<std::uint8_t> inlier;
  RowRun run;
};

// A line whose inliers mostly stand in the water is a bank's: kept with
// its extent along the line, for the way's end past where it was seen. A
// bank is long: a face shorter than four walls' minimum (a moored boat's
// seen end-on) is afloat, and the channel goes on round it.
void keep_if_bank(WallContext& ctx, const RowRun& run, const Line2& line, float lo, float hi) {
  if (hi - lo < 4.0f * static_cast<float>(ctx.profile.wall_min_length_m)) return;
  std::size_t inliers = 0, in_water = 0;
  for (std::size_t k = 0; k < run.pixel.size(); ++k) {
    if (!ctx.inlier[k]) continue;
    ++inliers;
    in_water += ctx.image.foot_at_water[run.pixel[k]];
  }
  if (2 * in_water >= inliers) ctx.banks.push_back({line, lo, hi});
}

// Extracts up to three lines from one run; the outliers of one line are the
// next one's run (a corner, a recess seen edge on).
void fit_run(WallContext& ctx, RowRun& run) {
  const auto min_length = static_cast<float>(ctx.profile.wall_min_length_m);
  const auto buffer = static_cast<float>(ctx.profile.wall_buffer_m);
  for (int attempt = 0; attempt < 3 && run.pixel.size() >= 6; ++attempt) {
    if ((run.xy.front() - run.xy.back()).norm() < min_length && attempt == 0) return;
    const LineFit fit = lmeds_line(run.xy, ctx.tol.link_noise / 3.0f, ctx.rng, ctx.residual);
    if (!std::isfinite(fit.median_sq)) return;
    const auto n = static_cast<float>(run.pixel.size());
    const float sigma =
        1.4826f * (1.0f + 5.0f / std::max(n - 2.0f, 1.0f)) * std::sqrt(fit.median_sq);
    if (sigma > ctx.tol.line_sigma) return;  // a scatter (foliage), not a surface
    const float inlier_limit = std::clamp(2.5f * sigma, ctx.tol.link_noise, buffer);
    // The inliers' extent along the line must be a wall's, not a post's.
    const Eigen::Vector2f along(fit.line.ny, -fit.line.nx);
    float lo = std::numeric_limits<float>::max(), hi = std::numeric_limits<float>::lowest();
    std::size_t count = 0;
    ctx.inlier.assign(run.pixel.size(), 0);
    for (std::size_t k = 0; k < run.pixel.size(); ++k) {
      if (fit.line.distance(run.xy[k].x(), run.xy[k].y()) > inlier_limit) continue;
      ctx.inlier[k] = 1;
      ++count;
      const float s = along.dot(run.xy[k]);
      lo = std::min(lo, s);
      hi = std::max(hi, s);
    }
    if (count < 6 || hi - lo < min_length) return;
    const auto id = static_cast<std::int32_t>(ctx.lines.size());
    ctx.lines.push_back(fit.line);
    if (!ctx.image.foot_at_water.empty()) keep_if_bank(ctx, run, fit.line, lo, hi);
    std::size_t kept = 0;  // the outliers move to the front: the next attempt's run
    for (std::size_t k = 0; k < run.pixel.size(); ++k) {
      const std::size_t p = run.pixel[k];
      const float s = along.dot(run.xy[k]);
      const bool within = s >= lo - buffer && s <= hi + buffer &&
                          fit.line.distance(run.xy[k].x(), run.xy[k].y()) <= buffer;
      if (ctx.inlier[k]) {
        ctx.image.flags[p] |= kWallSeed | kWallPixel;
        ctx.line_of[p] = id;
      } else if (within) {
        ctx.image.flags[p] |= kWallPixel;
        ctx.line_of[p] = id;
      } else {
        run.pixel[kept] = p;
        run.xy[kept] = run.xy[k];
        ++kept;
      }
    }
    run.pixel.resize(kept);
    run.xy.resize(kept);
  }
}

// Splits a scan line's tall-stack pixels into runs of neighbouring returns.
void scan_row(WallContext& ctx, int row) {
  ScanImage& image = ctx.image;
  RowRun& run = ctx.run;
  run.pixel.clear();
  run.xy.clear();
  int last_col = -100;
  const auto flush = [&] {
    if (run.pixel.size() >= 6) fit_run(ctx, run);
    run.pixel.clear();
    run.xy.clear();
  };
  for (int col = 0; col < image.cols; ++col) {
    const std::size_t p = image.at(row, col);
    if (!image.filled(p) || (image.flags[p] & (kGroundPixel | kRough)) ||
        !(image.flags[p] & kTallStack))
      continue;
    const Eigen::Vector3f& q = image.q[static_cast<std::size_t>(image.winner[p])];
    const Eigen::Vector2f xy(q.x(), q.y());
    // Neighbouring returns on one surface are a few column angles apart even
    // at grazing incidence.
    const float gap = 0.25f + 8.0f * image.rho[p] * image.column_angle;
    if (!run.pixel.empty() && (col - last_col > 8 || (xy - run.xy.back()).norm() > gap)) flush();
    run.pixel.push_back(p);
    run.xy.push_back(xy);
    last_col = col;
  }
  flush();
}

// Per scan line, the count of line inliers in the columns before each
// column (cols + 1 entries a row): how many lie in a window of columns is a
// difference of two.
void count_seeds_along_rows(const ScanImage& image, std::vector<std::uint16_t>& before) {
  const auto stride = static_cast<std::size_t>(image.cols) + 1;
  before.resize(static_cast<std::size_t>(image.rows) * stride);
  for (int row = 0; row < image.rows; ++row) {
    std::uint16_t* b = before.data() + static_cast<std::size_t>(row) * stride;
    const std::uint8_t* f = image.flags.data() + image.at(row, 0);
    b[0] = 0;
    for (int col = 0; col < image.cols; ++col)
      b[col + 1] = static_cast<std::uint16_t>(b[col] + ((f[col] & kWallSeed) ? 1 : 0));
  }
}

// Whether any line inlier lies within `reach` columns of (row, col) along
// its scan line (the row wraps round).
bool seed_within(const ScanImage& image, const std::vector<std::uint16_t>& before, int row, int col,
                 int reach) {
  const auto stride = static_cast<std::size_t>(image.cols) + 1;
  const std::uint16_t* b = before.data() + static_cast<std::size_t>(row) * stride;
  const auto count = [&](int from, int to) { return b[to] - b[from]; };  // columns [from, to)
  const int lo = col - reach, hi = col + reach + 1;
  int n = count(std::max(lo, 0), std::min(hi, image.cols));
  if (lo < 0) n += count(image.cols + lo, image.cols);
  if (hi > image.cols) n += count(0, hi - image.cols);
  return n > 0;
}

// A pixel near a wall line (a few rows up or down its column, or a few
// columns along its scan line) joins the wall when it lies within the buffer
// of that line: window recesses, sills and upper floors whose own scan line
// found no line, and window columns rough from top to bottom (their column
// has no seed, its neighbours do).
void buffer_walls(const SegmentProfile& profile, ScanImage& image, const std::vector<Line2>& lines,
                  const std::vector<std::int32_t>& line_of) {
  constexpr int kRowReach = kStackRowGap;
  constexpr int kColumnReach = 12;
  const auto buffer = static_cast<float>(profile.wall_buffer_m);
  // Columns with a seed within kColumnReach of them (the others cannot join).
  static thread_local std::vector<std::uint8_t> seeded, near_seed;
  seeded.assign(static_cast<std::size_t>(image.cols), 0);
  near_seed.assign(static_cast<std::size_t>(image.cols), 0);
  for (std::size_t p = 0; p < image.flags.size(); ++p)
    if (image.flags[p] & kWallSeed) seeded[static_cast<std::size_t>(image.col_of(p))] = 1;
  for (int col = 0; col < image.cols; ++col) {
    if (!seeded[static_cast<std::size_t>(col)]) continue;
    for (int d = -kColumnReach; d <= kColumnReach; ++d)
      near_seed[static_cast<std::size_t>((col + d + image.cols) % image.cols)] = 1;
  }
  const auto joins = [&](std::size_t p, const Eigen::Vector3f& q, std::size_t o) {
    if (!(image.flags[o] & kWallSeed)) return false;
    const Line2& line = lines[static_cast<std::size_t>(line_of[o])];
    return line.distance(q.x(), q.y()) <= buffer &&
           std::fabs(image.rho[o] - image.rho[p]) <= 2.0f * buffer;
  };
  // Most pixels near a seeded column have no seed in their own scan line
  // within reach, and need not look along it.
  static thread_local std::vector<std::uint16_t> seeds_before;
  count_seeds_along_rows(image, seeds_before);
  for (int col = 0; col < image.cols; ++col) {
    if (!near_seed[static_cast<std::size_t>(col)]) continue;
    const bool own_seed = seeded[static_cast<std::size_t>(col)] != 0;
    for (int row = 0; row < image.rows; ++row) {
      const std::size_t p = image.at(row, col);
      if (!image.filled(p) || (image.flags[p] & (kGroundPixel | kWallPixel))) continue;
      const bool seed_along_row = seed_within(image, seeds_before, row, col, kColumnReach);
      if (!own_seed && !seed_along_row) continue;
      const Eigen::Vector3f& q = image.q[static_cast<std::size_t>(image.winner[p])];
      bool joined = false;
      for (int d = 1; d <= kRowReach && own_seed && !joined; ++d) {
        for (const int r : {row - d, row + d}) {
          if (r >= 0 && r < image.rows && joins(p, q, image.at(r, col))) {
            joined = true;
            break;
          }
        }
      }
      for (int d = 1; d <= kColumnReach && !joined && seed_along_row; ++d) {
        for (const int c : {col - d, col + d}) {
          if (joins(p, q, image.at(row, (c + image.cols) % image.cols))) {
            joined = true;
            break;
          }
        }
      }
      if (joined) image.flags[p] |= kWallPixel;
    }
  }
}

}  // namespace

void mark_walls(const SegmentProfile& profile, const Tolerances& tol, ScanImage& image,
                std::vector<BankLine>& banks) {
  static thread_local std::vector<Line2> lines;
  static thread_local std::vector<std::int32_t> line_of;
  lines.clear();
  banks.clear();
  line_of.assign(image.winner.size(), -1);
  WallContext ctx{profile, tol, image, lines, line_of, banks, SplitMix{0x5E6D}, {}, {}, {}};
  for (int row = 0; row < image.rows; ++row) scan_row(ctx, row);
  buffer_walls(profile, image, lines, line_of);
}

// ------------------------------------------------------------ texture

void mark_texture(const SegmentProfile& profile, const Tolerances& tol, ScanImage& image) {
  const auto sigma = static_cast<float>(profile.range_sigma_m);
  const int rows = image.rows;
  const int cols = image.cols;
  const auto range_at = [&](int row, int col) {
    // Neighbours are at most two columns away: wrap without a division.
    col = col < 0 ? col + cols : (col >= cols ? col - cols : col);
    const std::size_t p = image.at(row, col);
    return image.filled(p) ? image.range[p] : -1.0f;
  };
  // Second differences of range along the row and the column: near zero on
  // any smooth surface, large where returns scatter through foliage.
  for (int row = 0; row < rows; ++row) {
    for (int col = 0; col < cols; ++col) {
      const std::size_t p = image.at(row, col);
      if (!image.filled(p) || (image.flags[p] & kGroundPixel)) continue;
      const float r = image.range[p];
      const float limit = 4.0f * sigma + 0.01f * r;
      const float jump = tol.link_noise + 0.1f * r;
      int rough = 0;
      int close = 0;
      const float left = range_at(row, col - 1), right = range_at(row, col + 1);
      if (left > 0 && right > 0 && std::fabs(left + right - 2.0f * r) > limit) ++rough;
      if (row > 0 && row + 1 < rows) {
        const float below = range_at(row - 1, col), above = range_at(row + 1, col);
        if (below > 0 && above > 0 && std::fabs(below + above - 2.0f * r) > limit) ++rough;
      }
      if (rough == 2) image.flags[p] |= kRough;
      for (int dr = -1; dr <= 1 && close == 0; ++dr) {
        if (row + dr < 0 || row + dr >= rows) continue;
        for (int dc = -2; dc <= 2; ++dc) {
          if (dr == 0 && dc == 0) continue;
          const float o = range_at(row + dr, col + dc);
          if (o > 0 && std::fabs(o - r) <= jump) {
            ++close;
            break;
          }
        }
      }
      if (close == 0) image.flags[p] |= kIsolated;
    }
  }
}

}  // namespace waymark::segment::detail
