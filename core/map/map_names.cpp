// Finding maps by name when names are unique per tenant only.
#include <string>

#include "common/error.hpp"
#include "map/map_store.hpp"

namespace waymark::map {

namespace {

std::string tenant_label(MapStore& store, const MapInfo& map) {
  if (!map.tenant) return "(no tenant)";
  // Appended, not chained: GCC 12 warns falsely (-Wrestrict) on "'" + s.
  std::string label(1, '\'');
  label += store.get_tenant(*map.tenant).name;
  label += '\'';
  return label;
}

}  // namespace

std::optional<MapInfo> MapStore::find_map(const std::string& name) {
  std::vector<MapInfo> found = find_maps_named(name);
  if (found.empty()) return std::nullopt;
  if (found.size() == 1) return found.front();
  std::string holders;
  for (const MapInfo& m : found) {
    if (!holders.empty()) holders += ", ";
    holders += tenant_label(*this, m);
  }
  throw InputError(location(), "map name '" + name + "' is held by " +
                                   std::to_string(found.size()) + " tenants (" + holders +
                                   "): name one as TENANT:" + name);
}

MapAddress split_map_address(const std::string& address) {
  const std::size_t colon = address.rfind(':');
  if (colon == std::string::npos) return {std::nullopt, address};
  return {address.substr(0, colon), address.substr(colon + 1)};
}

std::optional<MapInfo> find_map_at(MapStore& store, const std::string& address) {
  const MapAddress parts = split_map_address(address);
  if (!parts.tenant) return store.find_map(parts.name);
  if (parts.tenant->empty()) return store.find_map(parts.name, std::nullopt);
  const std::optional<TenantInfo> tenant = store.find_tenant(*parts.tenant);
  if (!tenant) throw InputError(store.location(), "no tenant named '" + *parts.tenant + "'");
  return store.find_map(parts.name, tenant->id);
}

std::string qualified_map_name(MapStore& store, const MapInfo& map) {
  return (map.tenant ? store.get_tenant(*map.tenant).name : std::string()) + ":" + map.name;
}

}  // namespace waymark::map
