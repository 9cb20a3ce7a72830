#pragma once
// The MapStore contract: one parameterised test suite that every backend
// must pass. A backend joins by instantiating it with a StoreBackend, e.g.
//   INSTANTIATE_TEST_SUITE_P(Sqlite, MapStoreContract, ::testing::Values(backend));
// (test_map_store.cpp does so for SQLite).
#include <gtest/gtest.h>

#include <filesystem>
#include <functional>
#include <memory>
#include <ostream>
#include <string>

#include "map/map_store.hpp"
#include "test_support.hpp"

namespace waymark::test {

struct StoreBackend {
  std::string name;
  // Opens the store kept under `dir`, creating it on first use; opening the
  // same dir again must reach the same data.
  std::function<std::unique_ptr<map::MapStore>(const std::filesystem::path& dir)> open;
};

// gtest prints a parameter into the test's listing; without this it would be
// the struct's raw bytes.
inline void PrintTo(const StoreBackend& backend, std::ostream* os) {
  *os << backend.name;
}

inline std::string backend_name(const ::testing::TestParamInfo<StoreBackend>& info) {
  return info.param.name;
}

class MapStoreContract : public ::testing::TestWithParam<StoreBackend> {
 protected:
  std::unique_ptr<map::MapStore> open() { return GetParam().open(dir_.path()); }
  const std::filesystem::path& dir() const { return dir_.path(); }

 private:
  TempDir dir_;
};

}  // namespace waymark::test
