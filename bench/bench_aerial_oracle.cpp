// bench_aerial_oracle: where the minimum of each refinement cost lies on the
// aerial trials (core/aerial/trials.hpp). Every cost is minimised starting
// AT the true similarity, so the error it ends with is the floor that cost
// sets, whatever the coarse stage does. Prints one JSON object.
//
// Costs (source = UAV-like cloud, target = LiDAR-like):
//   point_to_plane   the height-map path's last stage (nearest target
//                    points, local planes), as align_aerial runs it
//   surface+points   align_aerial's refinement from the truth without the
//                    TIN stage (as it was), and with it (as it is)
//   tin_*            against TINs (tin.hpp): one_way = source points against
//                    the target's TIN, symmetric = also target points against
//                    the source's; normal = distance along the triangle's
//                    normal, vertical = height difference (gravity known);
//                    all = every triangle, planar = only triangles inside
//                    larger planes (roofs, ground, slopes; not edges),
//                    within --tolerance (default align_aerial's, 1 m)
//
//   bench_aerial_oracle [--trials N] [--only autzen-thin|autzen_trim] [--data DIR]
//                       [--tolerance M] [--verbose]
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "aerial/align_aerial.hpp"
#include "aerial/height_map.hpp"
#include "aerial/tin_refine.hpp"
#include "aerial/trials.hpp"
#include "bench_record.hpp"
#include "bench_support.hpp"

namespace {

using waymark::bench::max_of;
using waymark::bench::mean;
using waymark::bench::median;
using waymark::bench::thread_cpu_ms;

using Json = nlohmann::ordered_json;
using namespace waymark;

struct Local {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector3d> points;
};

Local to_local(const PointCloud& cloud) {
  Local l;
  for (std::size_t i = 0; i < cloud.size(); ++i) l.centre += cloud.position(i);
  l.centre /= static_cast<double>(std::max<std::size_t>(1, cloud.size()));
  for (std::size_t i = 0; i < cloud.size(); ++i) l.points.push_back(cloud.position(i) - l.centre);
  return l;
}

Similarity from_matrix(const Eigen::Matrix4d& m) {
  Similarity s;
  s.scale = std::cbrt(m.topLeftCorner<3, 3>().determinant());
  s.rotation = m.topLeftCorner<3, 3>() / s.scale;
  s.translation = m.topRightCorner<3, 1>();
  return s;
}

// Between the local frames: p_t - c_t = s R (p_s - c_s) + (s R c_s + t - c_t).
Similarity local_model(const Similarity& absolute, const Local& source, const Local& target) {
  Similarity m = absolute;
  m.translation =
      absolute.translation + absolute.scale * (absolute.rotation * source.centre) - target.centre;
  return m;
}

Similarity absolute_model(const Similarity& local, const Local& source, const Local& target) {
  Similarity m = local;
  m.translation =
      target.centre + local.translation - local.scale * (local.rotation * source.centre);
  return m;
}

struct Cost {
  std::string name;
  bool tin = false;
  aerial::TinRefineOptions tin_options;
  bool surface_stage = false;  // align_aerial paths only
  bool tin_stage = false;      // align_aerial paths only
};

std::vector<Cost> costs(double tolerance) {
  std::vector<Cost> out{{"point_to_plane", false, {}, false, false},
                        {"surface+points", false, {}, true, false},
                        {"surface+points+tin (align_aerial)", false, {}, true, true}};
  for (const bool symmetric : {false, true})
    for (const bool vertical : {false, true})
      for (const bool planar : {false, true}) {
        Cost c;
        c.tin = true;
        c.tin_options.symmetric = symmetric;
        c.tin_options.vertical = vertical;
        c.tin_options.planar_only = planar;
        c.tin_options.planar_tolerance = tolerance;
        c.name = std::string("tin_") + (symmetric ? "symmetric" : "one_way") + "_" +
                 (vertical ? "vertical" : "normal") + "_" + (planar ? "planar" : "all");
        out.push_back(c);
      }
  return out;
}

// The target's planar triangles (as the TIN costs see them) and those of
// them sloping at least 5 degrees: only slopes locate a cloud horizontally.
void count_planar(const std::vector<Eigen::Vector3d>& target, double tolerance,
                  std::vector<double>& planar, std::vector<double>& sloped) {
  aerial::TinOptions o;
  o.max_edge = aerial::TinRefineOptions{}.max_edge_spacings * aerial::point_spacing(target);
  o.planar_tolerance = tolerance;
  const aerial::Tin tin(target, o);
  double p = 0, s = 0;
  for (std::size_t t = 0; t < tin.size(); ++t) {
    if (!tin.triangle(t).planar) continue;
    ++p;
    s += tin.triangle(t).normal.z() < std::cos(5.0 * M_PI / 180.0);
  }
  planar.push_back(p);
  sloped.push_back(s);
}

struct Row {
  std::vector<double> ds, rot, trans, cpu, planar_s, planar_t, residuals, sigma;
  int within = 0, failed = 0;
};

void run_trial(const aerial::Trial& trial, const std::vector<Cost>& cs, double tolerance,
               std::vector<Row>& rows, bool verbose, int index) {
  const Local source = to_local(trial.source), target = to_local(trial.target);
  const Similarity truth_local = local_model(from_matrix(trial.truth), source, target);
  for (std::size_t c = 0; c < cs.size(); ++c) {
    const double cpu0 = thread_cpu_ms();
    Eigen::Matrix4d estimate;
    bool ok = true;
    double planar_s = 0, planar_t = 0, residual_count = 0, sigma = 0;
    if (cs[c].tin) {
      const aerial::TinRefineResult r =
          aerial::refine_on_tins(source.points, target.points, truth_local, cs[c].tin_options);
      ok = r.ok;
      estimate = absolute_model(r.model, source, target).matrix();
      planar_s = static_cast<double>(r.source_planar);
      planar_t = static_cast<double>(r.target_planar);
      residual_count = static_cast<double>(r.residuals);
      sigma = r.horizontal_sigma;
    } else {
      aerial::AerialOptions o;
      o.initial = trial.truth;
      o.surface_stage = cs[c].surface_stage;
      o.tin_stage = cs[c].tin_stage;
      o.tin_planar_tolerance = tolerance;
      const aerial::AerialResult r = aerial::align_aerial(trial.source, trial.target, o);
      ok = r.converged;
      estimate = r.transform;
    }
    const double cpu = thread_cpu_ms() - cpu0;
    const aerial::TrialErrors e = aerial::trial_errors(trial, estimate);
    Row& row = rows[c];
    if (!ok) ++row.failed;
    row.ds.push_back(e.scale);
    row.rot.push_back(e.rotation_deg);
    row.trans.push_back(e.translation_m);
    row.cpu.push_back(cpu);
    row.planar_s.push_back(planar_s);
    row.planar_t.push_back(planar_t);
    row.residuals.push_back(residual_count);
    row.sigma.push_back(sigma);
    row.within += ok && e.scale <= 0.002 && e.rotation_deg <= 0.05 && e.translation_m <= 0.05;
    if (verbose)
      std::fprintf(stderr,
                   "#%d %-32s ok=%d ds=%.5f rot=%.4f tr=%.3f (h %.3f) planar %g/%g res %g sigma_h "
                   "%.3f cpu %.0f\n",
                   index, cs[c].name.c_str(), ok, e.scale, e.rotation_deg, e.translation_m,
                   e.horizontal_m, planar_s, planar_t, residual_count, sigma, cpu);
  }
}

Json summary(const Row& r) {
  Json j;
  j["within_bars"] = r.within;  // and the cost could be evaluated (ok)
  j["not_ok"] = r.failed;       // too few residuals: the model is left at the truth
  j["translation_m_median"] = median(r.trans);
  j["translation_m_mean"] = mean(r.trans);
  j["translation_m_max"] = max_of(r.trans);
  j["rotation_deg_median"] = median(r.rot);
  j["rotation_deg_mean"] = mean(r.rot);
  j["ds_median"] = median(r.ds);
  j["ds_mean"] = mean(r.ds);
  j["planar_triangles_source_median"] = median(r.planar_s);
  j["planar_triangles_target_median"] = median(r.planar_t);
  j["residuals_median"] = median(r.residuals);
  // What the residuals themselves predict for the horizontal position (1 sigma).
  j["predicted_horizontal_sigma_m_median"] = median(r.sigma);
  j["cpu_ms_median"] = median(r.cpu);
  return j;
}

std::filesystem::path data_dir(const std::string& given) {
  if (!given.empty()) return given;
  if (const char* env = std::getenv("WAYMARK_SHARED_DATA")) return env;
  return std::filesystem::path(WAYMARK_SOURCE_DIR) / ".." / "shared" / "data";
}

}  // namespace

int main(int argc, char** argv) {
  int trials = 30;
  double tolerance = aerial::AerialOptions{}.tin_planar_tolerance;
  bool verbose = false;
  std::string data, only = "autzen-thin";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--trials" && i + 1 < argc) {
      trials = std::atoi(argv[++i]);
    } else if (a == "--only" && i + 1 < argc) {
      only = argv[++i];
    } else if (a == "--data" && i + 1 < argc) {
      data = argv[++i];
    } else if (a == "--tolerance" && i + 1 < argc) {
      tolerance = std::atof(argv[++i]);
    } else if (a == "--verbose") {
      verbose = true;
    } else {
      std::cerr << "usage: bench_aerial_oracle [--trials N] [--only autzen-thin|autzen_trim] "
                   "[--data DIR] [--tolerance M] [--verbose]\n";
      return 2;
    }
  }
  const std::filesystem::path path = data_dir(data) / "airborne" / (only + ".las");
  Json out;
  out["invocation"] = bench::invocation<Json>(argc, argv);
  // Every cost here starts from the true similarity, whatever the flags.
  out["invocation"]["truth_seeded"] = true;
  out["benchmark"] = "aerial_oracle";
  out["what"] = "each cost minimised from the true similarity; errors = where its minimum lies";
  out["bars"] = "|ds| <= 0.002, rotation <= 0.05 deg, translation <= 0.05 m";
  out["data"] = only;
  if (!std::filesystem::exists(path)) {
    out["skipped"] = "absent: " + path.string();
    std::cout << out.dump(2) << std::endl;
    return 0;
  }
  const PointCloud cloud = aerial::load_airborne_metres(path.string());
  const std::vector<Cost> cs = costs(tolerance);
  std::vector<Row> rows(cs.size());
  std::vector<double> source_points, target_points, planar, sloped;
  for (int t = 0; t < trials; ++t) {
    const aerial::Trial trial = aerial::make_trial(cloud, static_cast<std::uint64_t>(t + 1));
    source_points.push_back(static_cast<double>(trial.source.size()));
    target_points.push_back(static_cast<double>(trial.target.size()));
    count_planar(to_local(trial.target).points, tolerance, planar, sloped);
    run_trial(trial, cs, tolerance, rows, verbose, t + 1);
  }
  out["trials"] = trials;
  out["planar_tolerance_m"] = tolerance;
  out["source_points_median"] = median(source_points);
  out["target_points_median"] = median(target_points);
  out["target_planar_triangles_median"] = median(planar);
  out["target_planar_sloped_5deg_median"] = median(sloped);
  Json table = Json::object();
  for (std::size_t c = 0; c < cs.size(); ++c) table[cs[c].name] = summary(rows[c]);
  out["costs"] = table;
  std::cout << out.dump(2) << std::endl;
  return 0;
}
