#include "common/input_file.hpp"
#include "cloud/sequence.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "cloud/io.hpp"
#include "common/error.hpp"

namespace waymark::io {

namespace {

namespace fs = std::filesystem;

bool is_digit(char c) {
  return std::isdigit(static_cast<unsigned char>(c)) != 0;
}

std::vector<double> read_sweep_times(const fs::path& path) {
  return parse_sweep_times(read_file_bytes(path.string()), path.string());
}

// The simulator writes sim.json beside its scans; "deskewed": true means the
// points are already in the sweep-start frame.
bool declared_deskewed(const fs::path& root) {
  const fs::path path = root / "sim.json";
  std::error_code ec;
  if (!fs::exists(path, ec)) return false;
  const auto doc = nlohmann::json::parse(read_input_file(path.string()), nullptr,
                                         /*allow_exceptions=*/false);
  if (doc.is_discarded()) throw InputError(path.string(), "not valid JSON");
  const auto it = doc.find("deskewed");
  return it != doc.end() && it->is_boolean() && it->get<bool>();
}

// Per-point times from a times/NAME.bin. Returns false, with the reason,
// when the file is missing or its times cannot be used for this scan.
bool attach_point_times(const fs::path& path, PointCloud& scan, std::string& reason) {
  std::error_code ec;
  if (!fs::exists(path, ec)) {
    reason = path.string() + ": no per-point times for this scan";
    return false;
  }
  std::vector<double> times;
  try {
    times = decode_point_times(read_file_bytes(path.string()), scan.size(), path.string());
  } catch (const InputError& e) {
    reason = e.what();
    return false;
  }
  scan.enable(kTime);
  scan.time = std::move(times);
  return true;
}

void drop_point_times(PointCloud& scan) {
  scan.fields &= ~static_cast<std::uint32_t>(kTime);
  scan.time.clear();
}

}  // namespace

std::vector<double> decode_point_times(std::string_view bytes, std::size_t points,
                                       const std::string& source) {
  if (bytes.size() != points * sizeof(float)) {
    throw InputError(source, std::to_string(bytes.size() / sizeof(float)) +
                                 " per-point times for " + std::to_string(points) + " points");
  }
  std::vector<double> times(points);
  for (std::size_t i = 0; i < points; ++i) {
    float t = 0.0f;
    std::memcpy(&t, bytes.data() + i * sizeof(float), sizeof(float));
    // A NaN time would become a NaN point once the scan is deskewed.
    if (!std::isfinite(t)) {
      throw InputError(source, "per-point time " + std::to_string(i) + " is NaN or infinite");
    }
    times[i] = static_cast<double>(t);
  }
  return times;
}

std::vector<double> parse_sweep_times(std::string_view text, const std::string& source) {
  std::vector<double> times;
  std::size_t line = 1;
  std::size_t i = 0;
  while (i < text.size()) {
    const char c = text[i];
    if (c == '\n') ++line;
    if (std::isspace(static_cast<unsigned char>(c))) {
      ++i;
      continue;
    }
    std::size_t end = i;
    while (end < text.size() && !std::isspace(static_cast<unsigned char>(text[end]))) ++end;
    const std::string token(text.substr(i, end - i));
    char* stop = nullptr;
    const double t = std::strtod(token.c_str(), &stop);
    if (stop != token.c_str() + token.size() || !std::isfinite(t)) {
      throw InputError(source, "line " + std::to_string(line) + ": '" + token.substr(0, 40) +
                                   "' is not a time in seconds");
    }
    times.push_back(t);
    i = end;
  }
  return times;
}

bool natural_less(const std::string& a, const std::string& b) {
  std::size_t i = 0;
  std::size_t j = 0;
  while (i < a.size() && j < b.size()) {
    if (is_digit(a[i]) && is_digit(b[j])) {
      std::size_t ie = i;
      std::size_t je = j;
      while (ie < a.size() && is_digit(a[ie])) ++ie;
      while (je < b.size() && is_digit(b[je])) ++je;
      std::string da = a.substr(i, ie - i);
      std::string db = b.substr(j, je - j);
      da.erase(0, std::min(da.find_first_not_of('0'), da.size()));
      db.erase(0, std::min(db.find_first_not_of('0'), db.size()));
      if (da.size() != db.size()) return da.size() < db.size();
      if (da != db) return da < db;
      i = ie;
      j = je;
      continue;
    }
    if (a[i] != b[j]) return a[i] < b[j];
    ++i;
    ++j;
  }
  return a.size() - i < b.size() - j;
}

std::string ScanSequence::name_of(const std::string& input) {
  std::error_code ec;
  fs::path path = fs::absolute(fs::path(input), ec).lexically_normal();
  if (path.has_filename()) return path.filename().string();
  return path.parent_path().filename().string();  // "runs/a/" ends in a separator
}

ScanSequence::ScanSequence(const std::string& input) : input_(input) {
  const fs::path root(input);
  std::error_code ec;
  if (!fs::is_directory(root, ec)) {
    throw InputError(input, "not a directory (expected a KITTI sequence or a folder of clouds)");
  }
  name_ = name_of(input);
  fs::path folder = root;
  if (fs::is_directory(root / "velodyne", ec)) {
    folder = root / "velodyne";
    if (fs::is_directory(root / "times", ec)) point_times_dir_ = (root / "times").string();
  }
  if (fs::exists(root / "times.txt", ec)) times_ = read_sweep_times(root / "times.txt");
  use_point_times_ = !declared_deskewed(root);
  for (const auto& entry : fs::directory_iterator(folder, ec)) {
    if (!entry.is_regular_file()) continue;
    const std::string path = entry.path().string();
    if (format_from_path(path) != Format::kUnknown) files_.push_back(path);
  }
  if (ec) throw InputError(folder.string(), "cannot list the folder: " + ec.message());
  std::sort(files_.begin(), files_.end(), [](const std::string& a, const std::string& b) {
    return natural_less(fs::path(a).filename().string(), fs::path(b).filename().string());
  });
  if (files_.empty()) {
    throw InputError(folder.string(), "no point cloud files (.bin .pcd .ply .las)");
  }
}

SequenceScan ScanSequence::read(std::size_t i) const {
  SequenceScan out;
  out.cloud = read_cloud(files_.at(i)).cloud;
  if (i < times_.size()) out.cloud.timestamp = times_[i];
  if (!use_point_times_) {
    drop_point_times(out.cloud);
    return out;
  }
  if (!point_times_dir_.empty()) {
    const fs::path path = fs::path(point_times_dir_) / fs::path(files_[i]).filename();
    if (!attach_point_times(path, out.cloud, out.warning)) drop_point_times(out.cloud);
  }
  return out;
}

}  // namespace waymark::io
