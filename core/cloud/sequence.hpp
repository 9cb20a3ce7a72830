#pragma once
// A recorded sequence of scans on disk, read the same way by every command.
//
//   INPUT/velodyne/*.bin    KITTI layout; INPUT/times.txt gives one sweep
//                           time a line, INPUT/times/NAME.bin float32
//                           per-point times (seconds since the sweep start)
//   INPUT/*.{bin,pcd,...}   a folder of clouds (times.txt beside them too)
//
// Files are taken in natural name order ("scan2" before "scan10").
//
// The one rule for per-point times: a scan carries them when its file holds
// them (PCD/PLY/LAS time fields) or when INPUT/times/ holds one float32 per
// point for it, unless the sequence says its points are already motion
// compensated (the simulator's sim.json "deskewed": true). Times beside
// deskewed points would make odometry deskew a second time.
#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

#include "cloud/point_cloud.hpp"

namespace waymark::io {

struct SequenceScan {
  PointCloud cloud;     // with timestamp and, when usable, per-point times
  std::string warning;  // a problem that did not stop the read (empty: none)
};

class ScanSequence {
 public:
  // Lists the sequence. Throws InputError naming INPUT when it is not a
  // folder, holds no clouds, or its times.txt cannot be parsed.
  explicit ScanSequence(const std::string& input);

  std::size_t size() const { return files_.size(); }
  const std::string& file(std::size_t i) const { return files_.at(i); }
  const std::vector<std::string>& files() const { return files_; }
  // The folder's own name (KITTI's "00", a walk's "handheld-2"): the name a
  // map session gets.
  const std::string& name() const { return name_; }
  // The name a sequence folder gives, without listing it ("runs/a/" -> "a").
  static std::string name_of(const std::string& input);
  const std::string& input() const { return input_; }
  // False when the sequence declares its points motion compensated.
  bool uses_point_times() const { return use_point_times_; }

  // Reads scan i. Throws InputError naming the file when it cannot be read.
  SequenceScan read(std::size_t i) const;

 private:
  std::string input_;
  std::string name_;
  std::vector<std::string> files_;
  std::vector<double> times_;
  std::string point_times_dir_;  // empty: none
  bool use_point_times_ = true;
};

// A times.txt: one sweep time (seconds) a line, whitespace separated.
// Throws InputError naming `source` and the line for anything that is not a
// finite number.
std::vector<double> parse_sweep_times(std::string_view text, const std::string& source);

// A times/NAME.bin: one float32 per point, seconds since the sweep start.
// Throws InputError naming `source` unless it holds exactly `points` finite
// times.
std::vector<double> decode_point_times(std::string_view bytes, std::size_t points,
                                       const std::string& source);

// "scan2" < "scan10": runs of digits compare as numbers.
bool natural_less(const std::string& a, const std::string& b);

}  // namespace waymark::io
