#pragma once
// Keyframe selection by motion: a pose becomes a keyframe once the sensor
// has moved `distance_m` or turned `angle_deg` since the last keyframe, or
// (max_frames > 0) after that many frames whatever it did. The odometry
// uses it for FrameResult::keyframe; the mapping pipeline can run its own
// over optimised poses with the same rule.
#include "odometry/se3.hpp"

namespace waymark::odometry {

struct KeyframeRule {
  double distance_m = 1.0;
  double angle_deg = 10.0;
  int max_frames = 0;  // > 0: at least every N frames
};

class KeyframeSelector {
 public:
  explicit KeyframeSelector(const KeyframeRule& rule = {}) : rule_(rule) {}

  // One call per frame that has a pose to offer (the first always is a
  // keyframe); true when `pose` is taken, which then becomes the reference.
  bool offer(const Pose& pose);
  void reset() { *this = KeyframeSelector(rule_); }

  const KeyframeRule& rule() const { return rule_; }
  bool has_keyframe() const { return have_keyframe_; }
  const Pose& last_keyframe() const { return last_keyframe_; }

 private:
  KeyframeRule rule_;
  Pose last_keyframe_ = Pose::Identity();
  int frames_since_ = 0;
  bool have_keyframe_ = false;
};

}  // namespace waymark::odometry
