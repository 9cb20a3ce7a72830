#include "place/place_database.hpp"

#include <algorithm>
#include <cmath>
#include <map>

#include "common/error.hpp"
#include "place/link3d_bow.hpp"

namespace waymark::place {

namespace {

const char* const kSource = "place database";

bool same_layout(const ScanContext& sc, const ScanContextOptions& o) {
  return sc.rings == o.rings && sc.sectors == o.sectors &&
         sc.cells.size() == static_cast<std::size_t>(o.rings * o.sectors) &&
         sc.ring_key.size() == static_cast<std::size_t>(o.rings) &&
         sc.sector_key.size() == static_cast<std::size_t>(o.sectors) &&
         sc.column_norm.size() == static_cast<std::size_t>(o.sectors);
}

}  // namespace

PlaceDatabase::PlaceDatabase(const PlaceOptions& options, const ScanContextOptions& context_options)
    : options_(options), context_options_(context_options) {
  BowOptions bow;
  bow.words_per_descriptor = options.bow_words_per_descriptor;
  bow_ = std::make_unique<Link3dBow>(bow);
}

PlaceDatabase::~PlaceDatabase() = default;
PlaceDatabase::PlaceDatabase(PlaceDatabase&&) noexcept = default;
PlaceDatabase& PlaceDatabase::operator=(PlaceDatabase&&) noexcept = default;

bool PlaceDatabase::contains(std::int64_t id) const {
  return index_of_.count(id) != 0;
}

void PlaceDatabase::add(const PlaceEntry& entry) {
  const std::string what = "keyframe " + std::to_string(entry.id);
  if (contains(entry.id)) throw InputError(kSource, what + " is already in the database");
  if (!std::isfinite(entry.time)) throw InputError(kSource, what + ": time is not finite");
  if (!same_layout(entry.context, context_options_)) {
    throw InputError(kSource, what + ": scan context of another layout (" +
                                  std::to_string(entry.context.rings) + "x" +
                                  std::to_string(entry.context.sectors) + ", database " +
                                  std::to_string(context_options_.rings) + "x" +
                                  std::to_string(context_options_.sectors) + ")");
  }
  const std::size_t index = ids_.size();
  bow_->add(index, entry.link3d);
  index_of_[entry.id] = index;
  ids_.push_back(entry.id);
  sessions_.push_back(entry.session);
  times_.push_back(entry.time);
  contexts_.push_back(entry.context);
  ring_keys_.insert(ring_keys_.end(), entry.context.ring_key.begin(), entry.context.ring_key.end());
}

bool PlaceDatabase::excluded(std::size_t i, const PlaceQuery& q) const {
  if (ids_[i] == q.id) return true;
  if (sessions_[i] != q.session) return false;
  return times_[i] > q.time - options_.exclude_recent_s;
}

std::vector<ScanContext> PlaceDatabase::describe(const PointCloud& scan,
                                                 const std::vector<double>& lateral_shifts_m,
                                                 const Eigen::Isometry3d& level) const {
  std::vector<ScanContext> out;
  out.push_back(make_scan_context(scan, context_options_, level));
  for (double dy : lateral_shifts_m) {
    out.push_back(make_scan_context(scan, context_options_, level, Eigen::Vector2d(0.0, dy)));
  }
  return out;
}

std::vector<PlaceCandidate> PlaceDatabase::query(const PlaceQuery& q) const {
  if (q.contexts.empty() && q.link3d.empty())
    throw InputError(kSource, "query without a scan context or LinK3D descriptors");
  for (const ScanContext& sc : q.contexts) {
    if (!same_layout(sc, context_options_))
      throw InputError(kSource, "query scan context of another layout");
  }
  if (!std::isfinite(q.time)) throw InputError(kSource, "query time is not finite");
  const std::size_t n = ids_.size();
  const int rings = context_options_.rings;

  // Source 1: ring-key pre-filter, then the full comparison.
  std::vector<PlaceCandidate> by_context;
  if (n > 0 && !q.contexts.empty()) {
    std::vector<std::size_t> pool;
    const std::size_t keep =
        std::min<std::size_t>(n, static_cast<std::size_t>(std::max(1, options_.prefilter)));
    std::vector<std::pair<float, std::size_t>> scored;
    scored.reserve(n);
    for (const ScanContext& sc : q.contexts) {
      scored.clear();
      const float* key = sc.ring_key.data();
      for (std::size_t i = 0; i < n; ++i) {
        if (excluded(i, q)) continue;
        const float* other = ring_keys_.data() + i * static_cast<std::size_t>(rings);
        float d = 0.0f;
        for (int r = 0; r < rings; ++r) {
          const float e = key[r] - other[r];
          d += e * e;
        }
        scored.push_back({d, i});
      }
      const std::size_t k = std::min(keep, scored.size());
      std::partial_sort(scored.begin(), scored.begin() + static_cast<std::ptrdiff_t>(k),
                        scored.end());
      for (std::size_t j = 0; j < k; ++j) pool.push_back(scored[j].second);
    }
    std::sort(pool.begin(), pool.end());
    pool.erase(std::unique(pool.begin(), pool.end()), pool.end());
    for (std::size_t i : pool) {
      PlaceCandidate c;
      c.id = ids_[i];
      c.session = sessions_[i];
      c.time = times_[i];
      for (std::size_t k = 0; k < q.contexts.size(); ++k) {
        const ScanContextMatch m =
            compare_scan_contexts(q.contexts[k], contexts_[i], options_.shift_candidates);
        if (m.distance < c.distance) {
          c.distance = m.distance;
          c.yaw_rad = m.yaw_rad;
          c.has_yaw = true;
          c.context_index = static_cast<int>(k);
        }
      }
      if (c.distance <= options_.max_distance) {
        c.source = "scan_context";
        by_context.push_back(c);
      }
    }
    std::sort(by_context.begin(), by_context.end(),
              [](const PlaceCandidate& a, const PlaceCandidate& b) {
                return a.distance != b.distance ? a.distance < b.distance : a.id < b.id;
              });
    if (by_context.size() > static_cast<std::size_t>(options_.top_k))
      by_context.resize(static_cast<std::size_t>(options_.top_k));
  }

  // Source 2: LinK3D bag of words.
  std::vector<BowHit> hits;
  if (n > 0 && !q.link3d.empty()) {
    hits = bow_->query(q.link3d, options_.bow_min_votes, static_cast<std::size_t>(options_.top_k),
                       [&](std::size_t i) { return excluded(i, q); });
  }

  // Merge: rank = best of the two ranks; found by both first.
  struct Ranked {
    PlaceCandidate c;
    int rank = 0;
    int sources = 0;
  };
  std::map<std::int64_t, Ranked> merged;
  for (std::size_t r = 0; r < by_context.size(); ++r) {
    Ranked& m = merged[by_context[r].id];
    m.c = by_context[r];
    m.rank = static_cast<int>(r);
    m.sources = 1;
  }
  for (std::size_t r = 0; r < hits.size(); ++r) {
    const std::size_t i = hits[r].entry;
    auto it = merged.find(ids_[i]);
    if (it == merged.end()) {
      Ranked m;
      m.c.id = ids_[i];
      m.c.session = sessions_[i];
      m.c.time = times_[i];
      m.c.source = "bow";
      m.rank = static_cast<int>(r);
      it = merged.emplace(ids_[i], m).first;
    } else {
      it->second.c.source = "both";
      it->second.rank = std::min(it->second.rank, static_cast<int>(r));
    }
    it->second.c.bow_votes = hits[r].votes;
    ++it->second.sources;
  }
  std::vector<Ranked> ranked;
  for (auto& [id, m] : merged) ranked.push_back(m);
  std::sort(ranked.begin(), ranked.end(), [](const Ranked& a, const Ranked& b) {
    if (a.sources != b.sources) return a.sources > b.sources;
    if (a.rank != b.rank) return a.rank < b.rank;
    return a.c.distance < b.c.distance;
  });
  std::vector<PlaceCandidate> out;
  out.reserve(ranked.size());
  for (const Ranked& r : ranked) out.push_back(r.c);
  return out;
}

}  // namespace waymark::place
