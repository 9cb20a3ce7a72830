// Self-assessment and recovery (issue 14): one simulated case per failure
// kind. Each runs the default behaviour and checks the frames are right or
// flagged, and runs the same scans with the self-check (or the recovery)
// switched off to show the case does go wrong without it.
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "odometry/frame_check.hpp"
#include "odometry/keyframe_selector.hpp"
#include "odometry/odometry.hpp"
#include "test_odometry_scenes.hpp"

namespace waymark::odometry {
namespace {

using test::pose_xyz_yaw;
using test::rotation_error_deg;
using test::translation_error;

OdometryConfig config() {
  return test::small_spinning_config();
}

OdometryConfig without_self_check() {
  OdometryConfig c = config();
  c.self_check = false;
  return c;
}

OdometryConfig without_recovery() {
  OdometryConfig c = config();
  c.recovery = false;
  return c;
}

struct WalkRun {
  std::vector<FrameResult> frames;
  std::vector<Pose> truth;
  // The largest error of an unflagged frame's step against the true step.
  double worst_unflagged_step_m = 0.0;
  double worst_unflagged_step_deg = 0.0;
  double worst_pose_m = 0.0;  // any frame that registered
  int slid = 0;
  int recovered = 0;
};

WalkRun run_walk(const OdometryConfig& c, const test::Scene& scene, const std::vector<Pose>& truth,
                 double interval_s, const std::vector<int>& dropped = {}) {
  WalkRun out;
  Odometry odometry(c);
  for (std::size_t k = 0; k < truth.size(); ++k) {
    if (std::find(dropped.begin(), dropped.end(), static_cast<int>(k)) != dropped.end()) continue;
    const double stamp = interval_s > 0.0 ? interval_s * static_cast<double>(k + 1) : 0.0;
    out.frames.push_back(odometry.register_scan(
        test::scan_at(scene, truth[k], {}, static_cast<unsigned>(k + 1), stamp)));
    out.truth.push_back(truth[k]);
  }
  for (std::size_t k = 0; k < out.frames.size(); ++k) {
    const FrameResult& r = out.frames[k];
    if (r.has(kSlid)) ++out.slid;
    if (r.has(kRecovered)) ++out.recovered;
    if (r.failed()) continue;
    out.worst_pose_m = std::max(out.worst_pose_m, translation_error(out.truth[k], r.pose));
    if (k == 0 || out.frames[k - 1].failed()) continue;
    const Pose true_step = out.truth[k - 1].inverse() * out.truth[k];
    const Pose step = out.frames[k - 1].pose.inverse() * r.pose;
    out.worst_unflagged_step_m =
        std::max(out.worst_unflagged_step_m, translation_error(true_step, step));
    out.worst_unflagged_step_deg =
        std::max(out.worst_unflagged_step_deg, rotation_error_deg(true_step, step));
  }
  return out;
}

// A hand-held walk at 2 Hz: a few steps straight, one sudden 45 degree
// turn, then straight on again. The frame of the turn starts from a
// prediction 45 degrees short, the one after it from a prediction of
// another 45 degree turn.
std::vector<Pose> sudden_turn_walk() {
  std::vector<Pose> truth;
  Pose p = Pose::Identity();
  for (int k = 0; k < 10; ++k) {
    truth.push_back(p);
    p = p * pose_xyz_yaw(0.3, 0.0, 0.0, k == 4 ? 45.0 : 0.0);
  }
  return truth;
}

TEST(OdometryRecovery, SuddenTurnAtTwoHertz) {
  const test::Scene hall = test::hall_scene();
  const std::vector<Pose> truth = sudden_turn_walk();
  const WalkRun with = run_walk(config(), hall, truth, 0.5);
  for (const FrameResult& r : with.frames) EXPECT_FALSE(r.failed()) << r.index << ": " << r.error;
  EXPECT_LT(with.worst_pose_m, 0.05);
  EXPECT_LT(with.worst_unflagged_step_deg, 0.5);
  EXPECT_GE(with.recovered, 1) << "the turn was registered without any recovery";
  // Without the self-check the same scans leave a step far off, unflagged.
  const WalkRun without = run_walk(without_self_check(), hall, truth, 0.5);
  EXPECT_GT(without.worst_unflagged_step_m + without.worst_unflagged_step_deg / 10.0, 0.05);
}

// A stop after a fast turn (the real Ouster walk's frame 67): a few steps
// straight, then turning 30 degrees a frame, then the hand stops; constant
// velocity predicts another 30 degrees. Detection alone (no recovery) must
// at least flag the frames it cannot register. (The session's first
// registered frame has no session to be judged against: a walk that starts
// with such a turn is not covered.)
TEST(OdometryRecovery, StopAfterFastTurnIsRecoveredOrFlagged) {
  const test::Scene hall = test::hall_scene();
  std::vector<Pose> truth;
  Pose p = Pose::Identity();
  for (int k = 0; k < 11; ++k) {
    truth.push_back(p);
    const bool turning = k >= 3 && k < 7;
    p = p * pose_xyz_yaw(k < 7 ? 0.25 : 0.0, 0.0, 0.0, turning ? 30.0 : 0.0);
  }
  const WalkRun with = run_walk(config(), hall, truth, 0.5);
  for (const FrameResult& r : with.frames) EXPECT_FALSE(r.failed()) << r.index << ": " << r.error;
  EXPECT_LT(with.worst_pose_m, 0.05);
  const WalkRun detect_only = run_walk(without_recovery(), hall, truth, 0.5);
  EXPECT_LT(detect_only.worst_unflagged_step_m, 0.05) << "a slid step went unflagged";
  EXPECT_LT(detect_only.worst_unflagged_step_deg, 1.0);
  const WalkRun without = run_walk(without_self_check(), hall, truth, 0.5);
  EXPECT_GT(without.worst_unflagged_step_m + without.worst_unflagged_step_deg / 10.0, 0.05);
}

// A dropped frame while turning 25 degrees a frame (no timestamps, so the
// prediction cannot scale with time): the scan after the gap has turned
// twice as far as predicted. The walk goes straight for its first steps.
TEST(OdometryRecovery, DroppedFrameWhileTurning) {
  const test::Scene hall = test::hall_scene();
  std::vector<Pose> truth;
  Pose p = Pose::Identity();
  for (int k = 0; k < 11; ++k) {
    truth.push_back(p);
    p = p * pose_xyz_yaw(0.2, 0.0, 0.0, k >= 3 ? 25.0 : 0.0);
  }
  const WalkRun with = run_walk(config(), hall, truth, 0.0, {7});
  for (const FrameResult& r : with.frames) EXPECT_FALSE(r.failed()) << r.index << ": " << r.error;
  EXPECT_LT(with.worst_pose_m, 0.05);
  EXPECT_LT(with.worst_unflagged_step_deg, 0.5);
  const WalkRun without = run_walk(without_self_check(), hall, truth, 0.0, {7});
  EXPECT_GT(without.worst_unflagged_step_m + without.worst_unflagged_step_deg / 10.0, 0.05);
}

// One scan of another place (a small room) in a walk through the hall: it
// must not be reported as registered nor enter the map, and the walk goes
// on tracking after it.
TEST(OdometryRecovery, ScanOfAnotherPlaceIsFlaggedAndKeptOutOfTheMap) {
  const test::Scene hall = test::hall_scene();
  const test::Scene room = test::room_scene();
  const auto walk = [&](const OdometryConfig& c, std::vector<FrameResult>& frames) {
    Odometry odometry(c);
    Pose p = Pose::Identity();
    const Pose step = pose_xyz_yaw(0.3, 0.05, 0.0, 2.0);
    std::vector<Pose> truth;
    for (int k = 0; k < 10; ++k) {
      const test::Scene& where = k == 5 ? room : hall;
      frames.push_back(odometry.register_scan(
          test::scan_at(where, k == 5 ? pose_xyz_yaw(-1.0, 0.3, 0.0, 20.0) : p, {},
                        static_cast<unsigned>(k + 1), 0.1 * (k + 1))));
      truth.push_back(p);
      p = p * step;
    }
    double worst = 0.0;
    for (int k = 6; k < 10; ++k) {
      worst = std::max(worst, translation_error(truth[static_cast<std::size_t>(k)],
                                                frames[static_cast<std::size_t>(k)].pose));
    }
    return worst;
  };
  std::vector<FrameResult> with;
  const double worst_after = walk(config(), with);
  EXPECT_TRUE(with[5].failed()) << "the room scan was reported as registered";
  EXPECT_TRUE(with[5].has(kSlid) || with[5].has(kRegistrationFailed));
  for (int k = 6; k < 10; ++k) {
    EXPECT_FALSE(with[static_cast<std::size_t>(k)].failed())
        << k << ": " << with[static_cast<std::size_t>(k)].error;
  }
  EXPECT_LT(worst_after, 0.05);
  std::vector<FrameResult> without;
  walk(without_self_check(), without);
  EXPECT_FALSE(without[5].failed()) << "the case needs the self-check to be caught";
}

// A featureless stretch (a corridor whose axis nothing fixes): the frames
// are degenerate, which the Hessian's conditioning says, but they fit the
// walls as well as any: the self-check must neither flag them as slid nor
// start recoveries that move them along the axis.
TEST(OdometryRecovery, FeaturelessCorridorIsDegenerateNotSlid) {
  const test::Scene corridor = test::corridor_scene();
  std::vector<Pose> truth;
  for (int k = 0; k < 8; ++k) truth.push_back(pose_xyz_yaw(0.4 * k, 0.0, 0.0, 0.0));
  const WalkRun with = run_walk(config(), corridor, truth, 0.1);
  int degenerate = 0;
  for (std::size_t k = 1; k < with.frames.size(); ++k) {
    const FrameResult& r = with.frames[k];
    EXPECT_FALSE(r.failed()) << k << ": " << r.error;
    EXPECT_FALSE(r.has(kSlid));
    if (r.has(kDegenerate)) ++degenerate;
  }
  EXPECT_GE(degenerate, 5);
  EXPECT_EQ(with.slid, 0);
  EXPECT_EQ(with.recovered, 0);
}

// The verdict is relative to the session: the same score passes against a
// session that fits like it and fails against one that fits much better.
TEST(OdometryFitCheck, VerdictFollowsTheSessionsOwnFits) {
  FitCheckConfig check;
  FitHistory history;
  FitScore good;
  good.points = 1000;
  good.tight_share = 0.9;
  good.residual_sigma_m = 0.02;
  FitScore weak = good;
  weak.tight_share = 0.5;
  FitScore noisy = good;
  noisy.residual_sigma_m = 0.05;
  // Too little history: nothing to judge against yet.
  EXPECT_EQ(judge_fit(weak, history, check), FitVerdict::kGood);
  for (int k = 0; k < 5; ++k) history.add(good);
  EXPECT_EQ(judge_fit(good, history, check), FitVerdict::kGood);
  EXPECT_EQ(judge_fit(weak, history, check), FitVerdict::kPoorOverlap);
  EXPECT_EQ(judge_fit(noisy, history, check), FitVerdict::kSuspect);
  // A session in a sparse scene, whose frames fit like `weak`, accepts it.
  FitHistory sparse;
  for (int k = 0; k < 5; ++k) sparse.add(weak);
  EXPECT_EQ(judge_fit(weak, sparse, check), FitVerdict::kGood);
  good.partner_share = weak.partner_share = noisy.partner_share = 0.95;
  EXPECT_TRUE(fits_clearly_better(good, weak));
  EXPECT_FALSE(fits_clearly_better(weak, good));
  EXPECT_TRUE(fits_clearly_better(good, noisy));  // equal shares: the clearly lower sigma
  EXPECT_FALSE(fits_clearly_better(noisy, good));
}

// A start that fits a hair better than the first registration, within the
// scores' sampling noise, does not replace it; the same gain over many
// more points, or a larger one, does.
TEST(OdometryFitCheck, OnlyAClearlyBetterFitReplacesTheFirst) {
  FitScore first;
  first.points = 2000;
  first.tight_share = 0.80;
  first.wall_share = 0.30;
  first.partner_share = 0.95;
  first.residual_sigma_m = 0.020;
  FitScore hair = first;
  hair.tight_share = 0.805;
  hair.residual_sigma_m = 0.0198;
  EXPECT_FALSE(fits_clearly_better(hair, first));
  FitScore much = first;
  much.tight_share = 0.86;
  much.wall_share = 0.34;
  EXPECT_TRUE(fits_clearly_better(much, first));
  // Equal shares; the sigma 1 % lower is noise over 1900 partners, 30 % is not.
  FitScore tighter = first;
  tighter.residual_sigma_m = 0.0198;
  EXPECT_FALSE(fits_clearly_better(tighter, first));
  tighter.residual_sigma_m = 0.014;
  EXPECT_TRUE(fits_clearly_better(tighter, first));
  // The hair's gain over a hundred times the points is no longer noise.
  hair.points = first.points = 200000;
  EXPECT_TRUE(fits_clearly_better(hair, first));
}

// The scored share at the true pose is high and at a pose turned 30 degrees
// low, against a map of the same hall.
TEST(OdometryFitCheck, ScoreSeparatesTheRightPoseFromATurnedOne) {
  const test::Scene hall = test::hall_scene();
  Odometry odometry(config());
  ASSERT_FALSE(odometry.register_scan(test::scan_at(hall, Pose::Identity(), {}, 1)).failed());
  const PointCloud next = test::scan_at(hall, pose_xyz_yaw(0.2, 0.0, 0.0, 0.0), {}, 2);
  const FrameResult r = odometry.register_scan(next);
  ASSERT_FALSE(r.failed()) << r.error;
  EXPECT_GT(r.fit_share, 0.7);
  EXPECT_GT(r.fit_sigma_m, 0.0);
  EXPECT_LT(r.fit_sigma_m, 0.03);  // the scans' 1 cm noise, plus the map's
}

TEST(OdometryKeyframes, SelectorTakesByDistanceAngleAndCount) {
  KeyframeSelector selector({1.0, 10.0, 4});
  EXPECT_TRUE(selector.offer(Pose::Identity()));  // the first always
  EXPECT_FALSE(selector.offer(pose_xyz_yaw(0.5, 0, 0, 0)));
  EXPECT_TRUE(selector.offer(pose_xyz_yaw(1.05, 0, 0, 0)));   // 1 m
  EXPECT_FALSE(selector.offer(pose_xyz_yaw(1.05, 0, 0, 5)));  // 5 deg
  EXPECT_TRUE(selector.offer(pose_xyz_yaw(1.05, 0, 0, 11)));  // 11 deg
  EXPECT_FALSE(selector.offer(pose_xyz_yaw(1.1, 0, 0, 11)));
  EXPECT_FALSE(selector.offer(pose_xyz_yaw(1.1, 0, 0, 11)));
  EXPECT_FALSE(selector.offer(pose_xyz_yaw(1.1, 0, 0, 11)));
  EXPECT_TRUE(selector.offer(pose_xyz_yaw(1.1, 0, 0, 11)));  // the 4th frame since
  EXPECT_NEAR(selector.last_keyframe().translation().x(), 1.1, 1e-12);
}

}  // namespace
}  // namespace waymark::odometry
