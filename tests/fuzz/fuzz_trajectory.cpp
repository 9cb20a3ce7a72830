// Fuzz target: the pose-file parsers (eval/trajectory.hpp): KITTI and TUM
// trajectories and the Tr line of a KITTI calib.txt, all read from users'
// files by `waymark eval`, `odometry --prior` and `simulate --trajectory`;
// and a sequence's sweep times (times.txt, cloud/sequence.hpp).
// Contract: a parse either returns poses or throws InputError; what parses
// is written out again and parses back to as many poses, each a rotation.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>

#include "cloud/sequence.hpp"
#include "common/error.hpp"
#include "eval/trajectory.hpp"

namespace {

namespace eval = waymark::eval;

void check_rotation(const eval::Pose& pose) {
  const Eigen::Matrix3d r = pose.linear();
  if (!((r.transpose() * r - Eigen::Matrix3d::Identity()).norm() < 1e-6)) std::abort();
  if (!(r.determinant() > 0.0)) std::abort();
}

void parse_and_round_trip(std::string_view text, eval::PoseFormat format) {
  eval::Trajectory trajectory;
  try {
    trajectory = eval::parse_trajectory(text, format, "fuzz");
  } catch (const waymark::InputError&) {
    return;  // a clear refusal is the expected outcome for most inputs
  }
  if (trajectory.stamps.size() != trajectory.size()) std::abort();
  for (const eval::Pose& pose : trajectory.poses) check_rotation(pose);
  const std::string again = eval::format_trajectory(trajectory, format);
  if (eval::parse_trajectory(again, format, "fuzz-round-trip").size() != trajectory.size()) {
    std::abort();
  }
}

void parse_calib(std::string_view text) {
  try {
    check_rotation(eval::parse_kitti_calib_tr(text, "fuzz"));
  } catch (const waymark::InputError&) {
  }
}

void parse_sweep_times(std::string_view text) {
  try {
    for (const double t : waymark::io::parse_sweep_times(text, "fuzz"))
      if (!std::isfinite(t)) std::abort();
  } catch (const waymark::InputError&) {
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  parse_and_round_trip(text, eval::PoseFormat::kKitti);
  parse_and_round_trip(text, eval::PoseFormat::kTum);
  parse_calib(text);
  parse_sweep_times(text);
  return 0;
}
