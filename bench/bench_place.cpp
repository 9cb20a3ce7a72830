// bench_place: place recognition and the pose graph on a simulated urban
// multi-lap drive (core/sim in-process). Prints one JSON object.
//
//   bench_place [--seed N] [--length-m L] [--sensor S] [--spacing-m M]
//               [--db-size N] [--timing-queries N] [--verify-top K]
//               [--odometry-seed N] [--repeat-length-m L] [--repeat-spacing-m M]
//               [--peer-max N]
//
// Sections:
//   drive        the simulated keyframes (urban `loop`: laps round a block,
//                the second half clockwise on the other lane: reversed revisits)
//   recall       recall at 100 % precision of each candidate source, queried in
//                drive order against the keyframes before (same session,
//                the last 30 s skipped); a query is a revisit when a keyframe
//                it may see lies within 5 m, a top candidate is right within 8 m
//   verified     the merged top-K verified with verify_candidate (auto
//                registration + two-way check): loops accepted right / wrong;
//                peer: PCL point-to-point ICP from the same scan-context yaw
//   timing       retrieval only, against `db-size` keyframes (the drive's
//                descriptors plus jittered copies up to that size)
//   graph        ATE of simulated odometry (ground-truth steps with seeded
//                noise and a yaw bias) alone, and after the pose graph with the
//                verified loops (optimised incrementally as loops arrive)
//   repeated     a straight drive over identical blocks (no revisit at all):
//                candidates, what verification accepts (identical blocks do
//                align), what the drift gate and the pose graph then reject
// Tuned on seed 1 (the tests use other seeds).
#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <iostream>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "bench_support.hpp"
#include "features/link3d.hpp"
#include "graph/pose_graph.hpp"
#include "place/place_database.hpp"
#include "place/scan_context.hpp"
#include "place/verify.hpp"
#include "registration/register.hpp"
#include "sim/simulator.hpp"

namespace {

using Json = nlohmann::ordered_json;
using waymark::PointCloud;
using Clock = std::chrono::steady_clock;
namespace place = waymark::place;
namespace graph = waymark::graph;
namespace sim = waymark::sim;
using waymark::bench::percentile;

double ms_since(Clock::time_point t) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t).count();
}

struct Keyframes {
  std::vector<PointCloud> clouds;
  std::vector<Eigen::Isometry3d> poses;  // truth, world
  std::vector<double> times;
  double travelled_m = 0.0;
  double simulate_ms = 0.0;
};

Keyframes simulate(const sim::SimConfig& config, double spacing_m) {
  const auto start = Clock::now();
  sim::Simulation s(config);
  Keyframes k;
  Eigen::Vector3d last(1e12, 0, 0), previous = s.trajectory().at(s.frame_time(0)).translation();
  for (std::size_t i = 0; i < s.frame_count(); ++i) {
    const Eigen::Isometry3d pose = s.trajectory().at(s.frame_time(i));
    k.travelled_m += (pose.translation() - previous).norm();
    previous = pose.translation();
    if ((pose.translation() - last).norm() < spacing_m) continue;
    last = pose.translation();
    k.clouds.push_back(s.frame(i).cloud);
    k.poses.push_back(pose);
    k.times.push_back(s.frame_time(i));
  }
  k.simulate_ms = ms_since(start);
  return k;
}

// One query's outcome for one source: the best candidate's score (lower is
// better) and whether it is right.
struct Scored {
  double score = 0.0;
  bool right = false;
};

// Recall at 100 % precision: accept queries in order of score until the first
// wrong one.
Json recall_at_full_precision(std::vector<Scored> scored, int revisits) {
  std::sort(scored.begin(), scored.end(),
            [](const Scored& a, const Scored& b) { return a.score < b.score; });
  int right = 0;
  double threshold = 0.0;
  for (const Scored& s : scored) {
    if (!s.right) break;
    ++right;
    threshold = s.score;
  }
  int right_any = 0;
  for (const Scored& s : scored) right_any += s.right ? 1 : 0;
  Json j;
  j["revisit_queries"] = revisits;
  j["recall_at_100_precision"] = revisits ? static_cast<double>(right) / revisits : 0.0;
  j["threshold"] = threshold;
  j["top1_right_any_score"] = right_any;
  j["queries_with_candidate"] = scored.size();
  return j;
}

double yaw_of(const Eigen::Matrix3d& r) {
  return std::atan2(r(1, 0), r(0, 0));
}

Eigen::Isometry3d pose_xyyaw(double x, double y, double yaw) {
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  t.translation() = Eigen::Vector3d(x, y, 0.0);
  return t;
}

struct Odometry {
  std::vector<Eigen::Isometry3d> steps;  // measured T_{k-1}_k
  std::vector<Eigen::Isometry3d> chained;
  graph::Matrix6d information;
};

// Ground-truth steps with noise (1 % of the step in translation, 0.05 deg in
// yaw) and a yaw bias of 0.01 deg per metre.
Odometry simulated_odometry(const Keyframes& k, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> n01(0.0, 1.0);
  Odometry o;
  o.chained.push_back(k.poses[0]);
  double sigma_t = 0.0, sigma_r = 0.0;
  for (std::size_t i = 1; i < k.poses.size(); ++i) {
    const Eigen::Isometry3d truth = k.poses[i - 1].inverse() * k.poses[i];
    const double step = truth.translation().norm();
    const double st = 0.01 * step, sr = 0.05 * M_PI / 180.0;
    sigma_t = std::max(sigma_t, st);
    sigma_r = sr;
    const Eigen::Isometry3d noise =
        pose_xyyaw(st * n01(rng), st * n01(rng), sr * n01(rng) + 0.01 * M_PI / 180.0 * step);
    o.steps.push_back(truth * noise);
    o.chained.push_back(o.chained.back() * o.steps.back());
  }
  o.information.setZero();
  o.information.diagonal() << Eigen::Vector3d::Constant(1.0 / (sigma_t * sigma_t)),
      Eigen::Vector3d::Constant(1.0 / (sigma_r * sigma_r));
  return o;
}

double ate(const std::vector<Eigen::Isometry3d>& est, const std::vector<Eigen::Isometry3d>& truth) {
  double s = 0.0;
  for (std::size_t i = 0; i < truth.size(); ++i)
    s += (est[i].translation() - truth[i].translation()).squaredNorm();
  return std::sqrt(s / static_cast<double>(truth.size()));
}

std::string arg(int argc, char** argv, const std::string& name, const std::string& fallback) {
  for (int i = 1; i + 1 < argc; ++i)
    if (argv[i] == "--" + name) return argv[i + 1];
  return fallback;
}

struct Loop {
  std::size_t candidate, query;
  Eigen::Matrix4d T;
  graph::Matrix6d information;
  bool right;
};

}  // namespace

int main(int argc, char** argv) {
  const auto seed = static_cast<std::uint64_t>(std::stoull(arg(argc, argv, "seed", "1")));
  const double length_m = std::stod(arg(argc, argv, "length-m", "1200"));
  const std::string sensor = arg(argc, argv, "sensor", "hdl32");
  const double spacing_m = std::stod(arg(argc, argv, "spacing-m", "6"));
  const int db_size = std::stoi(arg(argc, argv, "db-size", "10000"));
  const int timing_queries = std::stoi(arg(argc, argv, "timing-queries", "300"));
  const int verify_top = std::stoi(arg(argc, argv, "verify-top", "1"));
  // PCL point-to-point ICP on whole scans costs seconds a pair: a sample.
  const int peer_max = std::stoi(arg(argc, argv, "peer-max", "15"));
  const auto odometry_seed =
      static_cast<std::uint32_t>(std::stoul(arg(argc, argv, "odometry-seed", "2")));
  const double repeat_length_m = std::stod(arg(argc, argv, "repeat-length-m", "2000"));
  const double repeat_spacing_m = std::stod(arg(argc, argv, "repeat-spacing-m", "20"));
  const std::vector<double> lateral = {-3.2, 3.2};
  constexpr double kRevisitM = 5.0, kRightM = 8.0;

  Json out;
  out["bench"] = "place";
  Json settings;
  settings["seed"] = seed;
  settings["scene"] = "urban";
  settings["trajectory"] = "loop";
  settings["sensor"] = sensor;
  settings["length_m"] = length_m;
  settings["keyframe_spacing_m"] = spacing_m;
  settings["db_size"] = db_size;
  settings["timing_queries"] = timing_queries;
  settings["verify_top"] = verify_top;
  settings["peer_max"] = peer_max;
  settings["odometry_seed"] = odometry_seed;
  settings["lateral_shifts_m"] = lateral;
  settings["revisit_m"] = kRevisitM;
  settings["right_m"] = kRightM;
  settings["repeat_length_m"] = repeat_length_m;
  settings["repeat_spacing_m"] = repeat_spacing_m;
  settings["files"] = Json::array();  // everything simulated in-process
  settings["load_before"] = waymark::bench::load_average();
  out["settings"] = settings;

  sim::SimConfig config;
  config.scene = "urban";
  config.sensor = sensor;
  config.trajectory = "loop";
  config.length_m = length_m;
  config.seed = seed;
  config.deskew = true;
  config.threads = 1;
  const Keyframes k = simulate(config, spacing_m);
  const std::size_t n = k.clouds.size();
  {
    Json d;
    d["keyframes"] = n;
    d["travelled_m"] = k.travelled_m;
    d["simulate_ms"] = k.simulate_ms;
    out["drive"] = d;
  }

  // Descriptors.
  place::PlaceDatabase db;
  std::vector<std::vector<place::ScanContext>> contexts(n);
  std::vector<waymark::features::Link3dFeatures> features(n);
  std::vector<double> describe_ms, link3d_ms;
  for (std::size_t i = 0; i < n; ++i) {
    auto t = Clock::now();
    contexts[i] = db.describe(k.clouds[i], lateral);
    describe_ms.push_back(ms_since(t) / 3.0);
    t = Clock::now();
    features[i] = waymark::features::extract_link3d(k.clouds[i]);
    link3d_ms.push_back(ms_since(t));
  }

  // Sequential queries.
  const place::PlaceOptions& po = db.options();
  std::vector<Scored> sc_plain, sc_aug, bow;
  int revisits = 0;
  std::vector<std::vector<place::PlaceCandidate>> merged(n);
  std::vector<char> is_revisit(n, 0);
  const auto right = [&](std::size_t q, std::int64_t c) {
    return (k.poses[static_cast<std::size_t>(c)].translation() - k.poses[q].translation()).norm() <
           kRightM;
  };
  for (std::size_t i = 0; i < n; ++i) {
    for (std::size_t j = 0; j < i; ++j) {
      if (k.times[j] > k.times[i] - po.exclude_recent_s) break;
      if ((k.poses[j].translation() - k.poses[i].translation()).norm() < kRevisitM) {
        is_revisit[i] = 1;
        break;
      }
    }
    revisits += is_revisit[i];
    place::PlaceQuery q;
    q.id = static_cast<std::int64_t>(i);
    q.session = 1;
    q.time = k.times[i];
    q.contexts = {contexts[i][0]};
    auto c = db.query(q);
    if (!c.empty() && c.front().source != "bow")
      sc_plain.push_back({c.front().distance, right(i, c.front().id)});
    q.contexts = contexts[i];
    c = db.query(q);
    if (!c.empty() && c.front().source != "bow")
      sc_aug.push_back({c.front().distance, right(i, c.front().id)});
    q.contexts.clear();
    q.link3d = features[i].descriptors;
    c = db.query(q);
    if (!c.empty())
      bow.push_back({-static_cast<double>(c.front().bow_votes), right(i, c.front().id)});
    q.contexts = contexts[i];
    merged[i] = db.query(q);
    db.add({static_cast<std::int64_t>(i), 1, k.times[i], contexts[i][0], features[i].descriptors});
  }
  {
    Json r;
    r["scan_context"] = recall_at_full_precision(sc_plain, revisits);
    r["scan_context_lateral_augmented"] = recall_at_full_precision(sc_aug, revisits);
    r["link3d_bow"] = recall_at_full_precision(bow, revisits);
    r["describe_ms_median"] = waymark::bench::median(describe_ms);
    r["link3d_ms_median"] = waymark::bench::median(link3d_ms);
    out["recall"] = r;
  }

  // Verification of the merged top-K; the peer (PCL ICP from the SC yaw) on the
  // same first scan-context candidate.
  std::vector<Loop> loops;
  int verified = 0, accepted_right = 0, accepted_wrong = 0, revisit_found = 0;
  int peer_tried = 0, peer_right = 0, peer_wrong = 0;
  std::vector<double> verify_ms, peer_ms;
  Json wrong_errors = Json::array();  // [m, deg, distance apart m] of accepted wrong loops
  for (std::size_t i = 0; i < n; ++i) {
    bool found = false;
    int tried = 0;
    for (const auto& c : merged[i]) {
      if (tried >= verify_top) break;
      ++tried;
      ++verified;
      const std::size_t j = static_cast<std::size_t>(c.id);
      const place::Verification v = place::verify_candidate(k.clouds[i], k.clouds[j], c);
      verify_ms.push_back(v.ms);
      if (!v.accepted) continue;
      const Eigen::Isometry3d truth = k.poses[j].inverse() * k.poses[i];
      const Eigen::Isometry3d err = truth.inverse() * Eigen::Isometry3d(v.T_candidate_query);
      const bool ok =
          err.translation().norm() < 0.5 && std::abs(yaw_of(err.linear())) < 2.0 * M_PI / 180.0;
      (ok ? accepted_right : accepted_wrong)++;
      if (!ok) {
        wrong_errors.push_back({err.translation().norm(),
                                std::abs(yaw_of(err.linear())) * 180.0 / M_PI,
                                (k.poses[j].translation() - k.poses[i].translation()).norm()});
      }
      loops.push_back({j, i, v.T_candidate_query, v.information, ok});
      if (ok && is_revisit[i]) found = true;
      break;
    }
    revisit_found += found ? 1 : 0;
    // Peer on the first scan-context candidate (every few queries).
    for (const auto& c : merged[i]) {
      if (!c.has_yaw || peer_tried >= peer_max || i % 4 != 0) continue;
      waymark::registration::RegisterOptions reg;
      reg.method = waymark::registration::Method::kIcp;
      Eigen::Matrix4d guess = Eigen::Matrix4d::Identity();
      guess.topLeftCorner<3, 3>() =
          Eigen::AngleAxisd(c.yaw_rad, Eigen::Vector3d::UnitZ()).toRotationMatrix();
      reg.initial = guess;
      const auto t = Clock::now();
      const auto r = waymark::registration::register_clouds(
          k.clouds[i], k.clouds[static_cast<std::size_t>(c.id)], reg);
      peer_ms.push_back(ms_since(t));
      ++peer_tried;
      if (r.converged) {
        const Eigen::Isometry3d truth =
            k.poses[static_cast<std::size_t>(c.id)].inverse() * k.poses[i];
        const Eigen::Isometry3d err = truth.inverse() * Eigen::Isometry3d(r.transform);
        const bool ok =
            err.translation().norm() < 0.5 && std::abs(yaw_of(err.linear())) < 2.0 * M_PI / 180.0;
        (ok ? peer_right : peer_wrong)++;
      }
      break;
    }
  }
  {
    Json v;
    v["verifications"] = verified;
    v["accepted_right"] = accepted_right;
    v["accepted_wrong"] = accepted_wrong;
    v["accepted_wrong_errors_m_deg_apart_m"] = wrong_errors;
    v["precision"] = accepted_right + accepted_wrong
                         ? static_cast<double>(accepted_right) / (accepted_right + accepted_wrong)
                         : 0.0;
    v["revisit_queries"] = revisits;
    v["revisits_closed"] = revisit_found;
    v["recall"] = revisits ? static_cast<double>(revisit_found) / revisits : 0.0;
    v["verify_ms_median"] = waymark::bench::median(verify_ms);
    v["verify_ms_p99"] = percentile(verify_ms, 0.99);
    Json p;
    p["method"] = "PCL point-to-point ICP (registration kIcp) from the scan-context yaw";
    p["tried"] = peer_tried;
    p["converged_right"] = peer_right;
    p["converged_wrong"] = peer_wrong;
    p["ms_median"] = waymark::bench::median(peer_ms);
    p["ms_p99"] = percentile(peer_ms, 0.99);
    v["peer"] = p;
    out["verified"] = v;
  }

  // Retrieval timing against db_size keyframes.
  {
    std::mt19937 rng(static_cast<std::uint32_t>(seed) + 100);
    std::uniform_real_distribution<float> jitter(0.85f, 1.15f);
    std::normal_distribution<float> djitter(0.0f, 0.1f);
    place::PlaceDatabase big;
    for (int e = 0; e < db_size; ++e) {
      const std::size_t src = static_cast<std::size_t>(e) % n;
      place::PlaceEntry entry;
      entry.id = e;
      entry.session = 1 + e / static_cast<int>(n);
      entry.time = static_cast<double>(e);
      entry.context = contexts[src][0];
      if (e >= static_cast<int>(n)) {
        for (float& v : entry.context.cells) v *= jitter(rng);
        place::update_keys(entry.context);
      }
      entry.link3d = features[src].descriptors;
      if (e >= static_cast<int>(n)) {
        for (auto& d : entry.link3d)
          for (float& v : d)
            if (v > 0.0f) v = std::max(0.01f, v + djitter(rng));
      }
      big.add(entry);
    }
    std::vector<double> sc_ms, sc_aug_ms, bow_ms;
    for (int t = 0; t < timing_queries; ++t) {
      const std::size_t i = static_cast<std::size_t>(t) % n;
      place::PlaceQuery q;
      q.id = -1;
      q.session = 0;
      q.time = 0.0;
      q.contexts = {contexts[i][0]};
      auto s = Clock::now();
      big.query(q);
      sc_ms.push_back(ms_since(s));
      q.contexts = contexts[i];
      s = Clock::now();
      big.query(q);
      sc_aug_ms.push_back(ms_since(s));
      q.contexts.clear();
      q.link3d = features[i].descriptors;
      s = Clock::now();
      big.query(q);
      bow_ms.push_back(ms_since(s));
    }
    Json t;
    t["keyframes"] = big.size();
    t["fill"] =
        "the drive's descriptors, then copies with cells x U(0.85,1.15) and LinK3D bins + N(0,0.1 "
        "m)";
    t["scan_context_ms_median"] = waymark::bench::median(sc_ms);
    t["scan_context_ms_p99"] = percentile(sc_ms, 0.99);
    t["scan_context_augmented_ms_median"] = waymark::bench::median(sc_aug_ms);
    t["scan_context_augmented_ms_p99"] = percentile(sc_aug_ms, 0.99);
    t["bow_ms_median"] = waymark::bench::median(bow_ms);
    t["bow_ms_p99"] = percentile(bow_ms, 0.99);
    t["note"] = "retrieval only; verification cost is in verified.verify_ms_*";
    out["timing"] = t;
  }

  // Pose graph: odometry alone vs with the verified loops (incremental).
  {
    const Odometry odo = simulated_odometry(k, odometry_seed);
    graph::PoseGraph g;
    std::size_t next_loop = 0;
    std::vector<Loop> sorted = loops;
    std::sort(sorted.begin(), sorted.end(),
              [](const Loop& a, const Loop& b) { return a.query < b.query; });
    double optimise_ms = 0.0, worst_ms = 0.0;
    int optimisations = 0;
    std::size_t moved_total = 0, rejected_right = 0, rejected_wrong = 0;
    graph::OptimizeReport last;
    for (std::size_t i = 0; i < n; ++i) {
      if (i == 0) {
        (void)g.add_node(0, odo.chained[0], k.times[0]);
      } else {
        const Eigen::Isometry3d estimate =
            *g.pose(static_cast<graph::NodeId>(i - 1)) * odo.steps[i - 1];
        (void)g.add_node(static_cast<graph::NodeId>(i), estimate, k.times[i]);
        (void)g.add_odometry(static_cast<graph::NodeId>(i - 1), static_cast<graph::NodeId>(i),
                             odo.steps[i - 1], odo.information);
      }
      bool any = false;
      while (next_loop < sorted.size() && sorted[next_loop].query == i) {
        const Loop& l = sorted[next_loop++];
        (void)g.add_loop(static_cast<graph::NodeId>(l.candidate),
                         static_cast<graph::NodeId>(l.query), Eigen::Isometry3d(l.T),
                         l.information);
        any = true;
      }
      if (any) {
        last = g.optimize();
        optimise_ms += last.ms;
        worst_ms = std::max(worst_ms, last.ms);
        ++optimisations;
        moved_total += last.moved.size();
      }
    }
    for (const auto& r : last.rejected_loops)
      (sorted[r.index].right ? rejected_right : rejected_wrong)++;
    std::vector<Eigen::Isometry3d> optimised(n);
    for (std::size_t i = 0; i < n; ++i) optimised[i] = *g.pose(static_cast<graph::NodeId>(i));
    Json j;
    j["odometry_model"] =
        "truth steps x noise: 1 % of the step (x, y), 0.05 deg yaw, yaw bias 0.01 deg/m";
    j["ate_odometry_m"] = ate(odo.chained, k.poses);
    j["ate_optimised_m"] = ate(optimised, k.poses);
    j["loops"] = sorted.size();
    j["loops_rejected_right"] = rejected_right;
    j["loops_rejected_wrong"] = rejected_wrong;
    j["optimisations"] = optimisations;
    j["optimise_ms_total"] = optimise_ms;
    j["optimise_ms_worst"] = worst_ms;
    j["moved_per_optimisation_mean"] =
        optimisations ? static_cast<double>(moved_total) / optimisations : 0.0;
    j["last_gnc_steps"] = last.gnc_steps;
    out["graph"] = j;
  }

  // Repeated identical blocks, straight drive: every candidate is false.
  if (repeat_length_m > 0) {
    sim::SimConfig rc = config;
    rc.repeat_blocks = arg(argc, argv, "repeat-blocks", "1") != "0";
    rc.trajectory = "straight";
    rc.length_m = repeat_length_m;
    const Keyframes r = simulate(rc, repeat_spacing_m);
    place::PlaceDatabase rdb;
    int candidates = 0, verified_false = 0, gate_false = 0;
    const Odometry odo = simulated_odometry(r, odometry_seed + 1);
    graph::PoseGraph g;
    std::vector<double> rv_ms;
    for (std::size_t i = 0; i < r.clouds.size(); ++i) {
      if (i == 0) {
        (void)g.add_node(0, odo.chained[0], r.times[0]);
      } else {
        (void)g.add_node(static_cast<graph::NodeId>(i), odo.chained[i], r.times[i]);
        (void)g.add_odometry(static_cast<graph::NodeId>(i - 1), static_cast<graph::NodeId>(i),
                             odo.steps[i - 1], odo.information);
      }
      place::PlaceQuery q;
      q.id = static_cast<std::int64_t>(i);
      q.session = 1;
      q.time = r.times[i];
      q.contexts = rdb.describe(r.clouds[i], lateral);
      const auto c = rdb.query(q);
      rdb.add({static_cast<std::int64_t>(i), 1, r.times[i], q.contexts[0], {}});
      if (c.empty()) continue;
      ++candidates;
      const std::size_t j = static_cast<std::size_t>(c.front().id);
      const place::Verification v = place::verify_candidate(r.clouds[i], r.clouds[j], c.front());
      rv_ms.push_back(v.ms);
      if (!v.accepted) continue;
      ++verified_false;
      // Drift gate: 2 m + 5 % of the distance driven between them.
      const double driven =
          std::abs(odo.chained[i].translation().x() - odo.chained[j].translation().x());
      const double off =
          place::loop_discrepancy_m(odo.chained[i], odo.chained[j], v.T_candidate_query);
      if (off <= 2.0 + 0.05 * driven) ++gate_false;
      (void)g.add_loop(static_cast<graph::NodeId>(j), static_cast<graph::NodeId>(i),
                       Eigen::Isometry3d(v.T_candidate_query), v.information);
    }
    const graph::OptimizeReport gr = g.optimize();
    Json j;
    j["repeat_blocks"] = rc.repeat_blocks;
    j["keyframes"] = r.clouds.size();
    j["travelled_m"] = r.travelled_m;
    j["queries_with_candidate"] = candidates;
    j["false_loops_verified"] = verified_false;
    j["false_loops_past_drift_gate"] = gate_false;
    j["false_loops_added_to_graph_without_gate"] = g.loop_edges();
    j["false_loops_rejected_by_graph"] = gr.rejected_loops.size();
    j["false_loops_kept_by_graph"] = gr.loops_used;
    j["verify_ms_median"] = waymark::bench::median(rv_ms);
    out["repeated"] = j;
  }
  out["load_after"] = waymark::bench::load_average();
  std::cout << out.dump(2) << std::endl;
  return 0;
}
