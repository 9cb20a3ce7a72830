#pragma once
// The scans-per-second limit of a session: a token bucket, and the book that
// keeps each session's bucket between its calls.
//
// Tokens come at `per_second` up to `burst`; a scan takes one. A sensor at
// exactly the limit rate whose scans arrive up to J seconds early or late
// needs a burst of 1 + 2 J per_second (the default, 50 at 50 Hz, takes
// +-0.49 s); a sensor below the limit refills faster than it spends and also
// rides out a gap of burst / its rate seconds (5 s for a 10 Hz LiDAR) after
// which its held-up scans come at once.
//
// Time the server itself held a stream back (its session queue full, so the
// reader stopped reading) is not held against the client: the scans its
// sensor made meanwhile wait in the transport and arrive together, so for
// that time the bucket fills past its burst, up to kMaxHeldSeconds of scans.
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <utility>

#include "map/map_types.hpp"

namespace waymark::server {

struct ScanRateLimit {
  double per_second = 50.0;  // 0: no limit
  double burst = 50.0;       // scans at once, >= 1
};

class ScanRateLimiter {
 public:
  // The longest hold credited (the store's own bound on a writer's wait).
  static constexpr double kMaxHeldSeconds = 60.0;

  // Starts full at `now_s` (seconds on any steady clock).
  ScanRateLimiter(const ScanRateLimit& limit, double now_s);

  bool enabled() const { return limit_.per_second > 0.0; }
  const ScanRateLimit& limit() const { return limit_; }
  // A scan arriving at `now_s` takes a token: false when there is none (the
  // scan is over the limit and takes nothing).
  bool admit(double now_s);
  // Seconds from `now_s` until a token is there (0: there is one now).
  double wait_s(double now_s);
  // The server held the stream back from `from_s` to `to_s`.
  void held_back(double from_s, double to_s);
  // Tokens at `now_s` (for tests and the book).
  double tokens(double now_s);

 private:
  void refill(double now_s);

  ScanRateLimit limit_;
  double tokens_;
  double last_s_;
};

// Every session's bucket, so that a client that ends its call and opens
// another does not get a fresh burst: a session's call takes its bucket and
// gives it back when it ends. Buckets that have filled up again are dropped
// (a new one is the same).
class ScanRateBook {
 public:
  using Key = std::pair<map::MapId, std::string>;
  explicit ScanRateBook(const ScanRateLimit& limit) : limit_(limit) {}

  class Lease {
   public:
    Lease(ScanRateBook* book, Key key, ScanRateLimiter limiter)
        : book_(book), key_(std::move(key)), limiter_(limiter) {}
    ~Lease();
    Lease(Lease&& other) noexcept
        : book_(other.book_), key_(std::move(other.key_)), limiter_(other.limiter_) {
      other.book_ = nullptr;
    }
    Lease(const Lease&) = delete;
    Lease& operator=(const Lease&) = delete;
    Lease& operator=(Lease&&) = delete;
    ScanRateLimiter& limiter() { return limiter_; }

   private:
    ScanRateBook* book_;
    Key key_;
    ScanRateLimiter limiter_;
  };

  // The session's bucket (one call holds a session at a time: the registry's claim).
  Lease take(map::MapId map, const std::string& session, double now_s);
  std::size_t resting() const;

 private:
  void give_back(Key key, ScanRateLimiter limiter, double now_s);

  ScanRateLimit limit_;
  mutable std::mutex mutex_;
  std::map<Key, ScanRateLimiter> resting_;
};

// Seconds on the steady clock.
double steady_seconds();

// The refusal text of a scan over the limit.
std::string rate_refusal(const ScanRateLimit& limit, std::uint64_t index);

}  // namespace waymark::server
