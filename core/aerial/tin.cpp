#include "aerial/tin.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <utility>

namespace waymark::aerial {

namespace {

// Twice the signed area of (a, b, p): positive when p is left of a -> b.
double orient(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& p) {
  return (b.x() - a.x()) * (p.y() - a.y()) - (b.y() - a.y()) * (p.x() - a.x());
}

// Positive when d lies inside the circumcircle of the counter-clockwise (a, b, c).
double in_circle(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& c,
                 const Eigen::Vector2d& d) {
  const Eigen::Vector2d u = a - d;
  const Eigen::Vector2d v = b - d;
  const Eigen::Vector2d w = c - d;
  return u.squaredNorm() * (v.x() * w.y() - v.y() * w.x()) -
         v.squaredNorm() * (u.x() * w.y() - u.y() * w.x()) +
         w.squaredNorm() * (u.x() * v.y() - u.y() * v.x());
}

// Insertion order along rows of a coarse grid, alternating direction, so
// each point is found by a short walk from the previous one.
std::vector<int> snake_order(const std::vector<Eigen::Vector2d>& xy, const Eigen::Vector2d& lo,
                             double cell) {
  std::vector<int> order(xy.size());
  std::iota(order.begin(), order.end(), 0);
  auto key = [&](int i) {
    const auto row = static_cast<long>((xy[static_cast<std::size_t>(i)].y() - lo.y()) / cell);
    const double x = xy[static_cast<std::size_t>(i)].x();
    return std::make_pair(row, row % 2 ? -x : x);
  };
  std::sort(order.begin(), order.end(), [&](int a, int b) { return key(a) < key(b); });
  return order;
}

// Bowyer-Watson Delaunay triangulation of xy with adjacency.
class Delaunay {
 public:
  using Triangle = Tin::Triangle;

  explicit Delaunay(std::vector<Eigen::Vector2d> xy) : xy_(std::move(xy)) {}

  // Triangles over the real points only (super-triangle corners removed).
  std::vector<Triangle> run() {
    const std::size_t n = xy_.size();
    if (n < 3) return {};
    Eigen::Vector2d lo = xy_.front();
    Eigen::Vector2d hi = lo;
    for (const auto& p : xy_) {
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
    const Eigen::Vector2d c = 0.5 * (lo + hi);
    const double m = std::max((hi - lo).maxCoeff(), 1e-6);
    xy_.emplace_back(c + Eigen::Vector2d(-20.0 * m, -m));
    xy_.emplace_back(c + Eigen::Vector2d(20.0 * m, -m));
    xy_.emplace_back(c + Eigen::Vector2d(0.0, 20.0 * m));
    Triangle super;
    super.vertex = {static_cast<int>(n), static_cast<int>(n + 1), static_cast<int>(n + 2)};
    tris_.push_back(super);
    alive_.push_back(1);
    stamp_.push_back(0);
    const double cell = std::max(m / std::sqrt(static_cast<double>(n)), 1e-9);
    std::vector<Eigen::Vector2d> real(xy_.begin(), xy_.begin() + static_cast<std::ptrdiff_t>(n));
    int last = 0;
    for (int i : snake_order(real, lo, 4.0 * cell)) last = insert(i, last);
    return without_super(static_cast<int>(n));
  }

 private:
  const Eigen::Vector2d& at(int t, int k) const {
    return xy_[static_cast<std::size_t>(
        tris_[static_cast<std::size_t>(t)].vertex[static_cast<std::size_t>(k)])];
  }

  // The live triangle holding p, by walking towards it from `start`.
  int find(const Eigen::Vector2d& p, int start) const {
    int t = start;
    const std::size_t limit = 4 * tris_.size() + 16;
    for (std::size_t step = 0; step < limit; ++step) {
      int next = -1;
      for (int j = 0; j < 3 && next < 0; ++j) {
        const int k = static_cast<int>((static_cast<std::size_t>(j) + step) % 3);
        if (orient(at(t, (k + 1) % 3), at(t, (k + 2) % 3), p) < 0.0)
          next = tris_[static_cast<std::size_t>(t)].neighbour[static_cast<std::size_t>(k)];
      }
      if (next < 0) return t;
      t = next;
    }
    return t;
  }

  struct Edge {
    int a, b, outer;
  };

  // Inserts point i; returns a new triangle (the next walk's start).
  int insert(int i, int start) {
    const Eigen::Vector2d& p = xy_[static_cast<std::size_t>(i)];
    const int t0 = find(p, start);
    for (int k = 0; k < 3; ++k)
      if ((at(t0, k) - p).squaredNorm() < 1e-18) return t0;  // duplicate position
    ++round_;
    std::vector<int> cavity{t0};
    stamp_[static_cast<std::size_t>(t0)] = round_;
    for (std::size_t q = 0; q < cavity.size(); ++q) {
      const Triangle& t = tris_[static_cast<std::size_t>(cavity[q])];
      for (int nb : t.neighbour) {
        if (nb < 0 || stamp_[static_cast<std::size_t>(nb)] == round_) continue;
        if (in_circle(at(nb, 0), at(nb, 1), at(nb, 2), p) <= 0.0) continue;
        stamp_[static_cast<std::size_t>(nb)] = round_;
        cavity.push_back(nb);
      }
    }
    std::vector<Edge> boundary;
    for (int ct : cavity) {
      const Triangle& t = tris_[static_cast<std::size_t>(ct)];
      for (std::size_t k = 0; k < 3; ++k) {
        const int nb = t.neighbour[k];
        if (nb >= 0 && stamp_[static_cast<std::size_t>(nb)] == round_) continue;
        boundary.push_back({t.vertex[(k + 1) % 3], t.vertex[(k + 2) % 3], nb});
      }
    }
    // Slots: the cavity's first, then new ones.
    std::vector<int> slot(boundary.size());
    for (std::size_t e = 0; e < boundary.size(); ++e) {
      if (e < cavity.size()) {
        slot[e] = cavity[e];
      } else {
        slot[e] = static_cast<int>(tris_.size());
        tris_.emplace_back();
        alive_.push_back(1);
        stamp_.push_back(0);
      }
    }
    for (std::size_t e = boundary.size(); e < cavity.size(); ++e)
      alive_[static_cast<std::size_t>(cavity[e])] = 0;  // cannot happen for a proper cavity
    for (std::size_t e = 0; e < boundary.size(); ++e) {
      Triangle t;
      t.vertex = {boundary[e].a, boundary[e].b, i};
      t.neighbour[2] = boundary[e].outer;
      for (std::size_t f = 0; f < boundary.size(); ++f) {
        if (boundary[f].a == boundary[e].b) t.neighbour[0] = slot[f];  // side (b, p)
        if (boundary[f].b == boundary[e].a) t.neighbour[1] = slot[f];  // side (p, a)
      }
      tris_[static_cast<std::size_t>(slot[e])] = t;
    }
    for (std::size_t e = 0; e < boundary.size(); ++e) {
      const int outer = boundary[e].outer;
      if (outer < 0) continue;
      Triangle& o = tris_[static_cast<std::size_t>(outer)];
      for (std::size_t k = 0; k < 3; ++k)
        if (o.vertex[(k + 1) % 3] == boundary[e].b && o.vertex[(k + 2) % 3] == boundary[e].a)
          o.neighbour[k] = slot[e];
    }
    return slot.front();
  }

  std::vector<Triangle> without_super(int n) const {
    std::vector<int> renumber(tris_.size(), -1);
    std::vector<Triangle> out;
    for (std::size_t t = 0; t < tris_.size(); ++t) {
      if (!alive_[t]) continue;
      const auto& v = tris_[t].vertex;
      if (v[0] >= n || v[1] >= n || v[2] >= n) continue;
      renumber[t] = static_cast<int>(out.size());
      out.push_back(tris_[t]);
    }
    for (Triangle& t : out)
      for (int& nb : t.neighbour) nb = nb < 0 ? -1 : renumber[static_cast<std::size_t>(nb)];
    return out;
  }

  std::vector<Eigen::Vector2d> xy_;
  std::vector<Triangle> tris_;
  std::vector<char> alive_;
  std::vector<int> stamp_;
  int round_ = 0;
};

}  // namespace

Tin::Tin(std::vector<Eigen::Vector3d> points, const TinOptions& options)
    : points_(std::move(points)) {
  triangulate();
  set_planes(options);
  build_grid();
}

void Tin::triangulate() {
  std::vector<Eigen::Vector2d> xy(points_.size());
  for (std::size_t i = 0; i < points_.size(); ++i) xy[i] = points_[i].head<2>();
  triangles_ = Delaunay(std::move(xy)).run();
}

void Tin::set_planes(const TinOptions& options) {
  const double min_nz = std::cos(options.max_slope_deg * M_PI / 180.0);
  for (Triangle& t : triangles_) {
    const Eigen::Vector3d& a = points_[static_cast<std::size_t>(t.vertex[0])];
    const Eigen::Vector3d& b = points_[static_cast<std::size_t>(t.vertex[1])];
    const Eigen::Vector3d& c = points_[static_cast<std::size_t>(t.vertex[2])];
    t.centroid = (a + b + c) / 3.0;
    const Eigen::Vector3d n = (b - a).cross(c - a);
    if (!(n.z() > 0.0)) continue;  // collinear in xy
    t.normal = n.normalized();
    const double longest =
        std::sqrt(std::max({(b - a).squaredNorm(), (c - b).squaredNorm(), (a - c).squaredNorm()}));
    t.kept = (options.max_edge <= 0.0 || longest <= options.max_edge) && t.normal.z() >= min_nz;
  }
  for (Triangle& t : triangles_) {
    if (!t.kept) continue;
    int agreeing = 0;
    bool bent = false;
    for (std::size_t k = 0; k < 3; ++k) {
      const int nb = t.neighbour[k];
      if (nb < 0) continue;
      const Triangle& o = triangles_[static_cast<std::size_t>(nb)];
      // The neighbour's corner across the shared side.
      for (int v : o.vertex) {
        if (v == t.vertex[(k + 1) % 3] || v == t.vertex[(k + 2) % 3]) continue;
        const double off =
            std::abs(t.normal.dot(points_[static_cast<std::size_t>(v)] - t.centroid));
        if (off <= options.planar_tolerance && o.kept)
          ++agreeing;
        else
          bent = true;
      }
    }
    t.planar = !bent && agreeing >= 2;
  }
}

std::size_t Tin::kept() const {
  return static_cast<std::size_t>(std::count_if(triangles_.begin(), triangles_.end(),
                                                [](const Triangle& t) { return t.kept; }));
}

std::size_t Tin::planar() const {
  return static_cast<std::size_t>(std::count_if(triangles_.begin(), triangles_.end(),
                                                [](const Triangle& t) { return t.planar; }));
}

int Tin::walk(const Eigen::Vector2d& xy, int start) const {
  if (triangles_.empty()) return -1;
  int t = std::clamp(start, 0, static_cast<int>(triangles_.size()) - 1);
  const std::size_t limit = 4 * triangles_.size() + 16;
  for (std::size_t step = 0; step < limit; ++step) {
    const Triangle& tri = triangles_[static_cast<std::size_t>(t)];
    int next = -2;
    for (std::size_t j = 0; j < 3 && next == -2; ++j) {
      const std::size_t k = (j + step) % 3;
      const Eigen::Vector2d a =
          points_[static_cast<std::size_t>(tri.vertex[(k + 1) % 3])].head<2>();
      const Eigen::Vector2d b =
          points_[static_cast<std::size_t>(tri.vertex[(k + 2) % 3])].head<2>();
      if (orient(a, b, xy) < 0.0) next = tri.neighbour[k];
    }
    if (next == -2) return t;
    if (next == -1) return -1;  // left the hull
    t = next;
  }
  return -1;
}

void Tin::build_grid() {
  if (triangles_.empty()) return;
  Eigen::Vector2d lo = points_.front().head<2>();
  Eigen::Vector2d hi = lo;
  for (const auto& p : points_) {
    lo = lo.cwiseMin(p.head<2>());
    hi = hi.cwiseMax(p.head<2>());
  }
  const double area = std::max((hi - lo).prod(), 1e-12);
  grid_cell_ = std::max(std::sqrt(area / static_cast<double>(triangles_.size())) * 3.0, 1e-9);
  grid_origin_ = lo;
  grid_width_ = static_cast<int>((hi.x() - lo.x()) / grid_cell_) + 1;
  grid_height_ = static_cast<int>((hi.y() - lo.y()) / grid_cell_) + 1;
  grid_.assign(static_cast<std::size_t>(grid_width_) * static_cast<std::size_t>(grid_height_), 0);
  int last = 0;
  for (int y = 0; y < grid_height_; ++y)
    for (int x = 0; x < grid_width_; ++x) {
      const Eigen::Vector2d centre = lo + grid_cell_ * Eigen::Vector2d(x + 0.5, y + 0.5);
      const int t = walk(centre, last);
      if (t >= 0) last = t;
      grid_[static_cast<std::size_t>(y) * static_cast<std::size_t>(grid_width_) +
            static_cast<std::size_t>(x)] = last;
    }
}

int Tin::locate(const Eigen::Vector2d& xy, int hint) const {
  if (triangles_.empty()) return -1;
  int start = hint;
  if (start < 0 || start >= static_cast<int>(triangles_.size())) {
    const int x =
        std::clamp(static_cast<int>((xy.x() - grid_origin_.x()) / grid_cell_), 0, grid_width_ - 1);
    const int y =
        std::clamp(static_cast<int>((xy.y() - grid_origin_.y()) / grid_cell_), 0, grid_height_ - 1);
    start = grid_[static_cast<std::size_t>(y) * static_cast<std::size_t>(grid_width_) +
                  static_cast<std::size_t>(x)];
  }
  const int t = walk(xy, start);
  return t >= 0 && triangles_[static_cast<std::size_t>(t)].kept ? t : -1;
}

}  // namespace waymark::aerial
