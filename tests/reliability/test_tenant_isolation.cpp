// Tenant isolation on every RPC of waymark.v1 and every HTTP route under
// /api: one table row per RPC and per route, each called with another
// tenant's key, a read-only key of the owner, no key and a revoked key. The
// row states the precise status for each; no reply to a stranger may carry
// the owner's data. The RPCs are enumerated from the service descriptors of
// the proto file and the routes from the HTTP server's own route table, so a
// new RPC or route without a row fails here.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <chrono>
#include <functional>
#include <map>
#include <memory>
#include <regex>
#include <set>
#include <string>
#include <tuple>
#include <vector>

#include "auth/api_key.hpp"
#include "http/http_server.hpp"
#include "http/httplib_include.hpp"
#include "map/map_store.hpp"
#include "server.hpp"
#include "server_test_support.hpp"
#include "test_support.hpp"
#include "waymark/v1/waymark.grpc.pb.h"
#include "waymark_client.hpp"

namespace waymark::server {
namespace {

using grpc::StatusCode;

// The owner's data: a stranger's reply must contain none of these.
constexpr const char* kOwnerTenant = "acme";
constexpr const char* kOwnerMap = "site-north";
constexpr const char* kOwnerSession = "run-7f3c";

enum class Caller { kOtherTenant, kReadOnly, kNoKey, kRevoked };
constexpr Caller kCallers[] = {Caller::kOtherTenant, Caller::kReadOnly, Caller::kNoKey,
                               Caller::kRevoked};

const char* caller_name(Caller c) {
  switch (c) {
    case Caller::kOtherTenant:
      return "another tenant's key";
    case Caller::kReadOnly:
      return "the owner's read-only key";
    case Caller::kNoKey:
      return "no key";
    case Caller::kRevoked:
      return "a revoked key";
  }
  return "?";
}

// What came back from one call: its status, and every reply message
// serialised (the bytes a stranger might read the owner's data in).
struct Outcome {
  grpc::Status status;
  std::string replies;
};

struct OwnerData {
  std::string tile_name;  // "L0_x_y_z" of one of the map's tiles
  pb::TileKey tile_key;
  pb::PointCloud scan;  // a scan of the drive, for QueryPlace
  // An admin key of the other tenant, which takes back the map a stranger's
  // CreateMap makes (the rows after it must find the owner's name unheld).
  std::string other_admin_key;
};

using RpcCall =
    std::function<Outcome(pb::MapService::Stub&, grpc::ClientContext&, const OwnerData&)>;

template <class Reply>
Outcome unary_outcome(const grpc::Status& status, const Reply& reply) {
  return {status, status.ok() ? reply.SerializeAsString() : std::string()};
}

// Reads a server stream to its end.
template <class Reader, class Message>
Outcome drain_stream(Reader& reader, Message& message) {
  Outcome out;
  while (reader->Read(&message)) out.replies += message.SerializeAsString();
  out.status = reader->Finish();
  return out;
}

pb::SessionStart owner_start() {
  pb::SessionStart start;
  start.set_map(kOwnerMap);
  start.set_session(kOwnerSession);
  return start;
}

struct RpcCase {
  RpcCall call;
  // The status per caller.
  std::map<Caller, StatusCode> expected;
  // A call that runs until cancelled gets a short deadline; others a long
  // one (the machine may be loaded).
  double deadline_s = 60.0;
  // The reply is the caller's own map of the name it chose (CreateMap):
  // the owner's map name in it is no leak.
  bool names_own_map = false;
};

// Deletes the map `name` as the key's tenant sees it; throws when refused.
void delete_as(pb::MapService::Stub& stub, const std::string& key, const std::string& name) {
  grpc::ClientContext context;
  context.AddMetadata("authorization", "Bearer " + key);
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
  pb::DeleteMapRequest q;
  q.set_name(name);
  pb::DeleteMapResponse a;
  const grpc::Status status = stub.DeleteMap(&context, q, &a);
  if (!status.ok()) throw std::runtime_error("DeleteMap " + name + ": " + status.error_message());
}

// Every caller but the read-only one is refused the same way on most rows.
std::map<Caller, StatusCode> expect(StatusCode other, StatusCode read_only) {
  return {{Caller::kOtherTenant, other},
          {Caller::kReadOnly, read_only},
          {Caller::kNoKey, StatusCode::UNAUTHENTICATED},
          {Caller::kRevoked, StatusCode::UNAUTHENTICATED}};
}

// One row per RPC, keyed by its full name. Rules the rows follow: a key
// below the RPC's role gets PERMISSION_DENIED before any map is looked up;
// another tenant's map is NOT_FOUND, as if it did not exist; Register and
// AlignAerial touch no map (an empty request is INVALID_ARGUMENT for all
// authenticated callers).
std::map<std::string, RpcCase> rpc_table() {
  std::map<std::string, RpcCase> t;
  const std::string s = "waymark.v1.MapService.";
  t[s + "CreateMap"] = {[](auto& stub, auto& ctx, const OwnerData& owner) {
                          pb::CreateMapRequest q;
                          q.set_name(kOwnerMap);
                          pb::MapInfo a;
                          const Outcome out = unary_outcome(stub.CreateMap(&ctx, q, &a), a);
                          if (out.status.ok() && a.tenant() != kOwnerTenant) {
                            delete_as(stub, owner.other_admin_key, kOwnerMap);
                          }
                          return out;
                        },
                        // Map names are unique per tenant: the owner's name is
                        // no obstacle to another tenant, which gets a map of
                        // its own (TenantMapNames below checks what it sees).
                        expect(StatusCode::OK, StatusCode::PERMISSION_DENIED), 60.0, true};
  t[s + "GetMap"] = {[](auto& stub, auto& ctx, const OwnerData&) {
                       pb::GetMapRequest q;
                       q.set_name(kOwnerMap);
                       pb::MapInfo a;
                       return unary_outcome(stub.GetMap(&ctx, q, &a), a);
                     },
                     expect(StatusCode::NOT_FOUND, StatusCode::OK)};
  t[s + "ListMaps"] = {[](auto& stub, auto& ctx, const OwnerData&) {
                         pb::ListMapsRequest q;
                         pb::ListMapsResponse a;
                         return unary_outcome(stub.ListMaps(&ctx, q, &a), a);
                       },
                       expect(StatusCode::OK, StatusCode::OK)};
  t[s + "DeleteMap"] = {[](auto& stub, auto& ctx, const OwnerData&) {
                          pb::DeleteMapRequest q;
                          q.set_name(kOwnerMap);
                          pb::DeleteMapResponse a;
                          return unary_outcome(stub.DeleteMap(&ctx, q, &a), a);
                        },
                        expect(StatusCode::PERMISSION_DENIED, StatusCode::PERMISSION_DENIED)};
  t[s + "OpenSession"] = {[](auto& stub, auto& ctx, const OwnerData&) {
                            pb::OpenSessionRequest q;
                            *q.mutable_start() = owner_start();
                            pb::SessionInfo a;
                            return unary_outcome(stub.OpenSession(&ctx, q, &a), a);
                          },
                          expect(StatusCode::NOT_FOUND, StatusCode::PERMISSION_DENIED)};
  t[s + "CloseSession"] = {[](auto& stub, auto& ctx, const OwnerData&) {
                             pb::CloseSessionRequest q;
                             q.set_map(kOwnerMap);
                             q.set_session(kOwnerSession);
                             pb::SessionInfo a;
                             return unary_outcome(stub.CloseSession(&ctx, q, &a), a);
                           },
                           expect(StatusCode::NOT_FOUND, StatusCode::PERMISSION_DENIED)};
  t[s + "ListSessions"] = {[](auto& stub, auto& ctx, const OwnerData&) {
                             pb::ListSessionsRequest q;
                             q.set_map(kOwnerMap);
                             pb::ListSessionsResponse a;
                             return unary_outcome(stub.ListSessions(&ctx, q, &a), a);
                           },
                           expect(StatusCode::NOT_FOUND, StatusCode::OK)};
  t[s + "StreamScans"] = {[](auto& stub, auto& ctx, const OwnerData&) {
                            auto stream = stub.StreamScans(&ctx);
                            pb::StreamScansRequest q;
                            *q.mutable_start() = owner_start();
                            stream->Write(q);
                            stream->WritesDone();
                            pb::StreamScansResponse a;
                            return drain_stream(stream, a);
                          },
                          expect(StatusCode::NOT_FOUND, StatusCode::PERMISSION_DENIED)};
  t[s + "UploadScans"] = {[](auto& stub, auto& ctx, const OwnerData&) {
                            pb::UploadScansResponse a;
                            auto stream = stub.UploadScans(&ctx, &a);
                            pb::UploadScansRequest q;
                            *q.mutable_start() = owner_start();
                            stream->Write(q);
                            stream->WritesDone();
                            const grpc::Status status = stream->Finish();
                            return unary_outcome(status, a);
                          },
                          expect(StatusCode::NOT_FOUND, StatusCode::PERMISSION_DENIED)};
  t[s + "Register"] = {[](auto& stub, auto& ctx, const OwnerData&) {
                         pb::RegisterRequest q;
                         pb::RegisterResponse a;
                         return unary_outcome(stub.Register(&ctx, q, &a), a);
                       },
                       expect(StatusCode::INVALID_ARGUMENT, StatusCode::INVALID_ARGUMENT)};
  t[s + "AlignAerial"] = {[](auto& stub, auto& ctx, const OwnerData&) {
                            pb::AlignAerialRequest q;
                            pb::AlignAerialResponse a;
                            return unary_outcome(stub.AlignAerial(&ctx, q, &a), a);
                          },
                          expect(StatusCode::INVALID_ARGUMENT, StatusCode::INVALID_ARGUMENT)};
  // keep_layer writes the map's aerial layer: a read-only key is refused
  // that before the map is looked up.
  t[s + "AlignAerialToMap"] = {[](auto& stub, auto& ctx, const OwnerData&) {
                                 pb::AlignAerialToMapResponse a;
                                 auto stream = stub.AlignAerialToMap(&ctx, &a);
                                 pb::AlignAerialToMapRequest q;
                                 q.set_map(kOwnerMap);
                                 q.set_keep_layer(true);
                                 q.set_last(true);
                                 stream->Write(q);
                                 stream->WritesDone();
                                 const grpc::Status status = stream->Finish();
                                 return unary_outcome(status, a);
                               },
                               expect(StatusCode::NOT_FOUND, StatusCode::PERMISSION_DENIED)};
  t[s + "QueryPlace"] = {[](auto& stub, auto& ctx, const OwnerData& owner) {
                           pb::QueryPlaceRequest q;
                           q.set_map(kOwnerMap);
                           *q.mutable_cloud() = owner.scan;
                           pb::QueryPlaceResponse a;
                           return unary_outcome(stub.QueryPlace(&ctx, q, &a), a);
                         },
                         expect(StatusCode::NOT_FOUND, StatusCode::OK)};
  t[s + "ExportMap"] = {[](auto& stub, auto& ctx, const OwnerData&) {
                          pb::ExportMapRequest q;
                          q.set_map(kOwnerMap);
                          q.set_format("ply");
                          auto reader = stub.ExportMap(&ctx, q);
                          pb::ExportChunk a;
                          return drain_stream(reader, a);
                        },
                        expect(StatusCode::NOT_FOUND, StatusCode::OK)};
  t[s + "ListTiles"] = {[](auto& stub, auto& ctx, const OwnerData&) {
                          pb::ListTilesRequest q;
                          q.set_map(kOwnerMap);
                          pb::ListTilesResponse a;
                          return unary_outcome(stub.ListTiles(&ctx, q, &a), a);
                        },
                        expect(StatusCode::NOT_FOUND, StatusCode::OK)};
  t[s + "GetTile"] = {[](auto& stub, auto& ctx, const OwnerData& owner) {
                        pb::GetTileRequest q;
                        q.set_map(kOwnerMap);
                        *q.mutable_key() = owner.tile_key;
                        pb::Tile a;
                        return unary_outcome(stub.GetTile(&ctx, q, &a), a);
                      },
                      expect(StatusCode::NOT_FOUND, StatusCode::OK)};
  // A watch runs until cancelled: the owner's reader sees it run to the
  // call's deadline; everyone else is refused at once.
  t[s + "WatchMap"] = {[](auto& stub, auto& ctx, const OwnerData&) {
                         pb::WatchMapRequest q;
                         q.set_map(kOwnerMap);
                         q.set_keyframes(true);
                         auto reader = stub.WatchMap(&ctx, q);
                         pb::MapEvent a;
                         return drain_stream(reader, a);
                       },
                       expect(StatusCode::NOT_FOUND, StatusCode::DEADLINE_EXCEEDED), 1.5};
  return t;
}

// Every RPC of every service in the package's proto file.
std::vector<std::string> proto_rpcs() {
  const google::protobuf::FileDescriptor* file =
      google::protobuf::DescriptorPool::generated_pool()
          ->FindServiceByName(pb::MapService::service_full_name())
          ->file();
  std::vector<std::string> names;
  for (int s = 0; s < file->service_count(); ++s) {
    const google::protobuf::ServiceDescriptor* service = file->service(s);
    for (int m = 0; m < service->method_count(); ++m) {
      names.push_back(service->method(m)->full_name());
    }
  }
  return names;
}

struct HttpCase {
  std::string path;  // a concrete path the route's pattern matches
  std::map<Caller, int> expected;
};

std::map<Caller, int> expect_http(int other, int read_only, int anonymous) {
  return {{Caller::kOtherTenant, other},
          {Caller::kReadOnly, read_only},
          {Caller::kNoKey, anonymous},
          {Caller::kRevoked, anonymous}};
}

// One row per route, keyed by method and pattern as the server installs it.
// Another tenant's map is 404 like a missing one; the health route needs no
// key and says nothing about maps; the write methods are refused (405) to
// everyone before any key is read.
std::map<std::string, HttpCase> http_table(const std::string& tile_name) {
  const std::string map = std::string("/api/v1/maps/") + kOwnerMap;
  const std::string m = R"(/api/v1/maps/([^/]+))";
  std::map<std::string, HttpCase> t;
  t["GET /api/v1/maps"] = {"/api/v1/maps", expect_http(200, 200, 401)};
  t["GET " + m] = {map, expect_http(404, 200, 401)};
  t["GET " + m + "/trajectories"] = {map + "/trajectories", expect_http(404, 200, 401)};
  t["GET " + m + "/tiles"] = {map + "/tiles", expect_http(404, 200, 401)};
  t["GET " + m + R"(/tiles/(L\d+_-?\d+_-?\d+_-?\d+)\.drc)"] = {map + "/tiles/" + tile_name + ".drc",
                                                               expect_http(404, 200, 401)};
  t["GET " + m + R"(/tileset\.json)"] = {map + "/tileset.json", expect_http(404, 200, 401)};
  t["GET " + m + R"(/3dtiles/(tileset\.json|tiles/L\d+_-?\d+_-?\d+_-?\d+\.pnts))"] = {
      map + "/3dtiles/tileset.json", expect_http(404, 200, 401)};
  t["GET " + m + "/export"] = {map + "/export?format=ply", expect_http(404, 200, 401)};
  t["GET " + m + "/export-link"] = {map + "/export-link?format=ply", expect_http(404, 200, 401)};
  t["GET /api/v1/health"] = {"/api/v1/health", expect_http(200, 200, 200)};
  for (const char* method : {"POST", "PUT", "PATCH", "DELETE"}) {
    t[std::string(method) + " " + R"(/api/.*)"] = {map, expect_http(405, 405, 405)};
  }
  t["OPTIONS /api/.*"] = {map, expect_http(204, 204, 204)};
  return t;
}

// The servers and the owner's map, made once for the suite: no row changes
// the owner's data (the RPC test checks that at its end).
class IsolationWorld {
 public:
  IsolationWorld() : drive_(10) {
    const std::string store_uri = "sqlite:" + dir_.file("store.db");
    make_keys(store_uri);
    ServerOptions options;
    options.grpc_address = "127.0.0.1:0";
    options.store_uri = store_uri;
    options.retile_idle_seconds = 0.1;
    options.drain_seconds = 1.0;
    server_ = std::make_unique<WaymarkServer>(options);
    server_->start();
    http::HttpOptions http_options;
    http_options.address = "127.0.0.1:0";
    http_options.cors_origin = "https://viewer.example";
    http_ = std::make_unique<http::HttpServer>(server_->context(), http_options);
    http_->start();
    channel_ = grpc::CreateChannel("127.0.0.1:" + std::to_string(server_->port()),
                                   grpc::InsecureChannelCredentials());
    stub_ = pb::MapService::NewStub(channel_);
    fill_owner_map();
  }

  ~IsolationWorld() {
    http_->stop();
    server_->shutdown();
  }

  void make_keys(const std::string& store_uri) {
    auto store = map::open_map_store(store_uri);
    const map::TenantInfo owner = store->create_tenant(kOwnerTenant);
    const map::TenantInfo other = store->create_tenant("zeta");
    const auto add = [&](map::TenantId tenant, map::KeyRole role) {
      const auth::NewKey made = auth::make_api_key(tenant, role);
      store->add_api_key(made.record);
      owner_key_ids_.push_back(made.record.id);
      return made.key;
    };
    owner_ingest_ = add(owner.id, map::KeyRole::kIngest);
    keys_[Caller::kReadOnly] = add(owner.id, map::KeyRole::kRead);
    keys_[Caller::kOtherTenant] = add(other.id, map::KeyRole::kIngest);
    keys_[Caller::kRevoked] = add(owner.id, map::KeyRole::kAdmin);
    if (!store->revoke_api_key(owner_key_ids_.back())) throw std::runtime_error("revoke failed");
    // Ids of keys a stranger holds (its own, the revoked one it presents)
    // are no owner data.
    owner_key_ids_.resize(2);
    keys_[Caller::kNoKey] = "";
    const auth::NewKey other_admin = auth::make_api_key(other.id, map::KeyRole::kAdmin);
    store->add_api_key(other_admin.record);
    owner_.other_admin_key = other_admin.key;
  }

  // The owner streams a short drive into its map, so that every RPC has
  // sessions, keyframes, tiles and poses to leak.
  void fill_owner_map() {
    client::ClientOptions options;
    options.address = "127.0.0.1:" + std::to_string(server_->port());
    options.key = owner_ingest_;
    client::Client owner(options);
    owner.open_map(kOwnerMap);
    auto session = owner.open_session(kOwnerMap, kOwnerSession);
    for (std::size_t i = 0; i < drive_.sequence().size(); ++i) {
      session->add_scan(drive_.sequence().read(i).cloud);
    }
    session->close();
    const pb::ListTilesResponse tiles = owner.list_tiles(kOwnerMap);
    if (tiles.tiles().empty()) throw std::runtime_error("the owner's drive made no tiles");
    owner_.tile_key = tiles.tiles(0).key();
    const pb::TileKey& k = owner_.tile_key;
    owner_.tile_name = "L" + std::to_string(k.level()) + "_" + std::to_string(k.x()) + "_" +
                       std::to_string(k.y()) + "_" + std::to_string(k.z());
    owner_.scan = client::scan_message(drive_.sequence().read(5).cloud, {}).cloud();
    before_ = owner_state(owner);
  }

  // What the owner sees of its map; no stranger's call may change it.
  static std::string owner_state(client::Client& owner) {
    const auto found = owner.find_map(kOwnerMap);
    if (!found) return "(gone)";
    return std::to_string(found->sessions()) + " sessions, " + std::to_string(found->keyframes()) +
           " keyframes, " + std::to_string(owner.list_tiles(kOwnerMap).tiles_size()) +
           " tiles, version " + std::to_string(found->version());
  }

  // The strings of the owner a stranger's reply or message must not hold.
  std::vector<std::string> owner_secrets(bool with_map_name) const {
    std::vector<std::string> out = {kOwnerTenant, kOwnerSession};
    if (with_map_name) out.push_back(kOwnerMap);
    for (const std::string& id : owner_key_ids_) out.push_back(id);
    return out;
  }

  Outcome call(const RpcCase& row, Caller who) {
    grpc::ClientContext context;
    if (!keys_[who].empty()) context.AddMetadata("authorization", "Bearer " + keys_[who]);
    context.set_deadline(std::chrono::system_clock::now() +
                         std::chrono::milliseconds(static_cast<long>(row.deadline_s * 1000)));
    return row.call(*stub_, context, owner_);
  }

  httplib::Result http_call(const std::string& method, const std::string& path, Caller who) {
    httplib::Client c("127.0.0.1", http_port());
    c.set_read_timeout(30, 0);
    httplib::Headers headers;
    if (!keys_[who].empty()) headers.emplace("Authorization", "Bearer " + keys_[who]);
    if (method == "GET") return c.Get(path, headers);
    if (method == "POST") return c.Post(path, headers, "{}", "application/json");
    if (method == "PUT") return c.Put(path, headers, "{}", "application/json");
    if (method == "PATCH") return c.Patch(path, headers, "{}", "application/json");
    if (method == "DELETE") return c.Delete(path, headers);
    if (method == "OPTIONS") {
      headers.emplace("Origin", "https://viewer.example");
      return c.Options(path, headers);
    }
    ADD_FAILURE() << "no way to send " << method;
    return c.Get(path, headers);
  }

  int http_port() const { return http_->port(); }

  test::SimulatedDrive drive_;
  test::TempDir dir_;
  std::unique_ptr<WaymarkServer> server_;
  std::unique_ptr<http::HttpServer> http_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<pb::MapService::Stub> stub_;
  std::string owner_ingest_;
  std::map<Caller, std::string> keys_;
  std::vector<std::string> owner_key_ids_;
  OwnerData owner_;
  std::string before_;
};

class TenantIsolation : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { world_ = new IsolationWorld(); }
  static void TearDownTestSuite() {
    delete world_;
    world_ = nullptr;
  }
  static inline IsolationWorld* world_ = nullptr;
};

TEST_F(TenantIsolation, EveryRpcOfTheProtoHasARow) {
  const std::map<std::string, RpcCase> table = rpc_table();
  std::set<std::string> rpcs;
  for (const std::string& name : proto_rpcs()) {
    rpcs.insert(name);
    EXPECT_TRUE(table.count(name)) << name << " has no row in rpc_table(): add its four cases";
  }
  for (const auto& [name, row] : table) {
    EXPECT_TRUE(rpcs.count(name)) << name << " is in rpc_table() but not in the proto";
  }
  EXPECT_GE(rpcs.size(), 17u);
}

TEST_F(TenantIsolation, EveryRpcGivesEachCallerItsStatusAndStrangersNoOwnerData) {
  IsolationWorld& w = *world_;
  const std::map<std::string, RpcCase> table = rpc_table();
  for (const std::string& name : proto_rpcs()) {
    const auto row = table.find(name);
    if (row == table.end()) continue;  // EveryRpcOfTheProtoHasARow fails
    for (const Caller who : kCallers) {
      SCOPED_TRACE(name + " with " + caller_name(who));
      const Outcome got = w.call(row->second, who);
      EXPECT_EQ(got.status.error_code(), row->second.expected.at(who))
          << got.status.error_message();
      if (who == Caller::kReadOnly) continue;  // the owner's own key may read its data
      // The request names the map, so a refusal may echo it; a reply must not.
      for (const std::string& secret : w.owner_secrets(false)) {
        EXPECT_EQ(got.status.error_message().find(secret), std::string::npos)
            << "the message names the owner's '" << secret << "': " << got.status.error_message();
      }
      for (const std::string& secret : w.owner_secrets(!row->second.names_own_map)) {
        EXPECT_EQ(got.replies.find(secret), std::string::npos)
            << "a reply carries the owner's '" << secret << "'";
      }
      if (got.status.error_code() != StatusCode::OK) {
        EXPECT_TRUE(got.replies.empty()) << "a refused call sent " << got.replies.size() << " B";
      }
    }
  }
  client::ClientOptions options;
  options.address = "127.0.0.1:" + std::to_string(w.server_->port());
  options.key = w.owner_ingest_;
  client::Client owner(options);
  EXPECT_EQ(IsolationWorld::owner_state(owner), w.before_)
      << "a stranger's call changed the owner's map";
}

TEST_F(TenantIsolation, EveryApiRouteHasARow) {
  IsolationWorld& w = *world_;
  const auto table = http_table(w.owner_.tile_name);
  std::set<std::string> routes;
  for (const http::RouteSpec& r : http::api_routes(true)) {
    const std::string name = r.method + " " + r.pattern;
    routes.insert(name);
    const auto row = table.find(name);
    ASSERT_NE(row, table.end()) << name << " has no row in http_table(): add its four cases";
    const std::string path = row->second.path.substr(0, row->second.path.find('?'));
    EXPECT_TRUE(std::regex_match(path, std::regex(r.pattern)))
        << "the row's path " << path << " is not served by " << name;
  }
  for (const auto& [name, row] : table) {
    EXPECT_TRUE(routes.count(name)) << name << " is in http_table() but not served";
  }
}

TEST_F(TenantIsolation, EveryApiRouteGivesEachCallerItsStatusAndStrangersNoOwnerData) {
  IsolationWorld& w = *world_;
  const auto table = http_table(w.owner_.tile_name);
  for (const http::RouteSpec& r : http::api_routes(true)) {
    const auto row = table.find(r.method + " " + r.pattern);
    if (row == table.end()) continue;  // EveryApiRouteHasARow fails
    for (const Caller who : kCallers) {
      SCOPED_TRACE(r.method + " " + row->second.path + " with " + caller_name(who));
      const httplib::Result got = w.http_call(r.method, row->second.path, who);
      ASSERT_TRUE(got) << httplib::to_string(got.error());
      EXPECT_EQ(got->status, row->second.expected.at(who)) << got->body.substr(0, 300);
      if (who == Caller::kReadOnly) continue;
      const bool ok = got->status / 100 == 2;
      for (const std::string& secret : w.owner_secrets(ok)) {
        EXPECT_EQ(got->body.find(secret), std::string::npos)
            << "the body carries the owner's '" << secret << "': " << got->body.substr(0, 300);
        for (const auto& [header, value] : got->headers) {
          EXPECT_EQ(value.find(secret), std::string::npos) << header << ": " << value;
        }
      }
    }
  }
}

// ---- map names are unique per tenant ----------------------------------

// A server whose store holds tenants acme (read, ingest and admin keys),
// zeta and kappa (ingest keys), and no maps.
class NamesWorld {
 public:
  NamesWorld() {
    const std::string store_uri = "sqlite:" + dir_.file("names.db");
    keys_ = test::make_keys(store_uri);
    {
      auto store = map::open_map_store(store_uri);
      const auth::NewKey kappa =
          auth::make_api_key(store->create_tenant("kappa").id, map::KeyRole::kIngest);
      store->add_api_key(kappa.record);
      kappa_ingest_ = kappa.key;
    }
    ServerOptions options;
    options.grpc_address = "127.0.0.1:0";
    options.store_uri = store_uri;
    options.drain_seconds = 1.0;
    server_ = std::make_unique<WaymarkServer>(options);
    server_->start();
    http::HttpOptions http_options;
    http_options.address = "127.0.0.1:0";
    http_ = std::make_unique<http::HttpServer>(server_->context(), http_options);
    http_->start();
    stub_ = pb::MapService::NewStub(grpc::CreateChannel(
        "127.0.0.1:" + std::to_string(server_->port()), grpc::InsecureChannelCredentials()));
  }
  ~NamesWorld() {
    http_->stop();
    server_->shutdown();
  }

  std::unique_ptr<grpc::ClientContext> as(const std::string& key) {
    auto context = std::make_unique<grpc::ClientContext>();
    context->AddMetadata("authorization", "Bearer " + key);
    context->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
    return context;
  }
  grpc::Status create(const std::string& key, const std::string& name, double edge,
                      pb::MapInfo* out) {
    pb::CreateMapRequest q;
    q.set_name(name);
    q.set_tile_edge_m(edge);
    return stub_->CreateMap(as(key).get(), q, out);
  }
  grpc::Status get(const std::string& key, const std::string& name, pb::MapInfo* out) {
    pb::GetMapRequest q;
    q.set_name(name);
    return stub_->GetMap(as(key).get(), q, out);
  }
  std::vector<pb::MapInfo> list(const std::string& key) {
    pb::ListMapsResponse a;
    const grpc::Status status = stub_->ListMaps(as(key).get(), pb::ListMapsRequest(), &a);
    EXPECT_TRUE(status.ok()) << status.error_message();
    return {a.maps().begin(), a.maps().end()};
  }
  httplib::Result http_get(const std::string& key, const std::string& path) {
    httplib::Client c("127.0.0.1", http_->port());
    c.set_read_timeout(30, 0);
    return c.Get(path, {{"Authorization", "Bearer " + key}});
  }

  test::TempDir dir_;
  test::Keys keys_;
  std::string kappa_ingest_;
  std::unique_ptr<WaymarkServer> server_;
  std::unique_ptr<http::HttpServer> http_;
  std::unique_ptr<pb::MapService::Stub> stub_;
};

TEST(TenantMapNames, TwoTenantsEachCreateAMapOfOneNameAndEachSeesOnlyItsOwn) {
  NamesWorld w;
  pb::MapInfo acme_site;
  pb::MapInfo zeta_site;
  ASSERT_TRUE(w.create(w.keys_.acme_ingest, "site", 16.0, &acme_site).ok());
  // Another tenant's taken name is no obstacle, and says nothing.
  const grpc::Status made = w.create(w.keys_.zeta_ingest, "site", 64.0, &zeta_site);
  ASSERT_TRUE(made.ok()) << made.error_message();
  EXPECT_EQ(acme_site.tenant(), "acme");
  EXPECT_EQ(zeta_site.tenant(), "zeta");

  // ALREADY_EXISTS within one tenant only.
  pb::MapInfo again;
  const grpc::Status acme_again = w.create(w.keys_.acme_ingest, "site", 16.0, &again);
  EXPECT_EQ(acme_again.error_code(), StatusCode::ALREADY_EXISTS);
  const grpc::Status zeta_again = w.create(w.keys_.zeta_ingest, "site", 64.0, &again);
  EXPECT_EQ(zeta_again.error_code(), StatusCode::ALREADY_EXISTS);
  EXPECT_EQ(zeta_again.error_message().find("acme"), std::string::npos)
      << zeta_again.error_message();

  // Each tenant's plain name is its own map, over gRPC and HTTP.
  for (const auto& [key, tenant, edge] :
       {std::tuple{w.keys_.acme_read, "acme", 16.0}, {w.keys_.zeta_ingest, "zeta", 64.0}}) {
    SCOPED_TRACE(tenant);
    pb::MapInfo seen;
    ASSERT_TRUE(w.get(key, "site", &seen).ok());
    EXPECT_EQ(seen.tenant(), tenant);
    EXPECT_EQ(seen.tile_edge_m(), edge);
    const std::vector<pb::MapInfo> listed = w.list(key);
    ASSERT_EQ(listed.size(), 1u);
    EXPECT_EQ(listed[0].name(), "site");
    EXPECT_EQ(listed[0].tenant(), tenant);
    const httplib::Result one = w.http_get(key, "/api/v1/maps/site");
    ASSERT_TRUE(one);
    EXPECT_EQ(one->status, 200);
    EXPECT_NE(one->body.find(std::string("\"tenant\":\"") + tenant + "\""), std::string::npos)
        << one->body.substr(0, 300);
    const httplib::Result all = w.http_get(key, "/api/v1/maps");
    ASSERT_TRUE(all);
    EXPECT_EQ(all->status, 200);
    EXPECT_EQ(all->body.find(tenant == std::string("acme") ? "zeta" : "acme"), std::string::npos)
        << all->body.substr(0, 300);
  }
  // A tenant-qualified name does not cross tenants for a non-admin key.
  pb::MapInfo crossed;
  EXPECT_EQ(w.get(w.keys_.zeta_ingest, "acme:site", &crossed).error_code(), StatusCode::NOT_FOUND);
  EXPECT_EQ(w.get(w.keys_.zeta_ingest, ":site", &crossed).error_code(), StatusCode::NOT_FOUND);
  EXPECT_EQ(w.http_get(w.keys_.zeta_ingest, "/api/v1/maps/acme:site")->status, 404);
  EXPECT_EQ(w.get(w.keys_.zeta_ingest, "zeta:site", &crossed).error_code(), StatusCode::OK);
  EXPECT_EQ(crossed.tenant(), "zeta");
  // A tenant that holds no "site" sees none.
  EXPECT_EQ(w.get(w.kappa_ingest_, "site", &crossed).error_code(), StatusCode::NOT_FOUND);
  EXPECT_TRUE(w.list(w.kappa_ingest_).empty());
}

TEST(TenantMapNames, AnAdminNamesAnotherTenantsMapAsTenantColonName) {
  NamesWorld w;
  pb::MapInfo made;
  ASSERT_TRUE(w.create(w.keys_.acme_ingest, "site", 16.0, &made).ok());
  ASSERT_TRUE(w.create(w.keys_.zeta_ingest, "site", 64.0, &made).ok());
  ASSERT_TRUE(w.create(w.keys_.zeta_ingest, "harbour", 32.0, &made).ok());
  ASSERT_TRUE(w.create(w.kappa_ingest_, "harbour", 128.0, &made).ok());
  ASSERT_TRUE(w.create(w.kappa_ingest_, "quarry", 32.0, &made).ok());
  const std::string& admin = w.keys_.acme_admin;  // acme's admin
  pb::MapInfo seen;
  // A plain name is the admin's own tenant's map first.
  ASSERT_TRUE(w.get(admin, "site", &seen).ok());
  EXPECT_EQ(seen.tenant(), "acme");
  ASSERT_TRUE(w.get(admin, "zeta:site", &seen).ok());
  EXPECT_EQ(seen.tenant(), "zeta");
  EXPECT_EQ(seen.tile_edge_m(), 64.0);
  // A name only one other tenant holds is found plainly; one several hold
  // must be qualified, and the answer says by whom.
  ASSERT_TRUE(w.get(admin, "quarry", &seen).ok());
  EXPECT_EQ(seen.tenant(), "kappa");
  const grpc::Status ambiguous = w.get(admin, "harbour", &seen);
  EXPECT_EQ(ambiguous.error_code(), StatusCode::FAILED_PRECONDITION);
  EXPECT_NE(ambiguous.error_message().find("kappa:harbour"), std::string::npos)
      << ambiguous.error_message();
  EXPECT_NE(ambiguous.error_message().find("zeta:harbour"), std::string::npos)
      << ambiguous.error_message();
  ASSERT_TRUE(w.get(admin, "kappa:harbour", &seen).ok());
  EXPECT_EQ(seen.tile_edge_m(), 128.0);
  EXPECT_EQ(w.get(admin, "nobody:site", &seen).error_code(), StatusCode::NOT_FOUND);
  EXPECT_EQ(w.get(admin, "zeta:quarry", &seen).error_code(), StatusCode::NOT_FOUND);
  // The admin lists every tenant's maps, each with its tenant.
  std::set<std::string> listed;
  for (const pb::MapInfo& m : w.list(admin)) listed.insert(m.tenant() + ":" + m.name());
  EXPECT_EQ(listed, (std::set<std::string>{"acme:site", "zeta:site", "zeta:harbour",
                                           "kappa:harbour", "kappa:quarry"}));
  // HTTP takes the same addresses; a signed link names the map as its key
  // reaches it, so the admin's link to zeta's map is not its own "site".
  const httplib::Result zeta_http = w.http_get(admin, "/api/v1/maps/zeta:site");
  ASSERT_TRUE(zeta_http);
  EXPECT_EQ(zeta_http->status, 200);
  EXPECT_NE(zeta_http->body.find("\"tenant\":\"zeta\""), std::string::npos);
  const httplib::Result link = w.http_get(admin, "/api/v1/maps/zeta%3Asite/export-link?format=ply");
  ASSERT_TRUE(link);
  EXPECT_EQ(link->status, 200) << link->body.substr(0, 300);
  EXPECT_NE(link->body.find("/api/v1/maps/zeta%3Asite/export?"), std::string::npos)
      << link->body.substr(0, 300);
  const httplib::Result own_link = w.http_get(admin, "/api/v1/maps/site/export-link?format=ply");
  ASSERT_TRUE(own_link);
  EXPECT_NE(own_link->body.find("/api/v1/maps/site/export?"), std::string::npos)
      << own_link->body.substr(0, 300);
}

}  // namespace
}  // namespace waymark::server
