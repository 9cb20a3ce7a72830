#pragma once
// At most a fixed number of calls of one kind at once. A call over the limit
// is refused, not queued: each such call may hold hundreds of megabytes (an
// aerial alignment keeps its whole UAV cloud), so queueing them would hold
// their streams' memory too.
#include <cstddef>
#include <mutex>

namespace waymark::server {

class CallSlots {
 public:
  explicit CallSlots(std::size_t max) : max_(max) {}
  CallSlots(const CallSlots&) = delete;
  CallSlots& operator=(const CallSlots&) = delete;

  // A taken slot, given back when it goes; empty when none was free.
  class Held {
   public:
    Held() = default;
    Held(Held&& other) noexcept : owner_(other.owner_) { other.owner_ = nullptr; }
    Held& operator=(Held&&) = delete;
    Held(const Held&) = delete;
    Held& operator=(const Held&) = delete;
    ~Held() {
      if (owner_ != nullptr) owner_->give_back();
    }
    explicit operator bool() const { return owner_ != nullptr; }

   private:
    friend class CallSlots;
    explicit Held(CallSlots* owner) : owner_(owner) {}
    CallSlots* owner_ = nullptr;
  };

  Held try_take() {
    const std::lock_guard lock(mutex_);
    if (taken_ >= max_) return Held();
    ++taken_;
    return Held(this);
  }
  std::size_t max() const { return max_; }

 private:
  void give_back() {
    const std::lock_guard lock(mutex_);
    --taken_;
  }

  const std::size_t max_;
  std::mutex mutex_;
  std::size_t taken_ = 0;
};

}  // namespace waymark::server
