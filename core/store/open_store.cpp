// open_map_store: picks a backend from a store URI.
#include <string_view>

#include "common/error.hpp"
#include "map/map_store.hpp"
#include "store/sqlite_store.hpp"
#ifdef WAYMARK_WITH_POSTGRES
#include "store/postgres_store.hpp"
#endif

namespace waymark::map {

std::unique_ptr<MapStore> open_map_store(const std::string& uri, const StoreOptions& options) {
  const std::string_view text(uri);
  if (text.rfind("postgresql://", 0) == 0 || text.rfind("postgres://", 0) == 0) {
#ifdef WAYMARK_WITH_POSTGRES
    return std::make_unique<store::PostgresStore>(uri, options);
#else
    throw InputError(uri, "the PostgreSQL store backend is not part of this build");
#endif
  }
  std::string path = uri;
  if (text.rfind("sqlite:", 0) == 0) path = uri.substr(7);
  if (path.rfind("//", 0) == 0) path = path.substr(2);  // sqlite://PATH
  if (path.empty()) throw InputError(uri, "store URI names no file");
  return std::make_unique<store::SqliteStore>(path, options);
}

std::unique_ptr<StoreListener> open_store_listener(const std::string& uri) {
  const std::string_view text(uri);
  if (text.rfind("postgresql://", 0) == 0 || text.rfind("postgres://", 0) == 0) {
#ifdef WAYMARK_WITH_POSTGRES
    return std::make_unique<store::PostgresListener>(uri);
#else
    throw InputError(uri, "the PostgreSQL store backend is not part of this build");
#endif
  }
  return nullptr;
}

}  // namespace waymark::map
