#include "mapping/events.hpp"

namespace waymark::mapping {

EventBus::Subscription EventBus::subscribe(Handler handler) {
  const std::lock_guard lock(mutex_);
  const Subscription id = next_++;
  handlers_.emplace(id, std::move(handler));
  return id;
}

void EventBus::unsubscribe(Subscription subscription) {
  const std::lock_guard lock(mutex_);
  handlers_.erase(subscription);
}

void EventBus::publish(const MapEvent& event) const {
  // Handlers are copied out so one may unsubscribe (or another subscribe)
  // while the event is delivered without deadlocking on the lock.
  std::vector<Handler> handlers;
  {
    const std::lock_guard lock(mutex_);
    handlers.reserve(handlers_.size());
    for (const auto& [id, handler] : handlers_) handlers.push_back(handler);
  }
  for (const Handler& handler : handlers) handler(event);
}

}  // namespace waymark::mapping
