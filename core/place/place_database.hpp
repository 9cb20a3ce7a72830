#pragma once
// The place database over keyframes: where have we been that looks like
// this scan? Two candidate sources, each a ranked list, merged:
//   scan_context  the polar height descriptor (scan_context.hpp): a ring-key
//                 pre-filter (rotation invariant, brute force over a flat
//                 array) picks `prefilter` entries, the full descriptor
//                 comparison ranks them and gives a rough yaw;
//   bow           LinK3D descriptors in an inverted index (link3d_bow.hpp),
//                 when the entries and the query carry them.
// Search is by appearance only: a keyframe far from the current pose
// estimate is searched as any other (odometry drifts). Skipped: the same
// session's keyframes within `exclude_recent_s` of the query (and later
// ones), and the query's own id.
//
// A candidate is only a hypothesis: verify it geometrically
// (verify.hpp, place::verify_candidate) before it becomes a loop edge.
//
// Threads: add() and query() must not run at the same time; several query()
// calls may (they only read). The map worker that owns a map owns its
// database, so one thread at a time is the intended use.
#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include "features/link3d.hpp"
#include "place/scan_context.hpp"

namespace waymark::place {

struct PlaceEntry {
  std::int64_t id = 0;  // keyframe id (unique in the database)
  std::int64_t session = 0;
  double time = 0.0;  // seconds, the keyframe's timestamp
  ScanContext context;
  // Optional: the keyframe's LinK3D descriptors for the BoW source.
  std::vector<features::Link3dDescriptor> link3d;
};

struct PlaceQuery {
  std::int64_t id = -1;  // the query keyframe's own id when it is in the database (skipped)
  std::int64_t session = 0;
  double time = 0.0;
  // The scan's descriptor first; more descriptors of the same scan (e.g.
  // built with a lateral shift for a revisit on the other lane) may follow:
  // each entry is scored by the best of them.
  std::vector<ScanContext> contexts;
  std::vector<features::Link3dDescriptor> link3d;  // optional (BoW source)
};

struct PlaceOptions {
  double exclude_recent_s = 30.0;  // same session, this close in time (or later): skipped
  int prefilter = 30;              // ring-key nearest entries per query descriptor
  int shift_candidates = 3;        // sector-key shifts refined per comparison
  double max_distance = 0.35;      // scan-context distance above this is no candidate
  int top_k = 5;                   // per source
  // BoW source (link3d_bow.hpp).
  int bow_min_votes = 6;  // query descriptors matched in the entry
  int bow_words_per_descriptor = 10;
};

struct PlaceCandidate {
  std::int64_t id = 0;
  std::int64_t session = 0;
  double time = 0.0;
  double distance = std::numeric_limits<double>::infinity();  // scan context (lower is better)
  bool has_yaw = false;
  double yaw_rad = 0.0;   // rough yaw of T_candidate_query (scan context), when has_yaw
  int context_index = 0;  // which query descriptor matched best
  int bow_votes = 0;      // BoW source: query descriptors matched in the entry
  std::string source;     // "scan_context", "bow", "both" (or the caller's own, e.g. "proximity")
  // A full pose hypothesis T_candidate_query (e.g. from a pose graph that
  // already joins the two keyframes): verification refines from it and does
  // not fall back to a global search.
  bool has_pose = false;
  Eigen::Matrix4d pose = Eigen::Matrix4d::Identity();
};

class Link3dBow;

class PlaceDatabase {
 public:
  explicit PlaceDatabase(const PlaceOptions& options = {},
                         const ScanContextOptions& context_options = {});
  ~PlaceDatabase();
  PlaceDatabase(PlaceDatabase&&) noexcept;
  PlaceDatabase& operator=(PlaceDatabase&&) noexcept;

  const PlaceOptions& options() const { return options_; }
  const ScanContextOptions& context_options() const { return context_options_; }

  // Throws InputError (the database unchanged) for a duplicate id, a
  // non-finite time or a descriptor of another layout than context_options.
  void add(const PlaceEntry& entry);

  // Ranked candidates, best first: entries found by both sources, then the
  // rest by their rank in their own source. Throws InputError for a query
  // without a usable descriptor.
  std::vector<PlaceCandidate> query(const PlaceQuery& query) const;

  std::size_t size() const { return ids_.size(); }
  bool contains(std::int64_t id) const;

  // The query descriptors of a scan: itself, then one per lateral shift (metres,
  // +y = left of the sensor) in `lateral_shifts_m`.
  std::vector<ScanContext> describe(
      const PointCloud& scan, const std::vector<double>& lateral_shifts_m = {},
      const Eigen::Isometry3d& level = Eigen::Isometry3d::Identity()) const;

 private:
  bool excluded(std::size_t index, const PlaceQuery& query) const;

  PlaceOptions options_;
  ScanContextOptions context_options_;
  std::vector<std::int64_t> ids_;
  std::unordered_map<std::int64_t, std::size_t> index_of_;
  std::vector<std::int64_t> sessions_;
  std::vector<double> times_;
  std::vector<ScanContext> contexts_;
  std::vector<float> ring_keys_;  // size() x rings, flat
  std::unique_ptr<Link3dBow> bow_;
};

}  // namespace waymark::place
