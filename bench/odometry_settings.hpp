#pragma once
// `--set KEY=VALUE` for the odometry benches (bench_odometry,
// bench_odometry_sim): one table of the settings a sweep may change, so both
// benches take the same names. A few settings answer to a second, shorter
// name that earlier runs (docs/odometry-real-data.md) used.
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "odometry/odometry.hpp"

namespace waymark::bench {

struct OdometrySetting {
  std::vector<std::string> names;
  void (*apply)(odometry::OdometryConfig&, double);
};

inline const std::vector<OdometrySetting>& odometry_settings() {
  using odometry::OdometryConfig;
  using Set = void (*)(OdometryConfig&, double);
  static const std::vector<OdometrySetting> settings = {
      // Preprocessing and sampling.
      {{"voxel"}, Set([](OdometryConfig& c, double v) { c.voxel_size_m = v; })},
      {{"min_range"}, Set([](OdometryConfig& c, double v) { c.min_range_m = v; })},
      {{"max_range"}, Set([](OdometryConfig& c, double v) { c.max_range_m = v; })},
      {{"wide_max_range"}, Set([](OdometryConfig& c, double v) { c.wide_max_range_m = v; })},
      {{"map_sample_factor", "map_factor"},
       Set([](OdometryConfig& c, double v) { c.map_sample_factor = v; })},
      {{"source_sample_factor", "source_factor"},
       Set([](OdometryConfig& c, double v) { c.source_sample_factor = v; })},
      {{"min_source_points", "min_source"},
       Set([](OdometryConfig& c, double v) { c.min_source_points = static_cast<std::size_t>(v); })},
      // Deskew: 0 off, anything else auto; deskew_mode takes the DeskewMode value.
      {{"deskew"}, Set([](OdometryConfig& c, double v) {
         c.deskew.mode = v != 0.0 ? odometry::DeskewMode::kAuto : odometry::DeskewMode::kOff;
       })},
      {{"deskew_mode"}, Set([](OdometryConfig& c, double v) {
         c.deskew.mode = static_cast<odometry::DeskewMode>(static_cast<int>(v));
       })},
      {{"deskew_reference"}, Set([](OdometryConfig& c, double v) { c.deskew.reference = v; })},
      {{"register_at"}, Set([](OdometryConfig& c, double v) { c.deskew.register_at = v; })},
      {{"sweep_fraction"}, Set([](OdometryConfig& c, double v) { c.deskew.sweep_fraction = v; })},
      {{"clockwise"}, Set([](OdometryConfig& c, double v) { c.deskew.clockwise = v != 0.0; })},
      // Normals and the range image.
      {{"rows"},
       Set([](OdometryConfig& c, double v) { c.range_image.rows = static_cast<int>(v); })},
      {{"cols"},
       Set([](OdometryConfig& c, double v) { c.range_image.cols = static_cast<int>(v); })},
      {{"normal_steps"},
       Set([](OdometryConfig& c, double v) { c.range_normals.steps = static_cast<int>(v); })},
      {{"max_curvature"}, Set([](OdometryConfig& c, double v) {
         c.range_normals.max_curvature = static_cast<float>(v);
       })},
      {{"min_off_line_weight"}, Set([](OdometryConfig& c, double v) {
         c.range_normals.min_off_line_weight = static_cast<float>(v);
       })},
      {{"link_centre"}, Set([](OdometryConfig& c, double v) {
         c.range_normals.link_centre = static_cast<float>(v);
       })},
      {{"min_weight"}, Set([](OdometryConfig& c, double v) {
         c.range_normals.min_weight = static_cast<float>(v);
       })},
      {{"knn_radius"},
       Set([](OdometryConfig& c, double v) { c.knn_normals.radius = static_cast<float>(v); })},
      {{"knn_neighbours"},
       Set([](OdometryConfig& c, double v) { c.knn_normals.neighbours = static_cast<int>(v); })},
      {{"knn_max_curvature"}, Set([](OdometryConfig& c, double v) {
         c.knn_normals.max_curvature = static_cast<float>(v);
       })},
      // The local map.
      {{"max_points_per_voxel", "points_per_voxel"},
       Set([](OdometryConfig& c, double v) { c.max_points_per_voxel = static_cast<int>(v); })},
      {{"max_voxels"},
       Set([](OdometryConfig& c, double v) { c.max_voxels = static_cast<std::size_t>(v); })},
      {{"map_max_age_frames"},
       Set([](OdometryConfig& c, double v) { c.map_max_age_frames = static_cast<int>(v); })},
      {{"map_update_distance"},
       Set([](OdometryConfig& c, double v) { c.map_update_distance_m = v; })},
      {{"map_update_angle"}, Set([](OdometryConfig& c, double v) { c.map_update_angle_deg = v; })},
      // Registration.
      {{"max_iterations"},
       Set([](OdometryConfig& c, double v) { c.icp.max_iterations = static_cast<int>(v); })},
      {{"kernel"}, Set([](OdometryConfig& c, double v) {
         c.icp.kernel = static_cast<odometry::RobustKernel>(static_cast<int>(v));
       })},
      {{"min_kernel_scale_m", "min_kernel"},
       Set([](OdometryConfig& c, double v) { c.icp.min_kernel_scale_m = v; })},
      {{"kernel_mad"}, Set([](OdometryConfig& c, double v) { c.icp.kernel_mad_factor = v; })},
      {{"degeneracy_threshold", "degeneracy"},
       Set([](OdometryConfig& c, double v) { c.icp.degeneracy_threshold = v; })},
      {{"reassociate_m", "reassociate"},
       Set([](OdometryConfig& c, double v) { c.icp.reassociate_m = v; })},
      {{"reassociate_lever_m"},
       Set([](OdometryConfig& c, double v) { c.icp.reassociate_lever_m = v; })},
      {{"converged_translation_m", "converged_t"},
       Set([](OdometryConfig& c, double v) { c.icp.converged_translation_m = v; })},
      {{"converged_rotation_rad", "converged_r"},
       Set([](OdometryConfig& c, double v) { c.icp.converged_rotation_rad = v; })},
      {{"initial_threshold"}, Set([](OdometryConfig& c, double v) { c.initial_threshold_m = v; })},
      {{"min_threshold"}, Set([](OdometryConfig& c, double v) { c.min_threshold_m = v; })},
      {{"global_init"},
       Set([](OdometryConfig& c, double v) { c.global_init_on_failure = v != 0.0; })},
      // The motion prior.
      {{"acceleration_sigma"},
       Set([](OdometryConfig& c, double v) { c.prediction_acceleration_sigma = v; })},
      {{"angular_acceleration_sigma"},
       Set([](OdometryConfig& c, double v) { c.prediction_angular_acceleration_sigma = v; })},
      {{"prior_residual_factor"},
       Set([](OdometryConfig& c, double v) { c.icp.prior_residual_factor = v; })},
      // Self-assessment and recovery (0 switches off).
      {{"self_check"}, Set([](OdometryConfig& c, double v) { c.self_check = v != 0.0; })},
      {{"recovery"}, Set([](OdometryConfig& c, double v) { c.recovery = v != 0.0; })},
      {{"recovery_global"}, Set([](OdometryConfig& c, double v) { c.recovery_global = v != 0.0; })},
      {{"check_min_share_ratio"},
       Set([](OdometryConfig& c, double v) { c.check_min_share_ratio = v; })},
      {{"check_max_sigma_ratio"},
       Set([](OdometryConfig& c, double v) { c.check_max_sigma_ratio = v; })},
      {{"check_step_sigmas"}, Set([](OdometryConfig& c, double v) { c.check_step_sigmas = v; })},
      {{"check_min_history"},
       Set([](OdometryConfig& c, double v) { c.check_min_history = static_cast<std::size_t>(v); })},
      {{"prior_min_residual_sigma"},
       Set([](OdometryConfig& c, double v) { c.icp.prior_min_residual_sigma_m = v; })},
  };
  return settings;
}

// Applies "KEY=VALUE" to `config`; throws std::runtime_error for a missing
// '=', a value that is not a number or an unknown key.
inline void apply_odometry_setting(odometry::OdometryConfig& config,
                                   const std::string& assignment) {
  const auto eq = assignment.find('=');
  if (eq == std::string::npos) throw std::runtime_error("--set wants KEY=VALUE, got " + assignment);
  const std::string key = assignment.substr(0, eq);
  const std::string text = assignment.substr(eq + 1);
  std::size_t used = 0;
  double value = 0.0;
  try {
    value = std::stod(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used == 0 || used != text.size()) {
    throw std::runtime_error("--set " + key + " wants a number, got '" + text + "'");
  }
  for (const OdometrySetting& setting : odometry_settings()) {
    for (const std::string& name : setting.names) {
      if (name == key) {
        setting.apply(config, value);
        return;
      }
    }
  }
  std::string known;
  for (const OdometrySetting& setting : odometry_settings()) {
    known += (known.empty() ? "" : ", ") + setting.names.front();
  }
  throw std::runtime_error("unknown --set key " + key + " (known: " + known + ")");
}

}  // namespace waymark::bench
