#pragma once
// Sessions of several maps streaming at once into one background MapBuilder,
// as waymarkd runs them, on every store backend: the suite ThreadSanitizer
// runs over waymark's own threads (scripts/tsan.sh). A backend joins by
// instantiating it, as test_concurrent_mapping.cpp does for SQLite:
//   INSTANTIATE_TEST_SUITE_P(Sqlite, ConcurrentMapping, ::testing::Values(backend));
#include <gtest/gtest.h>

#include "map_store_contract.hpp"

namespace waymark::test {

class ConcurrentMapping : public ::testing::TestWithParam<StoreBackend> {
 protected:
  std::unique_ptr<map::MapStore> open() { return GetParam().open(dir_.path()); }

 private:
  TempDir dir_;
};

}  // namespace waymark::test
