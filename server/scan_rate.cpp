#include "scan_rate.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>

namespace waymark::server {

ScanRateLimiter::ScanRateLimiter(const ScanRateLimit& limit, double now_s)
    : limit_{limit.per_second, std::max(1.0, limit.burst)}, tokens_(limit_.burst), last_s_(now_s) {}

void ScanRateLimiter::refill(double now_s) {
  const double elapsed = now_s - last_s_;
  if (elapsed <= 0.0) return;  // a clock read out of order adds nothing
  last_s_ = now_s;
  // Credit from a hold above the burst is spent, not topped up.
  if (tokens_ < limit_.burst) {
    tokens_ = std::min(limit_.burst, tokens_ + elapsed * limit_.per_second);
  }
}

bool ScanRateLimiter::admit(double now_s) {
  if (!enabled()) return true;
  refill(now_s);
  if (tokens_ < 1.0) return false;
  tokens_ -= 1.0;
  return true;
}

double ScanRateLimiter::wait_s(double now_s) {
  if (!enabled()) return 0.0;
  refill(now_s);
  return tokens_ >= 1.0 ? 0.0 : (1.0 - tokens_) / limit_.per_second;
}

void ScanRateLimiter::held_back(double from_s, double to_s) {
  if (!enabled() || to_s <= from_s) return;
  refill(from_s);
  const double ceiling = limit_.burst + kMaxHeldSeconds * limit_.per_second;
  tokens_ = std::max(tokens_, std::min(ceiling, tokens_ + (to_s - from_s) * limit_.per_second));
  last_s_ = std::max(last_s_, to_s);
}

double ScanRateLimiter::tokens(double now_s) {
  refill(now_s);
  return tokens_;
}

ScanRateBook::Lease::~Lease() {
  if (book_ != nullptr) book_->give_back(std::move(key_), limiter_, steady_seconds());
}

ScanRateBook::Lease ScanRateBook::take(map::MapId map, const std::string& session, double now_s) {
  Key key(map, session);
  const std::lock_guard lock(mutex_);
  const auto it = resting_.find(key);
  if (it == resting_.end()) return {this, std::move(key), ScanRateLimiter(limit_, now_s)};
  const ScanRateLimiter limiter = it->second;
  resting_.erase(it);
  return {this, std::move(key), limiter};
}

void ScanRateBook::give_back(Key key, ScanRateLimiter limiter, double now_s) {
  const std::lock_guard lock(mutex_);
  // Full buckets are as good as new ones: the book keeps only sessions that
  // ended their call in debt, so it stays as small as the recent traffic.
  for (auto it = resting_.begin(); it != resting_.end();) {
    it = it->second.tokens(now_s) >= it->second.limit().burst ? resting_.erase(it) : std::next(it);
  }
  if (limiter.enabled() && limiter.tokens(now_s) < limiter.limit().burst) {
    resting_.insert_or_assign(std::move(key), limiter);
  }
}

std::size_t ScanRateBook::resting() const {
  const std::lock_guard lock(mutex_);
  return resting_.size();
}

double steady_seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

std::string rate_refusal(const ScanRateLimit& limit, std::uint64_t index) {
  char text[320];
  std::snprintf(text, sizeof text,
                "RESOURCE_EXHAUSTED: scan %llu came over the session's limit of %g scans a second"
                " (bursts of up to %g): send at most %g scans a second (waymark stream --rate);"
                " the scan was not stored, the session goes on",
                static_cast<unsigned long long>(index), limit.per_second, limit.burst,
                limit.per_second);
  return text;
}

}  // namespace waymark::server
