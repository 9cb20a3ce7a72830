#include "session_pipeline.hpp"

#include "rpc_error.hpp"

namespace waymark::server {

SessionPipeline::SessionPipeline(mapping::Session& session, std::size_t capacity,
                                 OnResult on_result)
    : session_(session),
      capacity_(capacity == 0 ? 1 : capacity),
      on_result_(std::move(on_result)),
      worker_([this] { run(); }) {}

SessionPipeline::~SessionPipeline() {
  {
    const std::lock_guard lock(mutex_);
    closing_ = true;
  }
  changed_.notify_all();
  if (worker_.joinable()) worker_.join();
}

bool SessionPipeline::push(ScanItem item) {
  std::unique_lock lock(mutex_);
  changed_.wait(lock, [&] { return queue_.size() < capacity_ || failure_ || closing_; });
  if (failure_ || closing_) return false;
  queue_.push_back(std::move(item));
  lock.unlock();
  changed_.notify_all();
  return true;
}

void SessionPipeline::finish() {
  {
    std::unique_lock lock(mutex_);
    changed_.wait(lock, [&] { return (queue_.empty() && !busy_) || failure_; });
    closing_ = true;
  }
  changed_.notify_all();
  if (worker_.joinable()) worker_.join();
  if (failure_) std::rethrow_exception(failure_);
}

std::size_t SessionPipeline::pending() const {
  const std::lock_guard lock(mutex_);
  return queue_.size() + (busy_ ? 1 : 0);
}

void SessionPipeline::run() {
  for (;;) {
    ScanItem item;
    {
      std::unique_lock lock(mutex_);
      changed_.wait(lock, [&] { return !queue_.empty() || closing_; });
      if (queue_.empty()) return;  // closing with nothing left
      item = std::move(queue_.front());
      queue_.pop_front();
      busy_ = true;
    }
    changed_.notify_all();  // room in the queue
    try {
      if (item.refusal) {
        on_result_(mapping::ScanResult{}, item);
      } else {
        run_one(item);
      }
    } catch (...) {
      const std::lock_guard lock(mutex_);
      failure_ = std::current_exception();
      busy_ = false;
      queue_.clear();
      changed_.notify_all();
      return;
    }
    {
      const std::lock_guard lock(mutex_);
      busy_ = false;
    }
    changed_.notify_all();
  }
}

void SessionPipeline::run_one(const ScanItem& item) {
  if (item.extras.sequence && *item.extras.sequence > session_.next_sequence()) {
    throw RpcError(grpc::StatusCode::FAILED_PRECONDITION,
                   "scan sequence " + std::to_string(*item.extras.sequence) +
                       " skips ahead: the session expects " +
                       std::to_string(session_.next_sequence()) +
                       " next (resume from SessionInfo.next_sequence)");
  }
  const mapping::ScanResult result = session_.add_scan(item.cloud, item.extras);
  on_result_(result, item);
}

void describe_session(const map::MapInfo& map, const mapping::Session& session,
                      std::int64_t last_durable, bool resumed, pb::SessionInfo* out) {
  out->set_map(map.name);
  out->set_session(session.info().name);
  out->set_session_id(session.info().id);
  out->set_profile(session.info().sensor);
  out->set_next_sequence(session.next_sequence());
  out->set_last_durable_sequence(last_durable);
  out->set_keyframes(session.keyframes());
  out->set_resumed(resumed);
}

}  // namespace waymark::server
