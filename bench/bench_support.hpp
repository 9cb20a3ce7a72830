#pragma once
// Small helpers every bench uses: per-thread CPU time (what "one core"
// costs, less sensitive than wall time to other work on the machine), the
// machine's load (printed beside the timings), summary statistics, and where
// the shared real data lives.
#include <time.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <vector>

namespace waymark::bench {

inline double thread_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

// The one-minute load average, or -1 where /proc is not there.
inline double load_average() {
  std::ifstream in("/proc/loadavg");
  double load = -1.0;
  in >> load;
  return load;
}

// Linear interpolation between the closest ranks; 0 for no values.
inline double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const double rank = std::clamp(q, 0.0, 1.0) * static_cast<double>(v.size() - 1);
  const auto lo = static_cast<std::size_t>(std::floor(rank));
  const auto hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (rank - static_cast<double>(lo)) * (v[hi] - v[lo]);
}

inline double median(std::vector<double> v) {
  return percentile(std::move(v), 0.5);
}

inline double mean(const std::vector<double>& v) {
  double s = 0.0;
  for (const double x : v) s += x;
  return v.empty() ? 0.0 : s / static_cast<double>(v.size());
}

inline double max_of(const std::vector<double>& v) {
  return v.empty() ? 0.0 : *std::max_element(v.begin(), v.end());
}

// ../shared/data beside the source tree, or $WAYMARK_SHARED_DATA.
inline std::filesystem::path shared_data() {
  if (const char* env = std::getenv("WAYMARK_SHARED_DATA")) return env;
  return std::filesystem::path(WAYMARK_SOURCE_DIR) / ".." / "shared" / "data";
}

}  // namespace waymark::bench
