// bench_aerial: UAV-to-LiDAR similarity alignment on trials made from real
// airborne LiDAR (core/aerial/trials.hpp), the height-map method against the
// 3D FPFH path on the same trials. Prints one JSON object.
//
// success: converged (the method claims an answer) and the answer lies
//   within 1 % scale, 1 degree and 1 m (at the source centroid) of the
//   truth. Accuracy figures (ds, rotation, translation) are over successes.
// located: converged and within 5 % scale, 5 degrees and 10 m: the right
//   place, whatever the precision (sparse clouds stop there).
// confident_wrong: converged but not located, the failure that matters.
//
// Sections: autzen_trim, autzen-thin (real, ../shared/data/airborne),
// synthetic (a generated scene, no data needed), simulated (the simulator's
// UAV cloud against its HDL-64 street map; the height-map path there answers
// through its open-ground fallback, and the open-ground path also runs alone
// as "open_ground"), large (synthetic pairs of about
// 110k and 1M points in each cloud, runtime only). Times are this thread's
// CPU time (the machine may be shared) and wall time.
//
//   bench_aerial [--trials N] [--fpfh-trials M] [--sim-trials K] [--data DIR] [--only NAME]
//                [--no-large] [--sim-hm-only] [--min-contrast X] [--candidates N]
//                [--from-truth] [--dump DIR] [--no-surface-stage] [--no-point-stage]
//                [--no-tin-stage] [--verbose]
// (--min-contrast and --candidates override the height-map path's keypoint
// contrast floor and candidates per keypoint, for experiments; --from-truth
// skips its coarse stage and refines from the true similarity, to show what
// the refinement itself reaches; --dump DIR writes the simulated trials'
// height maps and open-ground rasters as PGM images instead of aligning
// them; --sim-hm-only runs only height_map and open_ground there;
// --no-tin-stage drops the sparse clouds' last stage, tin_refine.hpp, from
// every path.)
#include <Eigen/LU>
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "aerial/align_aerial.hpp"
#include "aerial/features.hpp"
#include "aerial/open_ground.hpp"
#include "aerial/trials.hpp"
#include "bench_record.hpp"
#include "bench_support.hpp"

namespace {

using waymark::bench::load_average;
using waymark::bench::max_of;
using waymark::bench::mean;
using waymark::bench::median;
using waymark::bench::thread_cpu_ms;

using Json = nlohmann::ordered_json;
using namespace waymark;

struct Method {
  std::string name;
  aerial::AerialOptions options;
  bool from_truth = false;  // refinement only, started at the true similarity
};

struct Outcome {
  bool converged = false, success = false, located = false;
  aerial::TrialErrors errors;
  aerial::TrialErrors coarse;  // of the coarse estimate, before refinement
  double ms = 0.0, cpu_ms = 0.0;
  std::string reason;
  std::string method;  // the path that answered (height_map, open_ground, fpfh)
};

Outcome run_one(const aerial::Trial& trial, const Method& method, bool verbose,
                const std::string& label) {
  const double cpu_start = thread_cpu_ms();
  aerial::AerialOptions options = method.options;
  if (method.from_truth) options.initial = trial.truth;
  const aerial::AerialResult r = aerial::align_aerial(trial.source, trial.target, options);
  Outcome o;
  o.cpu_ms = thread_cpu_ms() - cpu_start;
  o.ms = r.ms;
  o.converged = r.converged;
  o.reason = r.reason;
  o.method = r.method;
  o.errors = aerial::trial_errors(trial, r.transform);
  o.coarse = aerial::trial_errors(trial, r.coarse);
  const aerial::TrialErrors& e = o.errors;
  o.success = r.converged && e.scale < 0.01 && e.rotation_deg < 1.0 && e.translation_m < 1.0;
  o.located = r.converged && e.scale < 0.05 && e.rotation_deg < 5.0 && e.translation_m < 10.0;
  if (verbose) {
    const aerial::TrialErrors c = aerial::trial_errors(trial, r.coarse);
    const aerial::TrialErrors sf = aerial::trial_errors(trial, r.after_surface);
    std::fprintf(
        stderr,
        "%s %s conv=%d ok=%d ds=%.5f rot=%.4f tr=%.4f (h %.4f) | coarse ds=%.4f rot=%.3f tr=%.3f | "
        "surface ds=%.4f rot=%.3f tr=%.3f | "
        "kp %zu/%zu cand %zu inl %zu corr %.3f fit %.2f rms %.3f obs %.4f tin %zu open %.3f "
        "runner-up %.3f | %.0f ms cpu %.0f (coarse %.0f refine %.0f, %d it) [%s] %s\n",
        label.c_str(), method.name.c_str(), r.converged, o.success, e.scale, e.rotation_deg,
        e.translation_m, e.horizontal_m, c.scale, c.rotation_deg, c.translation_m, sf.scale,
        sf.rotation_deg, sf.translation_m, r.source_keypoints, r.target_keypoints,
        r.candidate_matches, r.matches, r.correlation, r.fitness, r.rms, r.observability,
        r.tin_residuals, r.open_agreement, r.runner_up, r.ms, o.cpu_ms, r.coarse_ms, r.refine_ms,
        r.refine_iterations, r.method.c_str(), r.reason.c_str());
  }
  return o;
}

Json summarise(const std::vector<Outcome>& outcomes) {
  std::vector<double> ds, rot, trans, ms, cpu, located_trans, coarse_ds, coarse_rot, coarse_trans;
  int successes = 0, converged = 0, located = 0, within_bars = 0;
  std::map<std::string, int> reasons, answered_by;
  for (const Outcome& o : outcomes) {
    if (o.converged) ++answered_by[o.method];
    ms.push_back(o.ms);
    cpu.push_back(o.cpu_ms);
    converged += o.converged;
    located += o.located;
    if (o.located) located_trans.push_back(o.errors.translation_m);
    within_bars += o.converged && o.errors.scale <= 0.002 && o.errors.rotation_deg <= 0.05 &&
                   o.errors.translation_m <= 0.05;
    if (!o.converged) ++reasons[o.reason.substr(0, o.reason.find_first_of("(0123456789"))];
    if (!o.success) continue;
    ++successes;
    ds.push_back(o.errors.scale);
    rot.push_back(o.errors.rotation_deg);
    trans.push_back(o.errors.translation_m);
    coarse_ds.push_back(o.coarse.scale);
    coarse_rot.push_back(o.coarse.rotation_deg);
    coarse_trans.push_back(o.coarse.translation_m);
  }
  const double n = static_cast<double>(std::max<std::size_t>(1, outcomes.size()));
  Json j;
  j["trials"] = outcomes.size();
  j["successes"] = successes;
  j["success_rate"] = successes / n;
  j["located"] = located;
  // The issue's accuracy bars on each trial: |ds| <= 0.002, 0.05 deg, 0.05 m.
  j["within_bars"] = within_bars;
  j["confident_wrong"] = converged - located;
  j["declined"] = static_cast<int>(outcomes.size()) - converged;
  j["ds_mean"] = mean(ds);
  j["ds_max"] = max_of(ds);
  j["rotation_deg_mean"] = mean(rot);
  j["rotation_deg_max"] = max_of(rot);
  j["translation_m_mean"] = mean(trans);
  j["translation_m_max"] = max_of(trans);
  j["located_translation_m_median"] = median(located_trans);
  // The coarse stage alone (before refinement), over the same successes:
  // where the two paths differ, as the paper's tables compare them.
  j["coarse_ds_mean"] = mean(coarse_ds);
  j["coarse_rotation_deg_mean"] = mean(coarse_rot);
  j["coarse_translation_m_mean"] = mean(coarse_trans);
  j["cpu_ms_median"] = median(cpu);
  j["cpu_ms_max"] = max_of(cpu);
  j["wall_ms_median"] = median(ms);
  Json r = Json::object();
  for (const auto& [k, v] : reasons) r[k] = v;
  j["declined_reasons"] = r;
  Json by = Json::object();
  for (const auto& [k, v] : answered_by) by[k] = v;
  j["converged_by_path"] = by;
  return j;
}

// Runs `trials` trials through every method (FPFH on the first fpfh_trials
// only); trial t is cut from cloud_for(t).
Json run_section(const std::string& name, int trials, int fpfh_trials,
                 const std::function<const PointCloud&(int)>& cloud_for,
                 const std::vector<Method>& methods, bool verbose) {
  std::vector<std::vector<Outcome>> outcomes(methods.size());
  std::vector<double> source_points, target_points;
  for (int t = 0; t < trials; ++t) {
    const PointCloud& cloud = cloud_for(t);
    const aerial::Trial trial = aerial::make_trial(cloud, static_cast<std::uint64_t>(t + 1));
    source_points.push_back(static_cast<double>(trial.source.size()));
    target_points.push_back(static_cast<double>(trial.target.size()));
    const std::string label = name + "#" + std::to_string(t + 1);
    for (std::size_t m = 0; m < methods.size(); ++m) {
      if (methods[m].name == "open_ground") continue;
      if (methods[m].name != "height_map" && t >= fpfh_trials) continue;
      outcomes[m].push_back(run_one(trial, methods[m], verbose, label));
    }
  }
  Json j;
  j["source_points_median"] = median(source_points);
  j["target_points_median"] = median(target_points);
  for (std::size_t m = 0; m < methods.size(); ++m)
    if (!outcomes[m].empty()) j[methods[m].name] = summarise(outcomes[m]);
  return j;
}

// Writes a cloud's height map as an 8-bit PGM (heights stretched between
// their 2nd and 98th percentiles, empty cells black), for looking at what
// the method sees.
void dump_height_map(const PointCloud& cloud, const std::string& path) {
  std::vector<Eigen::Vector3d> points;
  points.reserve(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i)
    points.push_back((cloud.position(i) - cloud.origin));
  const aerial::HeightMapFeatures f = aerial::build_surface(points);
  const aerial::HeightMap& m = f.map;
  std::vector<float> seen;
  for (std::size_t k = 0; k < m.z.size(); ++k)
    if (m.state[k] != aerial::CellState::kEmpty) seen.push_back(m.z[k]);
  if (seen.empty()) return;
  std::sort(seen.begin(), seen.end());
  const float lo = seen[seen.size() / 50], hi = seen[seen.size() * 49 / 50];
  std::ofstream out(path, std::ios::binary);
  out << "P5\n" << m.width << " " << m.height << "\n255\n";
  for (int y = m.height - 1; y >= 0; --y)
    for (int x = 0; x < m.width; ++x) {
      const std::size_t k = m.index(x, y);
      int v = 0;
      if (m.state[k] != aerial::CellState::kEmpty)
        v = 1 + static_cast<int>(254.0f *
                                 std::clamp((m.z[k] - lo) / std::max(hi - lo, 1e-6f), 0.0f, 1.0f));
      out.put(static_cast<char>(v));
    }
  std::cerr << path << ": " << cloud.size() << " points, spacing " << f.spacing << ", cell "
            << m.cell << ", " << m.width << "x" << m.height << "\n";
}

// Writes a cloud's open-ground raster (open_ground.hpp) as an 8-bit PGM:
// open white, closed grey, unknown black.
void dump_ground_raster(const PointCloud& cloud, bool street, double cell,
                        const std::string& path) {
  std::vector<Eigen::Vector3d> points;
  points.reserve(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) points.push_back(cloud.position(i) - cloud.origin);
  const aerial::GroundRaster r = street ? aerial::street_ground_raster(points, cell)
                                        : aerial::aerial_ground_raster(points, cell);
  std::ofstream out(path, std::ios::binary);
  out << "P5\n" << r.width << " " << r.height << "\n255\n";
  for (int y = r.height - 1; y >= 0; --y)
    for (int x = 0; x < r.width; ++x) {
      const aerial::GroundCell c = r.cells[r.index(x, y)];
      out.put(static_cast<char>(c == aerial::GroundCell::kOpen     ? 255
                                : c == aerial::GroundCell::kClosed ? 110
                                                                   : 0));
    }
  std::cerr << path << ": " << r.width << "x" << r.height << " cell " << r.cell << ", open "
            << r.count(aerial::GroundCell::kOpen) << ", closed "
            << r.count(aerial::GroundCell::kClosed) << "\n";
}

std::filesystem::path data_dir(const std::string& given) {
  if (!given.empty()) return given;
  if (const char* env = std::getenv("WAYMARK_SHARED_DATA")) return env;
  return std::filesystem::path(WAYMARK_SOURCE_DIR) / ".." / "shared" / "data";
}

// Overrides from the command line for experiments (negative: keep the default).
struct Tuning {
  double min_contrast_noise = -1.0;
  int candidates = -1;
  bool from_truth = false;
  bool surface_stage = true, point_stage = true, tin_stage = true;
};

std::vector<Method> methods(const Tuning& tuning) {
  Method hm{"height_map", {}};
  if (tuning.min_contrast_noise >= 0.0)
    hm.options.features.keypoints.min_contrast_noise = tuning.min_contrast_noise;
  if (tuning.candidates > 0) hm.options.candidates_per_keypoint = tuning.candidates;
  hm.from_truth = tuning.from_truth;
  hm.options.surface_stage = tuning.surface_stage;
  hm.options.point_stage = tuning.point_stage;
  hm.options.tin_stage = tuning.tin_stage;
  Method fpfh{"fpfh_3d", {}};
  fpfh.options.method = aerial::AerialMethod::kFpfh;
  fpfh.options.tin_stage = tuning.tin_stage;
  // The 3D path as others run it: no gravity prior, the best consensus
  // taken without the surface check.
  Method plain{"fpfh_3d_plain", {}};
  plain.options.method = aerial::AerialMethod::kFpfh;
  plain.options.max_tilt_deg = 180.0;
  plain.options.verify_surfaces = false;
  plain.options.tin_stage = tuning.tin_stage;
  // The open-ground path alone (the height-map path's fallback), for the
  // simulated street map only.
  Method open{"open_ground", {}};
  open.options.method = aerial::AerialMethod::kOpenGround;
  return {hm, fpfh, plain, open};
}

}  // namespace

int main(int argc, char** argv) {
  int trials = 30, fpfh_trials = 30, sim_trials = 5;
  bool verbose = false, large = true, sim_hm_only = false;
  std::string data, only, dump;
  Tuning tuning;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--trials" && i + 1 < argc) {
      trials = std::atoi(argv[++i]);
    } else if (a == "--fpfh-trials" && i + 1 < argc) {
      fpfh_trials = std::atoi(argv[++i]);
    } else if (a == "--sim-trials" && i + 1 < argc) {
      sim_trials = std::atoi(argv[++i]);
    } else if (a == "--data" && i + 1 < argc) {
      data = argv[++i];
    } else if (a == "--only" && i + 1 < argc) {
      only = argv[++i];
    } else if (a == "--min-contrast" && i + 1 < argc) {
      tuning.min_contrast_noise = std::atof(argv[++i]);
    } else if (a == "--candidates" && i + 1 < argc) {
      tuning.candidates = std::atoi(argv[++i]);
    } else if (a == "--dump" && i + 1 < argc) {
      dump = argv[++i];
    } else if (a == "--no-surface-stage") {
      tuning.surface_stage = false;
    } else if (a == "--no-point-stage") {
      tuning.point_stage = false;
    } else if (a == "--no-tin-stage") {
      tuning.tin_stage = false;
    } else if (a == "--from-truth") {
      tuning.from_truth = true;
    } else if (a == "--no-large") {
      large = false;
    } else if (a == "--sim-hm-only") {
      sim_hm_only = true;
    } else if (a == "--verbose") {
      verbose = true;
    } else {
      std::cerr
          << "usage: bench_aerial [--trials N] [--fpfh-trials M] [--sim-trials K] [--data DIR] "
             "[--only NAME] "
             "[--no-large] [--sim-hm-only] [--min-contrast X] [--candidates N] [--from-truth] "
             "[--dump DIR] [--no-surface-stage] [--no-point-stage] [--no-tin-stage] [--verbose]\n";
      return 2;
    }
  }
  const std::vector<Method> all = methods(tuning);
  Json out;
  out["invocation"] = bench::invocation<Json>(argc, argv);
  out["benchmark"] = "aerial";
  out["success"] = "converged, |s/s_true-1| < 0.01, rotation < 1 deg, translation < 1 m";
  out["located"] = "converged, |s/s_true-1| < 0.05, rotation < 5 deg, translation < 10 m";
  out["time"] = "cpu_ms: this thread's CPU time; wall_ms includes waiting for a shared machine";
  out["load_average_start"] = load_average();

  for (const std::string name : {"autzen_trim", "autzen-thin"}) {
    if (!only.empty() && only != name) continue;
    const std::filesystem::path path = data_dir(data) / "airborne" / (name + ".las");
    if (!std::filesystem::exists(path)) {
      out[name] = {{"skipped", "absent: " + path.string()}};
      continue;
    }
    double unit = 1.0;
    const PointCloud cloud = aerial::load_airborne_metres(path.string(), &unit);
    Json j = run_section(
        name, trials, fpfh_trials, [&](int) -> const PointCloud& { return cloud; }, all, verbose);
    j["file_points"] = cloud.size();
    j["unit_m"] = unit;
    out[name] = j;
  }

  if (only.empty() || only == "synthetic") {
    // A new scene for every trial.
    PointCloud scene;
    out["synthetic"] = run_section(
        "synthetic", trials, fpfh_trials,
        [&](int t) -> const PointCloud& {
          scene = aerial::synthetic_airborne(static_cast<std::uint64_t>(t + 100));
          return scene;
        },
        all, verbose);
  }

  if (only.empty() || only == "simulated") {
    std::vector<std::vector<Outcome>> outcomes(all.size());
    std::vector<double> source_points, target_points;
    for (int t = 0; t < sim_trials; ++t) {
      const aerial::Trial trial = aerial::simulated_street_trial(static_cast<std::uint64_t>(t + 1));
      if (!dump.empty()) {
        const std::string stem = dump + "/simulated" + std::to_string(t + 1);
        dump_height_map(trial.source, stem + "_uav.pgm");
        dump_height_map(trial.target, stem + "_map.pgm");
        dump_ground_raster(trial.source, false, 1.0, stem + "_uav_ground.pgm");
        dump_ground_raster(trial.target, true, 1.0, stem + "_map_ground.pgm");
        continue;
      }
      source_points.push_back(static_cast<double>(trial.source.size()));
      target_points.push_back(static_cast<double>(trial.target.size()));
      for (std::size_t m = 0; m < all.size(); ++m) {
        Method method = all[m];
        if (sim_hm_only && method.name != "height_map" && method.name != "open_ground") continue;
        outcomes[m].push_back(
            run_one(trial, method, verbose, "simulated#" + std::to_string(t + 1)));
      }
    }
    Json j;
    j["what"] = "simulated UAV cloud vs simulated HDL-64 street map, urban scene";
    j["source_points_median"] = median(source_points);
    j["target_points_median"] = median(target_points);
    for (std::size_t m = 0; m < all.size(); ++m)
      if (!outcomes[m].empty()) j[all[m].name] = summarise(outcomes[m]);
    out["simulated"] = j;
  }

  if (large && (only.empty() || only == "large")) {
    // Runtime only: synthetic pairs of about 110k and 1M points in EACH
    // cloud (the recipe of make_trial, but without the irregular thinning,
    // so the source keeps as many points as the target).
    Json sizes = Json::array();
    for (const double side : {390.0, 1300.0}) {
      aerial::SyntheticSceneOptions so;
      so.width = side;
      so.depth = side * 0.7;
      so.density = 2.6;
      so.buildings = static_cast<int>(side * side * 0.7 / 2400.0);
      so.trees = static_cast<int>(side * side * 0.7 / 1700.0);
      const PointCloud cloud = aerial::synthetic_airborne(7, so);
      aerial::TrialOptions to;
      to.keep_min = to.keep_max = 1.0;
      const aerial::Trial trial = aerial::make_trial(cloud, 1, to);
      Json j;
      j["source_points"] = trial.source.size();
      j["target_points"] = trial.target.size();
      for (int repeat = 0; repeat < 2; ++repeat) {  // the second run shows the spread
        const Outcome o = run_one(trial, all[0], verbose, "large#" + std::to_string(side));
        j["converged"] = o.converged;
        j["ds"] = o.errors.scale;
        j["rotation_deg"] = o.errors.rotation_deg;
        j["translation_m"] = o.errors.translation_m;
        j["cpu_ms"].push_back(o.cpu_ms);
        j["wall_ms"].push_back(o.ms);
      }
      sizes.push_back(j);
    }
    out["large"] = sizes;
  }
  out["load_average_end"] = load_average();
  std::cout << out.dump(2) << std::endl;
  return 0;
}
