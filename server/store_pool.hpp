#pragma once
// Store connections for the server's own calls (keys, tenants, tiles,
// export). A connection is used by one thread at a time, so a call leases
// one and gives it back when done; the pool opens more as calls overlap and
// keeps at most `keep` idle ones.
#include <functional>
#include <memory>
#include <mutex>
#include <vector>

#include "map/map_store.hpp"

namespace waymark::server {

class StorePool {
 public:
  using Factory = std::function<std::unique_ptr<map::MapStore>()>;

  class Lease {
   public:
    Lease(StorePool& pool, std::unique_ptr<map::MapStore> store)
        : pool_(&pool), store_(std::move(store)) {}
    ~Lease() {
      if (store_) pool_->give_back(std::move(store_));
    }
    Lease(Lease&& other) noexcept = default;
    Lease(const Lease&) = delete;
    Lease& operator=(const Lease&) = delete;
    Lease& operator=(Lease&&) = delete;

    map::MapStore& operator*() const { return *store_; }
    map::MapStore* operator->() const { return store_.get(); }

   private:
    StorePool* pool_;
    std::unique_ptr<map::MapStore> store_;
  };

  explicit StorePool(Factory factory, std::size_t keep = 8)
      : factory_(std::move(factory)), keep_(keep) {}

  Lease lease() {
    {
      const std::lock_guard lock(mutex_);
      if (!idle_.empty()) {
        std::unique_ptr<map::MapStore> store = std::move(idle_.back());
        idle_.pop_back();
        return Lease(*this, std::move(store));
      }
    }
    return Lease(*this, factory_());
  }

 private:
  void give_back(std::unique_ptr<map::MapStore> store) {
    const std::lock_guard lock(mutex_);
    if (idle_.size() < keep_) idle_.push_back(std::move(store));
  }

  Factory factory_;
  std::size_t keep_;
  std::mutex mutex_;
  std::vector<std::unique_ptr<map::MapStore>> idle_;
};

}  // namespace waymark::server
