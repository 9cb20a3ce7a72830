// waymark admin create-key|list-keys|revoke-key|grant-map --store URI: the
// tenants and API keys that waymarkd checks. Keys are shown once, when made;
// the store keeps a salted hash (auth/api_key.hpp).
#include <cstdio>
#include <ctime>
#include <iostream>
#include <string>

#include "args.hpp"
#include "auth/api_key.hpp"
#include "commands.hpp"
#include "common/error.hpp"
#include "map/map_store.hpp"
#include "output.hpp"

namespace waymark::cli {

namespace {

std::string iso_time(double unix_s) {
  const std::time_t t = static_cast<std::time_t>(unix_s);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char text[32];
  std::strftime(text, sizeof text, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return text;
}

int create_key(const Args& args) {
  ArgParser parser("admin create-key",
                   "--store URI --tenant NAME --role ingest|read|admin [--json]");
  parser.flag("json", "print one JSON object on stdout")
      .option("store", "the map store: sqlite:PATH or postgresql://...")
      .option("tenant", "the tenant the key acts for (created when new)")
      .option("role", "read (maps, tiles, export), ingest (and scans, sessions), admin (all)");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage() << "\nThe key is printed once; the store keeps only a hash.\n";
    return 0;
  }
  const std::string tenant_name = parser.require("tenant");
  const auto role = auth::parse_role(parser.require("role"));
  if (!role) throw UsageError("--role must be ingest, read or admin");
  auto store = map::open_map_store(parser.require("store"));
  map::Transaction tx(*store);
  std::optional<map::TenantInfo> tenant = store->find_tenant(tenant_name);
  const bool tenant_created = !tenant;
  if (!tenant) tenant = store->create_tenant(tenant_name);
  const auth::NewKey made = auth::make_api_key(tenant->id, *role);
  store->add_api_key(made.record);
  tx.commit();
  Json j;
  j["key"] = made.key;
  j["id"] = made.record.id;
  j["tenant"] = tenant->name;
  j["role"] = auth::role_name(*role);
  j["tenant_created"] = tenant_created;
  if (parser.has("json")) {
    print_json(j);
  } else {
    std::printf("%s\n", made.key.c_str());
    std::fprintf(stderr, "key %s for tenant '%s', role %s: shown once, keep it safe\n",
                 made.record.id.c_str(), tenant->name.c_str(), auth::role_name(*role));
  }
  return 0;
}

int list_keys(const Args& args) {
  ArgParser parser("admin list-keys", "--store URI [--tenant NAME] [--json]");
  parser.flag("json", "print one JSON object on stdout")
      .option("store", "the map store: sqlite:PATH or postgresql://...")
      .option("tenant", "only this tenant's keys");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage() << "\nLists key ids, never keys.\n";
    return 0;
  }
  auto store = map::open_map_store(parser.require("store"));
  std::optional<map::TenantId> only;
  if (const auto name = parser.get("tenant")) {
    const auto tenant = store->find_tenant(*name);
    if (!tenant) throw InputError(store->location(), "no tenant named '" + *name + "'");
    only = tenant->id;
  }
  Json keys = Json::array();
  for (const map::ApiKeyRecord& k : store->list_api_keys(only)) {
    Json row;
    row["id"] = k.id;
    row["tenant"] = store->get_tenant(k.tenant).name;
    row["role"] = auth::role_name(k.role);
    row["created"] = iso_time(k.created_unix_s);
    row["revoked"] = k.revoked;
    keys.push_back(row);
  }
  if (parser.has("json")) {
    print_json(Json{{"keys", keys}});
  } else {
    std::printf("%-18s %-16s %-7s %-21s %s\n", "id", "tenant", "role", "created", "state");
    for (const Json& row : keys) {
      std::printf("%-18s %-16s %-7s %-21s %s\n", row["id"].get<std::string>().c_str(),
                  row["tenant"].get<std::string>().c_str(), row["role"].get<std::string>().c_str(),
                  row["created"].get<std::string>().c_str(),
                  row["revoked"].get<bool>() ? "revoked" : "live");
    }
  }
  return 0;
}

int revoke_key(const Args& args) {
  ArgParser parser("admin revoke-key", "--store URI --id KEY_ID [--json]");
  parser.flag("json", "print one JSON object on stdout")
      .option("store", "the map store: sqlite:PATH or postgresql://...")
      .option("id", "the key's id (from list-keys, or the 16 hex digits after wmk_)");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage() << "\nA revoked key is refused from the next call on.\n";
    return 0;
  }
  std::string id = parser.require("id");
  // A whole key names its id too; accept it, but never echo it.
  if (const auto parts = auth::parse_api_key(id)) id = parts->id;
  auto store = map::open_map_store(parser.require("store"));
  const bool revoked = store->revoke_api_key(id);
  if (!revoked && !store->find_api_key(id)) {
    throw InputError(store->location(), "no API key with id '" + id + "'");
  }
  if (parser.has("json")) {
    print_json(Json{{"revoked", revoked}, {"id", id}});
  } else {
    std::printf(revoked ? "revoked %s\n" : "%s was already revoked\n", id.c_str());
  }
  return 0;
}

int grant_map(const Args& args) {
  ArgParser parser("admin grant-map", "--store URI --map NAME --tenant NAME [--json]");
  parser.flag("json", "print one JSON object on stdout")
      .option("store", "the map store: sqlite:PATH or postgresql://...")
      .option("map",
              "a map (e.g. one built with `waymark map build`); TENANT:NAME when"
              " several tenants hold the name")
      .option("tenant", "the tenant that is to own it (created when new)");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage() << "\nGives a map to a tenant, whose keys then reach it.\n";
    return 0;
  }
  const std::string map_name = parser.require("map");
  const std::string tenant_name = parser.require("tenant");
  auto store = map::open_map_store(parser.require("store"));
  map::Transaction tx(*store);
  const auto found = map::find_map_at(*store, map_name);
  if (!found) throw InputError(store->location(), "no map named '" + map_name + "'");
  std::optional<map::TenantInfo> tenant = store->find_tenant(tenant_name);
  if (!tenant) tenant = store->create_tenant(tenant_name);
  store->set_map_tenant(found->id, tenant->id);
  tx.commit();
  if (parser.has("json")) {
    print_json(Json{{"map", map_name}, {"tenant", tenant->name}});
  } else {
    std::printf("map '%s' now belongs to tenant '%s'\n", map_name.c_str(), tenant->name.c_str());
  }
  return 0;
}

}  // namespace

int run_admin(const Args& args) {
  const std::string usage =
      "usage: waymark admin create-key|list-keys|revoke-key|grant-map --store URI ... [--json]\n";
  if (args.empty() || args[0] == "--help" || args[0] == "-h") {
    std::cout << usage;
    return args.empty() ? 2 : 0;
  }
  const Args rest(args.begin() + 1, args.end());
  if (args[0] == "create-key") return create_key(rest);
  if (args[0] == "list-keys") return list_keys(rest);
  if (args[0] == "revoke-key") return revoke_key(rest);
  if (args[0] == "grant-map") return grant_map(rest);
  throw UsageError("unknown admin command '" + args[0] + "'");
}

}  // namespace waymark::cli
