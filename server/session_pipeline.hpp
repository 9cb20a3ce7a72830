#pragma once
// The session worker: one thread per open session runs its scans through
// core/mapping's Session::add_scan in arrival order, fed by a bounded queue.
// The RPC's reading thread blocks on push() while the queue is full, so a
// client sending faster than odometry runs is held back by gRPC's flow
// control instead of filling the server's memory.
#include <condition_variable>
#include <deque>
#include <exception>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include "mapping/session.hpp"
#include "service_context.hpp"

namespace waymark::server {

struct ScanItem {
  PointCloud cloud;
  mapping::ScanExtras extras;
  // A scan the reader refused (why): it is not run, but its place in the
  // queue keeps its acknowledgement in order with the others.
  std::optional<std::string> refusal;
};

class SessionPipeline {
 public:
  // Called on the worker thread after each scan, in order (for a refused
  // item with a default ScanResult: nothing was run). An exception
  // from it stops the worker (finish() rethrows it).
  using OnResult = std::function<void(const mapping::ScanResult&, const ScanItem&)>;

  SessionPipeline(mapping::Session& session, std::size_t capacity, OnResult on_result);
  ~SessionPipeline();
  SessionPipeline(const SessionPipeline&) = delete;
  SessionPipeline& operator=(const SessionPipeline&) = delete;

  // Queues a scan, waiting while the queue is full. False when the worker
  // has stopped on a failure (finish() tells which).
  bool push(ScanItem item);
  // Waits for the queued scans to be processed, stops the worker and
  // rethrows its failure, if any.
  void finish();
  // Scans queued or being processed.
  std::size_t pending() const;

 private:
  void run();
  void run_one(const ScanItem& item);

  mapping::Session& session_;
  std::size_t capacity_;
  OnResult on_result_;
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  std::deque<ScanItem> queue_;
  bool busy_ = false;
  bool closing_ = false;
  std::exception_ptr failure_;
  std::thread worker_;
};

// The API's view of a session opened through the facade.
void describe_session(const map::MapInfo& map, const mapping::Session& session,
                      std::int64_t last_durable, bool resumed, pb::SessionInfo* out);

}  // namespace waymark::server
