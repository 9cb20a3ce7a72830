#include "cloud/point_cloud.hpp"

#include <stdexcept>

namespace waymark {

namespace {

// Applies `fn(vector&, bit)` to every optional field array.
template <typename Cloud, typename Fn>
void for_each_field(Cloud& c, Fn&& fn) {
  fn(c.intensity, kIntensity);
  fn(c.ring, kRing);
  fn(c.time, kTime);
  fn(c.rgb, kRgb);
  fn(c.label, kLabel);
  fn(c.instance, kInstance);
}

}  // namespace

std::vector<std::string> PointCloud::field_names() const {
  std::vector<std::string> names{"x", "y", "z"};
  if (has_intensity()) names.emplace_back("intensity");
  if (has_ring()) names.emplace_back("ring");
  if (has_time()) names.emplace_back("time");
  if (has_rgb()) names.insert(names.end(), {"red", "green", "blue"});
  if (has_label()) names.emplace_back("label");
  if (has_instance()) names.emplace_back("instance");
  return names;
}

Bounds PointCloud::bounds() const {
  Bounds b;
  if (xyz.empty()) return b;
  Vec3f lo = xyz.front();
  Vec3f hi = xyz.front();
  for (const Vec3f& p : xyz) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  b.min = origin + lo.cast<double>();
  b.max = origin + hi.cast<double>();
  b.empty = false;
  return b;
}

void PointCloud::enable(std::uint32_t field_bits) {
  fields |= field_bits;
  for_each_field(*this, [&](auto& v, Field f) {
    if (has(f)) v.resize(xyz.size());
  });
}

void PointCloud::resize(std::size_t n) {
  xyz.resize(n);
  for_each_field(*this, [&](auto& v, Field f) {
    if (has(f)) v.resize(n);
  });
}

void PointCloud::reserve(std::size_t n) {
  xyz.reserve(n);
  for_each_field(*this, [&](auto& v, Field f) {
    if (has(f)) v.reserve(n);
  });
}

void PointCloud::clear() {
  xyz.clear();
  for_each_field(*this, [](auto& v, Field) { v.clear(); });
}

PointCloud PointCloud::empty_like() const {
  PointCloud out;
  out.origin = origin;
  out.timestamp = timestamp;
  out.meta = meta;
  out.fields = fields;
  return out;
}

void PointCloud::push_back_from(const PointCloud& other, std::size_t i) {
  if (other.origin == origin) {
    xyz.push_back(other.xyz[i]);
  } else {  // keep the absolute position when the two clouds have different origins
    xyz.push_back((other.position(i) - origin).cast<float>());
  }
  const auto copy = [&](auto& dst, const auto& src, Field f) {
    if (!has(f)) return;
    if (other.has(f)) {
      dst.push_back(src[i]);
    } else {
      dst.emplace_back();
    }
  };
  copy(intensity, other.intensity, kIntensity);
  copy(ring, other.ring, kRing);
  copy(time, other.time, kTime);
  copy(rgb, other.rgb, kRgb);
  copy(label, other.label, kLabel);
  copy(instance, other.instance, kInstance);
}

namespace {
// In for_each_field order.
constexpr const char* kFieldNames[] = {"intensity", "ring", "time", "rgb", "label", "instance"};
}  // namespace

void PointCloud::check_consistent() const {
  int index = 0;
  for_each_field(*this, [&](const auto& v, Field f) {
    const std::size_t expected = has(f) ? xyz.size() : 0;
    if (v.size() != expected) {
      throw std::logic_error(std::string("point cloud field '") + kFieldNames[index] + "' has " +
                             std::to_string(v.size()) + " entries, expected " +
                             std::to_string(expected));
    }
    ++index;
  });
}

void PointCloud::keep_if(const std::vector<bool>& keep) {
  if (keep.size() != xyz.size()) throw std::logic_error("keep_if: mask size differs from cloud");
  const auto compact = [&](auto& v) {
    std::size_t out = 0;
    for (std::size_t i = 0; i < v.size(); ++i) {
      if (keep[i]) v[out++] = v[i];
    }
    v.resize(out);
  };
  compact(xyz);
  for_each_field(*this, [&](auto& v, Field f) {
    if (has(f)) compact(v);
  });
}

void PointCloud::set_origin(const Vec3d& new_origin) {
  const Vec3d shift = origin - new_origin;
  for (Vec3f& p : xyz) p = (p.cast<double>() + shift).cast<float>();
  origin = new_origin;
}

}  // namespace waymark
