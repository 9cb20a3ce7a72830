#pragma once
// What a bench run was asked to do, for its JSON: the exact command line,
// whether any mode seeded it with the truth (such a run shows where a
// method's minimum lies, never how well it does on its own), and where the
// real data came from. A helped run can then never pass for an honest one.
#include <string>
#include <string_view>
#include <vector>

#include "bench_support.hpp"

namespace waymark::bench {

// Arguments that seed a run with ground truth or a reference pose.
inline bool is_truth_seeded(std::string_view arg) {
  return arg.find("truth") != std::string_view::npos;
}

// {"argv": [...], "truth_seeded": bool, "shared_data": "..."} as any JSON
// type with initializer-list construction (nlohmann::json, ordered_json).
template <class Json>
Json invocation(int argc, char** argv) {
  Json args = Json::array();
  bool truth = false;
  for (int i = 1; i < argc; ++i) {
    args.push_back(std::string(argv[i]));
    truth = truth || is_truth_seeded(argv[i]);
  }
  Json j;
  j["argv"] = args;
  j["truth_seeded"] = truth;
  j["shared_data"] = shared_data().lexically_normal().string();
  return j;
}

}  // namespace waymark::bench
