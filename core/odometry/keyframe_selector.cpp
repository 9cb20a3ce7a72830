#include "odometry/keyframe_selector.hpp"

#include <numbers>

namespace waymark::odometry {

bool KeyframeSelector::offer(const Pose& pose) {
  ++frames_since_;
  bool take = !have_keyframe_;
  if (!take) {
    const Pose motion = last_keyframe_.inverse() * pose;
    take = translation_norm(motion) >= rule_.distance_m ||
           rotation_angle(motion) >= rule_.angle_deg * std::numbers::pi / 180.0 ||
           (rule_.max_frames > 0 && frames_since_ >= rule_.max_frames);
  }
  if (take) {
    last_keyframe_ = pose;
    frames_since_ = 0;
    have_keyframe_ = true;
  }
  return take;
}

}  // namespace waymark::odometry
