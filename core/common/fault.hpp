#pragma once
// Named fault-injection points for the crash-recovery tests. A point is one
// line in the code, WAYMARK_FAULT_POINT("scan.after_commit"); setting
//
//   WAYMARK_FAULT=scan.after_commit:3
//
// in a process's environment kills that process with SIGKILL the 3rd time it
// passes the point (after one line on stderr naming the point, for the test
// to check it was reached). The variable is read once, when the program
// starts; when it is unset a point costs one load and a branch not taken.
// The points: docs/reliability.md.
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <string>

namespace waymark::fault {
namespace detail {

struct Plan {
  std::string name;
  long count = 1;
  std::atomic<long> passes{0};
};

// "name:count" or "name" (count 1); nullptr when unset or empty.
inline Plan* read_plan() {
  const char* text = std::getenv("WAYMARK_FAULT");
  if (text == nullptr || *text == '\0') return nullptr;
  auto* plan = new Plan;  // lives as long as the process
  const char* colon = std::strrchr(text, ':');
  plan->name = colon ? std::string(text, colon) : std::string(text);
  if (colon) plan->count = std::max(1L, std::strtol(colon + 1, nullptr, 10));
  return plan;
}

inline Plan* const plan = read_plan();

inline void pass(const char* name) {
  if (plan->name != name) return;
  if (plan->passes.fetch_add(1) + 1 != plan->count) return;
  // write(2) only: the process may be in any state here.
  const std::string line =
      "waymark fault: " + plan->name + " pass " + std::to_string(plan->count) + ": SIGKILL\n";
  [[maybe_unused]] const ssize_t ignored = ::write(STDERR_FILENO, line.data(), line.size());
  ::kill(::getpid(), SIGKILL);
}

}  // namespace detail

inline void point(const char* name) {
  if (detail::plan != nullptr) [[unlikely]]
    detail::pass(name);
}

}  // namespace waymark::fault

#define WAYMARK_FAULT_POINT(name) ::waymark::fault::point(name)
