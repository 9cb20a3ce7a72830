#include "sim/trajectory.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "common/error.hpp"
#include "eval/trajectory.hpp"
#include "sim/random.hpp"

namespace waymark::sim {

namespace {

using Vec2d = Eigen::Vector2d;

constexpr double kStep = 0.25;          // route sample spacing, metres
constexpr double kVehicleMount = 1.73;  // KITTI's HDL-64E sits 1.73 m above the road
constexpr double kWalkerMount = 1.4;
constexpr double kBoatMount = 1.5;  // above the water

struct Dynamics {
  double cruise, lateral_accel, longitudinal_accel;
};

Dynamics dynamics(Platform p) {
  switch (p) {
    case Platform::kVehicle:
      return {8.0, 2.0, 1.5};
    case Platform::kBoat:
      return {3.0, 0.8, 0.5};
    case Platform::kWalker:
      return {1.2, 0.8, 0.5};
  }
  return {1.0, 1.0, 1.0};
}

void append_line(std::vector<Vec2d>* out, const Vec2d& a, const Vec2d& b) {
  if (out->empty()) out->push_back(a);
  const double length = (b - a).norm();
  const int steps = std::max(1, static_cast<int>(std::ceil(length / kStep)));
  for (int k = 1; k <= steps; ++k) out->push_back(a + (b - a) * (static_cast<double>(k) / steps));
}

void append_arc(std::vector<Vec2d>* out, const Vec2d& centre, double radius, double start,
                double sweep) {
  const int steps = std::max(1, static_cast<int>(std::ceil(std::abs(sweep) * radius / kStep)));
  for (int k = 1; k <= steps; ++k) {
    const double a = start + sweep * static_cast<double>(k) / steps;
    out->push_back(centre + radius * Vec2d(std::cos(a), std::sin(a)));
  }
}

// A polyline through `pts` with each corner replaced by a circular arc.
std::vector<Vec2d> rounded(const std::vector<Vec2d>& pts, double radius) {
  std::vector<Vec2d> out;
  Vec2d current = pts.front();
  out.push_back(current);
  for (std::size_t i = 1; i + 1 < pts.size(); ++i) {
    const Vec2d in = pts[i] - pts[i - 1], outv = pts[i + 1] - pts[i];
    if (in.norm() < 1e-9 || outv.norm() < 1e-9) continue;
    const Vec2d a = in.normalized(), b = outv.normalized();
    const double theta = std::atan2(a.x() * b.y() - a.y() * b.x(), a.dot(b));
    if (std::abs(theta) < 1e-9) continue;
    const double half_tan = std::tan(0.5 * std::abs(theta));
    const double tangent = std::min(radius * half_tan, 0.5 * std::min(in.norm(), outv.norm()));
    const double r = tangent / half_tan;
    const Vec2d start = pts[i] - a * tangent;
    const Vec2d left(-a.y(), a.x());
    const Vec2d centre = start + (theta > 0 ? left : Vec2d(-left)) * r;
    append_line(&out, current, start);
    const Vec2d from = start - centre;
    append_arc(&out, centre, r, std::atan2(from.y(), from.x()), theta);
    current = pts[i] + b * tangent;
  }
  append_line(&out, current, pts.back());
  return out;
}

Vec2d tangent_at(const std::vector<Vec2d>& p, std::size_t i) {
  const std::size_t a = i == 0 ? 0 : i - 1;
  const std::size_t b = std::min(i + 1, p.size() - 1);
  const Vec2d d = p[b] - p[a];
  return d.norm() > 1e-12 ? Vec2d(d.normalized()) : Vec2d(1, 0);
}

// Moves every sample `offset` metres to the right of the direction of travel.
std::vector<Vec2d> offset_right(const std::vector<Vec2d>& p, double offset) {
  std::vector<Vec2d> out(p.size());
  for (std::size_t i = 0; i < p.size(); ++i) {
    const Vec2d t = tangent_at(p, i);
    out[i] = p[i] + offset * Vec2d(t.y(), -t.x());
  }
  return out;
}

// Uniform arc-length samples, cut after `max_length`.
std::vector<Vec2d> resample(const std::vector<Vec2d>& p, double max_length) {
  std::vector<Vec2d> out{p.front()};
  double carried = 0.0;  // length since the last emitted sample
  double total = 0.0;
  for (std::size_t i = 1; i < p.size() && total < max_length; ++i) {
    const Vec2d seg = p[i] - p[i - 1];
    const double len = seg.norm();
    if (len < 1e-12) continue;
    double pos = kStep - carried;
    while (pos <= len && total < max_length) {
      out.push_back(p[i - 1] + seg * (pos / len));
      total += kStep;
      pos += kStep;
    }
    carried = len - (pos - kStep);
  }
  return out;
}

std::vector<Vec2d> repeat_closed(const std::vector<Vec2d>& lap, int times) {
  std::vector<Vec2d> out{lap.front()};
  for (int k = 0; k < times; ++k) out.insert(out.end(), lap.begin() + 1, lap.end());
  return out;
}

double polyline_length(const std::vector<Vec2d>& p) {
  double s = 0.0;
  for (std::size_t i = 1; i < p.size(); ++i) s += (p[i] - p[i - 1]).norm();
  return s;
}

// Closed lap waypoints (start = end, mid-segment) for a loop around one block
// of the layout, counter-clockwise.
std::vector<Vec2d> loop_lap(const RouteLayout& layout, double length) {
  switch (layout.kind) {
    case RouteLayout::Kind::kBlocks: {
      const double p = layout.pitch;
      return {{p / 2, 0}, {p, 0}, {p, p}, {0, p}, {0, 0}, {p / 2, 0}};
    }
    case RouteLayout::Kind::kChannel: {
      // A racetrack along the channel, up one side and back down the other.
      const double s = std::clamp(length / 4.0, 60.0, 400.0);
      return {{s / 2, -5}, {s, -5}, {s, 5}, {0, 5}, {0, -5}, {s / 2, -5}};
    }
    case RouteLayout::Kind::kRooms: {
      const double c = layout.pitch / 2, f = c + 2 * layout.pitch;
      return {{c + layout.pitch, c}, {f, c}, {f, f}, {c, f}, {c, c}, {c + layout.pitch, c}};
    }
  }
  return {};
}

// Laps around a block, then a U-turn and laps the other way round, so loop
// closure sees revisits in both directions.
std::vector<Vec2d> plan_loop(const RouteLayout& layout, double length, double lane, double radius) {
  const std::vector<Vec2d> ccw = loop_lap(layout, length);
  const double lap_length = polyline_length(ccw);
  const int laps = std::max(1, static_cast<int>(std::ceil(length / lap_length)));
  const int forward = (laps + 1) / 2, backward = laps - forward;
  std::vector<Vec2d> route = offset_right(rounded(repeat_closed(ccw, forward), radius), lane);
  if (backward == 0) return route;
  std::vector<Vec2d> cw(ccw.rbegin(), ccw.rend());
  const Vec2d pivot = ccw.front();  // start point on the centreline, heading +x
  // U-turn to the left across the centreline onto the other lane.
  append_arc(&route, pivot, lane, -M_PI / 2, M_PI);
  const std::vector<Vec2d> back = offset_right(rounded(repeat_closed(cw, backward), radius), lane);
  route.insert(route.end(), back.begin() + 1, back.end());
  return route;
}

std::vector<Vec2d> lemniscate(const Vec2d& centre, double a, double b, double length) {
  std::vector<Vec2d> lap;
  constexpr int kSamples = 4000;
  for (int k = 0; k <= kSamples; ++k) {
    const double u = 2 * M_PI * k / kSamples;
    lap.push_back(centre + Vec2d(a * std::sin(u), 0.5 * b * std::sin(2 * u)));
  }
  const int laps = std::max(1, static_cast<int>(std::ceil(length / polyline_length(lap))));
  return repeat_closed(lap, laps);
}

std::vector<Vec2d> plan_figure8(const RouteLayout& layout, double length, double lane,
                                double radius) {
  if (layout.kind == RouteLayout::Kind::kBlocks) {
    // Around two neighbouring blocks in opposite senses, sharing the middle street.
    const double p = layout.pitch;
    const std::vector<Vec2d> lap = {{p / 2, 0}, {p, 0}, {p, p}, {2 * p, p}, {2 * p, 0},
                                    {p, 0},     {p, p}, {0, p}, {0, 0},     {p / 2, 0}};
    const int laps = std::max(1, static_cast<int>(std::ceil(length / polyline_length(lap))));
    return offset_right(rounded(repeat_closed(lap, laps), radius), lane);
  }
  if (layout.kind == RouteLayout::Kind::kChannel) return lemniscate({50, 0}, 40, 16, length);
  const double c = 1.5 * layout.pitch;
  return lemniscate({c + layout.pitch / 2, c}, 1.5 * layout.pitch, layout.pitch, length);
}

// A random walk over the street (or room) grid: at each crossing turn left,
// right or go on, never straight back.
std::vector<Vec2d> plan_grid_walk(const RouteLayout& layout, double length, double offset,
                                  double radius, std::uint64_t seed) {
  Rng rng(hash_key(seed, 0x57A1C0FFEEull));
  const double p = layout.pitch;
  const Vec2d base = layout.kind == RouteLayout::Kind::kRooms ? Vec2d(p / 2, p / 2) : Vec2d(0, 0);
  std::vector<Vec2d> pts = {base + Vec2d(p / 2, 0), base + Vec2d(p, 0)};
  Eigen::Vector2i node(1, 0), heading(1, 0);
  double planned = p / 2;
  while (planned < length + 2 * p) {
    const int choice = rng.integer(0, 2);  // 0 left, 1 straight, 2 right
    if (choice == 0) heading = Eigen::Vector2i(-heading.y(), heading.x());
    if (choice == 2) heading = Eigen::Vector2i(heading.y(), -heading.x());
    node += heading;
    pts.push_back(base + p * node.cast<double>());
    planned += p;
  }
  return offset_right(rounded(pts, radius), offset);
}

// A walk up and down a river promenade: drifting across its width, now and
// then turning back.
std::vector<Vec2d> plan_promenade_walk(double length, std::uint64_t seed) {
  Rng rng(hash_key(seed, 0x9E0A1Aull));
  constexpr double kLo = 16.5, kHi = 20.5;
  std::vector<Vec2d> pts = {{0, 18.5}};
  double x = 0.0, y = 18.5, dir = 1.0, planned = 0.0;
  while (planned < length + 50) {
    if (rng.chance(0.2)) {
      // Turn back: two right-angle corners across the promenade.
      const double y2 = y < 0.5 * (kLo + kHi) ? kHi : kLo;
      pts.push_back({x + 2 * dir, y});
      pts.push_back({x + 2 * dir, y2});
      planned += 2 + std::abs(y2 - y);
      x += 2 * dir;
      y = y2;
      dir = -dir;
    }
    const double dx = rng.uniform(10, 30);
    const double ny = rng.uniform(kLo + 0.5, kHi - 0.5);
    x += dir * dx;
    planned += std::hypot(dx, ny - y);
    y = ny;
    pts.push_back({x, y});
  }
  return rounded(pts, 1.0);
}

std::vector<double> read_times_beside(const std::string& poses_path, std::size_t count) {
  namespace fs = std::filesystem;
  const fs::path p(poses_path);
  std::string name = p.filename().string();
  const auto at = name.find("poses");
  if (at == std::string::npos) return {};
  name.replace(at, 5, "times");
  std::ifstream in(p.parent_path() / name);
  std::vector<double> times;
  double t = 0.0;
  while (times.size() <= count && in >> t) times.push_back(t);
  if (times.size() != count) return {};
  for (std::size_t i = 1; i < times.size(); ++i) {
    if (!(times[i] > times[i - 1])) return {};
  }
  return times;
}

RoutePlan plan_kitti(const std::string& path, double length) {
  RoutePlan plan;
  plan.platform = Platform::kVehicle;
  const std::vector<Pose> cam = read_kitti_poses(path);
  if (cam.size() < 2) throw InputError(path, "a KITTI trajectory needs at least 2 poses");
  std::vector<double> times = read_times_beside(path, cam.size());
  if (times.empty()) {
    for (std::size_t i = 0; i < cam.size(); ++i) times.push_back(0.1 * static_cast<double>(i));
  }
  // KITTI poses are of camera 0 (x right, y down, z forward); the sensor
  // frame is x forward, y left, z up. T_velo0_veloi = R^-1 P_i R.
  Pose cam_from_sensor = Pose::Identity();
  cam_from_sensor.linear() << 0, -1, 0, 0, 0, -1, 1, 0, 0;
  Pose world_from_start = Pose::Identity();
  world_from_start.translation() = Eigen::Vector3d(0, 0, kVehicleMount);
  double travelled = 0.0;
  for (std::size_t i = 0; i < cam.size(); ++i) {
    const Pose pose = world_from_start * cam_from_sensor.inverse() * cam[i] * cam_from_sensor;
    if (!plan.kitti_poses.empty()) {
      travelled += (pose.translation() - plan.kitti_poses.back().translation()).norm();
    }
    plan.kitti_poses.push_back(pose);
    plan.kitti_times.push_back(times[i] - times[0]);
    if (travelled >= length) break;
  }
  std::vector<Vec2d> xy;
  for (const Pose& p : plan.kitti_poses) xy.push_back(p.translation().head<2>());
  plan.xy = resample(xy, kInf);
  plan.speed_mps = travelled / std::max(plan.kitti_times.back(), 1e-9);
  return plan;
}

double wrap_angle(double a) {
  return std::atan2(std::sin(a), std::cos(a));
}

std::vector<double> speed_profile(const std::vector<Vec2d>& p, const Dynamics& dyn, double cruise) {
  const std::size_t n = p.size();
  std::vector<double> heading(n), v(n, cruise);
  for (std::size_t i = 0; i < n; ++i) {
    const Vec2d t = tangent_at(p, i);
    heading[i] = std::atan2(t.y(), t.x());
  }
  constexpr int kWindow = 4;  // curvature over +-1 m
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t a = i >= kWindow ? i - kWindow : 0;
    const std::size_t b = std::min(n - 1, i + kWindow);
    if (b == a) continue;
    const double kappa = std::abs(wrap_angle(heading[b] - heading[a])) / ((b - a) * kStep);
    if (kappa > 1e-6) v[i] = std::min(cruise, std::sqrt(dyn.lateral_accel / kappa));
  }
  for (std::size_t i = 1; i < n; ++i) {
    v[i] = std::min(v[i], std::sqrt(v[i - 1] * v[i - 1] + 2 * dyn.longitudinal_accel * kStep));
  }
  for (std::size_t i = n - 1; i-- > 0;) {
    v[i] = std::min(v[i], std::sqrt(v[i + 1] * v[i + 1] + 2 * dyn.longitudinal_accel * kStep));
  }
  for (double& s : v) s = std::max(s, 0.2);
  return v;
}

// Moving average of heights along the route (kerbs become ramps for a walker).
std::vector<double> smoothed(const std::vector<double>& h, int half_window) {
  std::vector<double> out(h.size());
  for (std::size_t i = 0; i < h.size(); ++i) {
    const std::size_t a = i >= static_cast<std::size_t>(half_window) ? i - half_window : 0;
    const std::size_t b = std::min(h.size() - 1, i + half_window);
    double s = 0.0;
    for (std::size_t k = a; k <= b; ++k) s += h[k];
    out[i] = s / static_cast<double>(b - a + 1);
  }
  return out;
}

Eigen::Matrix3d rotation_ypr(double yaw, double pitch_up, double roll) {
  return (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(-pitch_up, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

// Slow, smooth random motion: a sum of a few sinusoids with random phases.
struct Wobble {
  double amp[3], freq[3], phase[3];
  Wobble(Rng& rng, double amplitude, double base_freq) {
    for (int k = 0; k < 3; ++k) {
      amp[k] = amplitude * rng.uniform(0.3, 1.0) / (k + 1);
      freq[k] = base_freq * rng.uniform(0.7, 1.4) * (k + 1);
      phase[k] = rng.uniform(0, 2 * M_PI);
    }
  }
  double operator()(double t) const {
    double s = 0.0;
    for (int k = 0; k < 3; ++k) s += amp[k] * std::sin(2 * M_PI * freq[k] * t + phase[k]);
    return s;
  }
};

// The hand-held pose is sampled this often (poses in between are slerped):
// a 30 Hz depth camera's rows then see a smooth motion, not the kinks of the
// 25 cm route samples. Long walks get a coarser step to bound memory.
constexpr double kWalkerSampleS = 0.005;
constexpr std::size_t kMaxWalkerSamples = 2'000'000;
// Sigma of the Gaussian that smooths the walker's path and heading in time:
// a person rounds a corner over about a second instead of switching from
// walking straight to turning at 50 deg/s between two samples.
constexpr double kWalkerSmoothingS = 0.25;

// The walker's base state along the route, before the hand's own motion.
struct WalkerBase {
  Vec2d xy;
  double heading;  // unwrapped, radians
  double ground_z;
};

// Piecewise-linear base state at time t over the route samples.
WalkerBase walker_base_at(const std::vector<double>& times, const std::vector<Vec2d>& xy,
                          const std::vector<double>& heading, const std::vector<double>& ground_z,
                          double t) {
  if (t <= times.front()) return {xy.front(), heading.front(), ground_z.front()};
  if (t >= times.back()) return {xy.back(), heading.back(), ground_z.back()};
  const auto it = std::upper_bound(times.begin(), times.end(), t);
  const std::size_t b = static_cast<std::size_t>(it - times.begin()), a = b - 1;
  const double u = (t - times[a]) / (times[b] - times[a]);
  return {(1 - u) * xy[a] + u * xy[b], (1 - u) * heading[a] + u * heading[b],
          (1 - u) * ground_z[a] + u * ground_z[b]};
}

// Gaussian smoothing over equally spaced samples, clamped at the ends; a
// continuous input comes out with continuous derivatives of every order.
std::vector<WalkerBase> smoothed_in_time(const std::vector<WalkerBase>& in, double step_s,
                                         double sigma_s) {
  const int reach = static_cast<int>(std::ceil(3.0 * sigma_s / step_s));
  std::vector<double> weight(static_cast<std::size_t>(reach) + 1);
  for (int j = 0; j <= reach; ++j) {
    const double x = j * step_s / sigma_s;
    weight[static_cast<std::size_t>(j)] = std::exp(-0.5 * x * x);
  }
  const long n = static_cast<long>(in.size());
  std::vector<WalkerBase> out(in.size());
  for (long i = 0; i < n; ++i) {
    WalkerBase sum{Vec2d::Zero(), 0.0, 0.0};
    double total = 0.0;
    for (int j = -reach; j <= reach; ++j) {
      const WalkerBase& s = in[static_cast<std::size_t>(std::clamp(i + j, 0L, n - 1))];
      const double w = weight[static_cast<std::size_t>(std::abs(j))];
      sum.xy += w * s.xy;
      sum.heading += w * s.heading;
      sum.ground_z += w * s.ground_z;
      total += w;
    }
    out[static_cast<std::size_t>(i)] = {sum.xy / total, sum.heading / total, sum.ground_z / total};
  }
  return out;
}

// Hand-held: walking the route with its corners rounded in time, looking
// around, tilting, bobbing with each step. Sampled densely (see
// kWalkerSampleS) so the pose, velocity and angular velocity are continuous
// to within what slerp between 5 ms samples leaves.
Trajectory walker_trajectory(const std::vector<Vec2d>& p, const std::vector<double>& times,
                             const std::vector<double>& ground_z, const Wobble& look,
                             const Wobble& pitch, const Wobble& roll, const Wobble& sway) {
  std::vector<double> heading(p.size());
  for (std::size_t i = 0; i < p.size(); ++i) {
    const Vec2d t = tangent_at(p, i);
    heading[i] = std::atan2(t.y(), t.x());
    if (i > 0) heading[i] = heading[i - 1] + wrap_angle(heading[i] - heading[i - 1]);
  }
  const double duration = times.back() - times.front();
  const double step =
      std::max(kWalkerSampleS, duration / static_cast<double>(kMaxWalkerSamples - 1));
  const std::size_t intervals =
      std::max<std::size_t>(1, static_cast<std::size_t>(std::ceil(duration / step - 1e-9)));
  std::vector<double> sample_times(intervals + 1);
  std::vector<WalkerBase> base(intervals + 1);
  for (std::size_t k = 0; k <= intervals; ++k) {
    sample_times[k] = std::min(times.front() + step * static_cast<double>(k), times.back());
    base[k] = walker_base_at(times, p, heading, ground_z, sample_times[k]);
  }
  base = smoothed_in_time(base, step, kWalkerSmoothingS);

  constexpr double kStepHz = 1.8;
  const double mount = mount_height(Platform::kWalker);
  std::vector<Pose> poses(base.size(), Pose::Identity());
  for (std::size_t k = 0; k < base.size(); ++k) {
    const double ti = sample_times[k];
    const Vec2d left(-std::sin(base[k].heading), std::cos(base[k].heading));
    const double bob = 0.025 * std::sin(2 * M_PI * kStepHz * ti);
    poses[k].linear() = rotation_ypr(
        base[k].heading + look(ti), pitch(ti) + 0.03 * std::sin(2 * M_PI * kStepHz * ti), roll(ti));
    const Vec2d xy = base[k].xy + sway(ti) * left;
    poses[k].translation() << xy.x(), xy.y(), base[k].ground_z + mount + bob;
  }
  return Trajectory(std::move(sample_times), poses);
}

}  // namespace

Trajectory::Trajectory(std::vector<double> times, const std::vector<Pose>& poses)
    : times_(std::move(times)) {
  if (times_.size() != poses.size() || times_.empty()) {
    throw std::invalid_argument("trajectory needs one pose per time, at least one");
  }
  for (const Pose& p : poses) {
    positions_.push_back(p.translation());
    rotations_.emplace_back(p.linear());
    rotations_.back().normalize();
  }
}

double Trajectory::length_m() const {
  double s = 0.0;
  for (std::size_t i = 1; i < positions_.size(); ++i)
    s += (positions_[i] - positions_[i - 1]).norm();
  return s;
}

Pose Trajectory::at(double t) const {
  Pose pose = Pose::Identity();
  if (t <= times_.front() || times_.size() == 1) {
    pose.linear() = rotations_.front().toRotationMatrix();
    pose.translation() = positions_.front();
    return pose;
  }
  if (t >= times_.back()) {
    pose.linear() = rotations_.back().toRotationMatrix();
    pose.translation() = positions_.back();
    return pose;
  }
  const auto it = std::upper_bound(times_.begin(), times_.end(), t);
  const std::size_t b = static_cast<std::size_t>(it - times_.begin());
  const std::size_t a = b - 1;
  const double u = (t - times_[a]) / (times_[b] - times_[a]);
  pose.translation() = (1 - u) * positions_[a] + u * positions_[b];
  pose.linear() = rotations_[a].slerp(u, rotations_[b]).toRotationMatrix();
  return pose;
}

double mount_height(Platform p) {
  switch (p) {
    case Platform::kVehicle:
      return kVehicleMount;
    case Platform::kWalker:
      return kWalkerMount;
    case Platform::kBoat:
      return kBoatMount;
  }
  return kVehicleMount;
}

RoutePlan plan_route(const TrajectoryRequest& request, const RouteLayout& layout) {
  if (!(request.length_m > 0.0) || !std::isfinite(request.length_m)) {
    throw InputError("--length-m", "trajectory length must be a positive number of metres");
  }
  const std::string& kind = request.kind;
  if (kind.rfind("kitti:", 0) == 0) {
    RoutePlan plan = plan_kitti(kind.substr(6), request.length_m);
    return plan;
  }
  RoutePlan plan;
  std::vector<Vec2d> raw;
  const bool rooms = layout.kind == RouteLayout::Kind::kRooms;
  const bool channel = layout.kind == RouteLayout::Kind::kChannel;
  if (kind == "loop" || kind == "figure8") {
    plan.platform = rooms ? Platform::kWalker : channel ? Platform::kBoat : Platform::kVehicle;
    const double lane = rooms ? 0.4 : channel ? 2.5 : layout.lane_offset;
    const double radius = rooms ? 1.0 : channel ? 5.0 : layout.corner_radius;
    raw = kind == "loop" ? plan_loop(layout, request.length_m, lane, radius)
                         : plan_figure8(layout, request.length_m, lane, radius);
  } else if (kind == "straight" && !rooms) {
    // One street end to end, never turning: a drive without revisits (the
    // place tests' "no false loop" run over repeated blocks).
    plan.platform = channel ? Platform::kBoat : Platform::kVehicle;
    const double lane = channel ? 2.5 : layout.lane_offset;
    raw = {Vec2d(0.0, -lane), Vec2d(request.length_m + 1.0, -lane)};
  } else if (kind == "random") {
    plan.platform = Platform::kWalker;
    if (channel) {
      raw = plan_promenade_walk(request.length_m, request.seed);
    } else {
      const double offset = rooms ? 0.0 : layout.walk_offset;
      const double radius = rooms ? 1.0 : layout.walk_offset + 2.0;
      raw = plan_grid_walk(layout, request.length_m, offset, radius, request.seed);
    }
  } else {
    throw InputError("--trajectory",
                     "unknown trajectory '" + kind +
                         "' (expected loop, figure8, random, straight or kitti:POSES)");
  }
  plan.xy = resample(raw, request.length_m);
  plan.speed_mps = request.speed_mps > 0 ? request.speed_mps : dynamics(plan.platform).cruise;
  return plan;
}

Trajectory build_trajectory(const RoutePlan& plan, const GroundModel& ground,
                            const RouteLayout& layout, std::uint64_t seed) {
  if (!plan.kitti_poses.empty()) return Trajectory(plan.kitti_times, plan.kitti_poses);
  const std::vector<Vec2d>& p = plan.xy;
  const Dynamics dyn = dynamics(plan.platform);
  const std::vector<double> v = speed_profile(p, dyn, plan.speed_mps);
  std::vector<double> times(p.size(), 0.0), ground_z(p.size());
  for (std::size_t i = 1; i < p.size(); ++i) {
    times[i] = times[i - 1] + kStep / (0.5 * (v[i] + v[i - 1]));
  }
  for (std::size_t i = 0; i < p.size(); ++i) ground_z[i] = ground.height(p[i].x(), p[i].y());
  ground_z = smoothed(ground_z, plan.platform == Platform::kWalker ? 6 : 2);

  Rng rng(hash_key(seed, 0x7A3ull));
  const Wobble look(rng, 0.35, 0.08), pitch(rng, 0.12, 0.15), roll(rng, 0.07, 0.12);
  const Wobble sway(rng, 0.04, 0.5), waves(rng, 0.05, 0.25);
  if (plan.platform == Platform::kWalker) {
    return walker_trajectory(p, times, ground_z, look, pitch, roll, sway);
  }
  const double mount = mount_height(plan.platform);
  std::vector<Pose> poses;
  poses.reserve(p.size());
  for (std::size_t i = 0; i < p.size(); ++i) {
    const Vec2d t = tangent_at(p, i);
    const Vec2d left(-t.y(), t.x());
    const double yaw = std::atan2(t.y(), t.x());
    const double ti = times[i];
    Pose pose = Pose::Identity();
    switch (plan.platform) {
      case Platform::kVehicle: {
        constexpr double kHalfWheelbase = 1.35, kHalfTrack = 0.8;
        const Vec2d f = p[i] + kHalfWheelbase * t, r = p[i] - kHalfWheelbase * t;
        const Vec2d l = p[i] + kHalfTrack * left, rr = p[i] - kHalfTrack * left;
        const double pitch_up = std::atan2(
            ground.terrain(f.x(), f.y()) - ground.terrain(r.x(), r.y()), 2 * kHalfWheelbase);
        const double roll_left = std::atan2(
            ground.terrain(l.x(), l.y()) - ground.terrain(rr.x(), rr.y()), 2 * kHalfTrack);
        pose.linear() = rotation_ypr(yaw, pitch_up, -roll_left);
        pose.translation() << p[i].x(), p[i].y(), ground_z[i] + mount;
        break;
      }
      case Platform::kWalker:
        break;  // walker_trajectory above
      case Platform::kBoat: {
        pose.linear() =
            rotation_ypr(yaw + 0.3 * waves(ti), 0.3 * waves(ti + 1.7), 0.6 * waves(ti + 3.1));
        pose.translation() << p[i].x(), p[i].y(), layout.water_z + mount + waves(ti + 0.4);
        break;
      }
    }
    poses.push_back(pose);
  }
  return Trajectory(times, poses);
}

std::shared_ptr<HeightRaster> raster_from_route(const RoutePlan& plan) {
  constexpr double kCell = 2.0, kMargin = 150.0, kSigma = 12.0, kCutoff = 36.0, kPrior = 0.02;
  auto raster = std::make_shared<HeightRaster>();
  std::vector<Eigen::Vector3d> ground;
  for (std::size_t i = 0; i < plan.kitti_poses.size(); ++i) {
    const Eigen::Vector3d t = plan.kitti_poses[i].translation();
    if (ground.empty() || (t - ground.back()).head<2>().norm() >= kCell) {
      ground.emplace_back(t.x(), t.y(), t.z() - kVehicleMount);
    }
  }
  if (ground.empty()) return raster;
  Eigen::Vector2d lo = ground.front().head<2>(), hi = lo;
  double mean = 0.0;
  for (const auto& g : ground) {
    lo = lo.cwiseMin(g.head<2>());
    hi = hi.cwiseMax(g.head<2>());
    mean += g.z();
  }
  mean /= static_cast<double>(ground.size());
  raster->origin = lo - Eigen::Vector2d(kMargin, kMargin);
  raster->cell = kCell;
  raster->nx = static_cast<int>((hi.x() - lo.x() + 2 * kMargin) / kCell) + 2;
  raster->ny = static_cast<int>((hi.y() - lo.y() + 2 * kMargin) / kCell) + 2;
  const std::size_t cells = static_cast<std::size_t>(raster->nx) * raster->ny;
  std::vector<double> weight(cells, kPrior), sum(cells, kPrior * mean);
  const int reach = static_cast<int>(kCutoff / kCell);
  for (const auto& g : ground) {
    const int cx = static_cast<int>((g.x() - raster->origin.x()) / kCell);
    const int cy = static_cast<int>((g.y() - raster->origin.y()) / kCell);
    for (int y = std::max(0, cy - reach); y <= std::min(raster->ny - 1, cy + reach); ++y) {
      for (int x = std::max(0, cx - reach); x <= std::min(raster->nx - 1, cx + reach); ++x) {
        const double dx = raster->origin.x() + x * kCell - g.x();
        const double dy = raster->origin.y() + y * kCell - g.y();
        const double w = std::exp(-(dx * dx + dy * dy) / (2 * kSigma * kSigma));
        const std::size_t c = static_cast<std::size_t>(y) * raster->nx + x;
        weight[c] += w;
        sum[c] += w * g.z();
      }
    }
  }
  raster->heights.resize(cells);
  for (std::size_t c = 0; c < cells; ++c) raster->heights[c] = sum[c] / weight[c];
  return raster;
}

std::vector<Pose> read_kitti_poses(const std::string& path) {
  const eval::Trajectory trajectory = eval::read_trajectory(path, eval::PoseFormat::kKitti);
  if (trajectory.poses.empty()) throw InputError(path, "no poses in the file");
  return trajectory.poses;
}

std::string kitti_pose_line(const Pose& pose) {
  std::string out;
  char buf[32];
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) {
      std::snprintf(buf, sizeof(buf), "%.9g", pose.matrix()(r, c));
      if (!out.empty()) out += ' ';
      out += buf;
    }
  }
  return out;
}

}  // namespace waymark::sim
