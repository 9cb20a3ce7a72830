// The scans-per-second bucket on explicit clocks: what it admits, what it
// refuses, the jitter a sensor at the limit may have, the credit for time the
// server held a stream back, and the book that keeps a session's bucket
// between its calls.
#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <vector>

#include "scan_rate.hpp"

namespace waymark::server {
namespace {

TEST(ScanRateLimiter, AdmitsItsBurstAtOnceThenItsRate) {
  // Times in eighths of a second, so the sums are exact.
  ScanRateLimiter limiter({8.0, 3.0}, 100.0);
  EXPECT_TRUE(limiter.admit(100.0));
  EXPECT_TRUE(limiter.admit(100.0));
  EXPECT_TRUE(limiter.admit(100.0));
  EXPECT_FALSE(limiter.admit(100.0)) << "the burst is spent";
  EXPECT_FALSE(limiter.admit(100.0625)) << "half a token";
  EXPECT_DOUBLE_EQ(limiter.wait_s(100.0625), 0.0625);
  EXPECT_TRUE(limiter.admit(100.125));
  // A refused scan takes nothing: the next token is due 1/8 s later all the same.
  EXPECT_FALSE(limiter.admit(100.1875));
  EXPECT_TRUE(limiter.admit(100.25));
  // Idle for long, the bucket holds its burst, not more.
  EXPECT_DOUBLE_EQ(limiter.tokens(200.0), 3.0);
}

TEST(ScanRateLimiter, ASensorAtTheLimitWithinTheJitterTheBurstAllowsIsNeverRefused) {
  // Burst 1 + 2 J rate: at 50 Hz and burst 50, J up to 0.49 s.
  const double rate = 50.0, burst = 50.0, jitter = 0.48;
  std::mt19937 random(7);
  std::uniform_real_distribution<double> offset(-jitter, jitter);
  ScanRateLimiter limiter({rate, burst}, 0.0);
  std::vector<double> arrivals;
  for (int k = 0; k < 5000; ++k) arrivals.push_back(10.0 + k / rate + offset(random));
  std::sort(arrivals.begin(), arrivals.end());  // the order the server reads them in
  int refused = 0;
  for (double t : arrivals) refused += limiter.admit(t) ? 0 : 1;
  EXPECT_EQ(refused, 0);

  // The same sensor 20 % over the limit: admitted are its burst and the rate's
  // tokens over the 83.3 s it sends, the rest refused.
  ScanRateLimiter over({rate, burst}, 0.0);
  refused = 0;
  for (int k = 0; k < 5000; ++k) refused += over.admit(10.0 + k / (1.2 * rate)) ? 0 : 1;
  EXPECT_NEAR(refused, 5000 - (burst + 4999 / (1.2 * rate) * rate), 2.0);
}

TEST(ScanRateLimiter, TimeTheServerHeldTheStreamBackIsNotHeldAgainstIt) {
  // A 10 Hz sensor held back 5 s: its 50 scans then arrive together.
  ScanRateLimiter limiter({10.0, 5.0}, 0.0);
  limiter.held_back(0.0, 5.0);
  int refused = 0;
  for (int k = 0; k < 50; ++k) refused += limiter.admit(5.0) ? 0 : 1;
  EXPECT_EQ(refused, 0);
  // The credit is what the hold was worth on top of the full bucket, no more.
  for (int k = 0; k < 5; ++k) EXPECT_TRUE(limiter.admit(5.0)) << "the burst after the hold " << k;
  EXPECT_FALSE(limiter.admit(5.0));
  // Without the hold the same catch-up is mostly refused.
  ScanRateLimiter plain({10.0, 5.0}, 0.0);
  refused = 0;
  for (int k = 0; k < 50; ++k) refused += plain.admit(5.0) ? 0 : 1;
  EXPECT_EQ(refused, 45);
  // A hold is credited up to kMaxHeldSeconds of scans.
  ScanRateLimiter long_hold({10.0, 5.0}, 0.0);
  long_hold.held_back(0.0, 1000.0);
  EXPECT_DOUBLE_EQ(long_hold.tokens(1000.0), 5.0 + 10.0 * ScanRateLimiter::kMaxHeldSeconds);
}

TEST(ScanRateLimiter, ZeroIsNoLimit) {
  ScanRateLimiter off({0.0, 1.0}, 0.0);
  for (int k = 0; k < 1000; ++k) ASSERT_TRUE(off.admit(0.0));
  EXPECT_EQ(off.wait_s(0.0), 0.0);
}

TEST(ScanRateBook, ASessionThatReconnectsGetsNoFreshBurst) {
  ScanRateBook book({10.0, 4.0});
  const double now = steady_seconds();
  {
    ScanRateBook::Lease lease = book.take(1, "robot", now);
    for (int k = 0; k < 4; ++k) ASSERT_TRUE(lease.limiter().admit(now));
  }
  EXPECT_EQ(book.resting(), 1u) << "a bucket in debt is kept";
  {
    ScanRateBook::Lease again = book.take(1, "robot", now);
    EXPECT_LT(again.limiter().tokens(now), 1.0);
    ScanRateBook::Lease other = book.take(1, "another", now);
    EXPECT_DOUBLE_EQ(other.limiter().tokens(now), 4.0) << "buckets are per session";
  }
  // Once full again a bucket is dropped: the book stays small.
  ScanRateBook quick({1000.0, 1.0});
  {
    ScanRateBook::Lease lease = quick.take(1, "a", steady_seconds());
    ASSERT_TRUE(lease.limiter().admit(steady_seconds()));
  }
  // 1 ms refills one token at 1000 Hz; wait for that, bounded.
  const double until = steady_seconds() + 5.0;
  while (steady_seconds() < until && quick.resting() != 0) {
    quick.take(9, "b", steady_seconds());  // taking and giving back sweeps
  }
  EXPECT_EQ(quick.resting(), 0u);
}

}  // namespace
}  // namespace waymark::server
