#include "rpc_error.hpp"

#include <iostream>
#include <new>
#include <string>

#include "common/error.hpp"
#include "convert.hpp"
#include "map/map_store.hpp"

namespace waymark::server {

namespace {

// SQLite's words for a write lock it waited for in vain (SQLITE_BUSY,
// SQLITE_LOCKED): the store's fault for the moment, not the request's.
bool store_busy(const std::string& what) {
  return what.find("database is locked") != std::string::npos ||
         what.find("database table is locked") != std::string::npos;
}

}  // namespace

grpc::Status guarded(const char* rpc, const std::function<void()>& body) {
  try {
    body();
    return grpc::Status::OK;
  } catch (const RpcError& e) {
    return e.status();
  } catch (const InvalidRequest& e) {
    return grpc::Status(
        e.limit() ? grpc::StatusCode::RESOURCE_EXHAUSTED : grpc::StatusCode::INVALID_ARGUMENT,
        e.what());
  } catch (const InputError& e) {
    if (store_busy(e.what())) {
      return grpc::Status(
          grpc::StatusCode::UNAVAILABLE,
          std::string(rpc) +
              ": the map store is busy (no turn to write within its timeout: " + e.what() +
              "); retry, and resume a stream or upload after its last durable"
              " sequence");
    }
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, e.what());
  } catch (const map::SessionMoved& e) {
    // The client resumed the session on another replica (this one was paused
    // or slow to see it go): this call's writes are fenced off, it ends.
    std::cerr << "waymarkd: " << rpc << ": ABORTED: session moved to another replica: " << e.what()
              << "\n";
    return grpc::Status(grpc::StatusCode::ABORTED,
                        std::string(rpc) +
                            ": session moved to another replica (a newer call resumed it there);"
                            " this call's unacknowledged scans were not stored: " +
                            e.what());
  } catch (const std::bad_alloc&) {
    return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                        "the server ran out of memory for this request; send less at once");
  } catch (const std::exception& e) {
    std::cerr << "waymarkd: " << rpc << ": internal error: " << e.what() << "\n";
    return grpc::Status(grpc::StatusCode::INTERNAL, std::string(rpc) + ": " + e.what());
  }
}

}  // namespace waymark::server
