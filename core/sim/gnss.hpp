#pragma once
// Simulated GNSS fixes tied to a geodetic origin: the truth is the sensor's
// position in the local ENU world frame, turned into latitude, longitude and
// ellipsoidal height through GeographicLib. Errors follow the receiver mode:
//   standard: metre-level, time-correlated (Gauss-Markov, 60 s) plus white noise;
//   rtk:      centimetre-level once fixed, decimetres while converging (float):
//             10-30 s at start, 2-8 s after an outage.
// The sky is probed by rays from the antenna: a covered zenith (bridge,
// tunnel, building) is an outage (no fix); a partly blocked sky (street
// canyon, trees) inflates errors, degrades RTK to float and produces
// multipath outliers that the receiver does not flag.
#include <optional>
#include <string>

#include "geo/geo_frame.hpp"
#include "sim/scene.hpp"

namespace waymark::sim {

enum class GnssMode { kNone, kStandard, kRtk };

// "none", "standard", "rtk"; throws InputError otherwise.
GnssMode parse_gnss_mode(const std::string& name);

struct GnssFix {
  double time_s = 0.0;
  geo::Geodetic position;  // what the receiver reports
  int quality = 1;         // NMEA GGA quality: 1 single, 4 RTK fixed, 5 RTK float
  int satellites = 0;
  double sigma_h_m = 0.0, sigma_v_m = 0.0;  // the receiver's own (optimistic) estimate
  Eigen::Vector3d truth_enu{0, 0, 0};
  bool truth_outlier = false;
};

class GnssSimulator {
 public:
  GnssSimulator(GnssMode mode, std::uint64_t seed, const geo::GeoFrame& frame);

  // The fix for an antenna at `enu` (world) at time t, or nothing during an
  // outage. Call in increasing time; the scene must be prepared around enu.
  std::optional<GnssFix> fix(double t, const Eigen::Vector3d& enu, const Scene& scene);

  // Multipath bursts (off by default, so existing runs keep their fixes): an
  // outlier then lasts `min_s`..`max_s` seconds, every fix in it off by the
  // same offset (drifting by up to 10 % of it), as a reflection off one
  // facade does while the antenna passes it. A burst starts with the outlier
  // chance divided by the mean burst length in fixes, so the share of
  // outlying fixes stays as documented; only their grouping changes.
  void enable_multipath_bursts(double min_s = 2.0, double max_s = 8.0);

  std::size_t fixes() const { return fixes_; }
  std::size_t outages() const { return outages_; }
  std::size_t outliers() const { return outliers_; }

  // CSV header and one row (documented in docs/simulator.md).
  static std::string csv_header();
  static std::string csv_row(const GnssFix& f);

 private:
  struct Sky {
    bool zenith_blocked = false;
    double obstruction = 0.0;  // 0 open sky .. 1 fully blocked low sky
  };
  Sky probe_sky(const Eigen::Vector3d& enu, const Scene& scene) const;

  GnssMode mode_;
  std::uint64_t seed_;
  geo::GeoFrame frame_;
  // One Gauss-Markov bias per error state (single / RTK float / RTK fixed):
  // an RTK fix does not inherit the decimetres of the float solution.
  Eigen::Vector3d bias_[3] = {Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero(),
                              Eigen::Vector3d::Zero()};
  double state_time_[3] = {-1.0, -1.0, -1.0};  // last update of each bias
  double converged_at_ = 0.0;                  // RTK: time the ambiguities are fixed
  std::size_t count_ = 0, fixes_ = 0, outages_ = 0, outliers_ = 0;
  bool bursts_ = false;
  double burst_min_s_ = 2.0, burst_max_s_ = 8.0;
  double burst_until_ = -1.0;
  double last_time_ = -1.0;
  Eigen::Vector3d burst_offset_ = Eigen::Vector3d::Zero();
};

}  // namespace waymark::sim
