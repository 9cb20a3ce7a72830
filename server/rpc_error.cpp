#include "rpc_error.hpp"

#include <iostream>
#include <new>

#include "common/error.hpp"
#include "convert.hpp"

namespace waymark::server {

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
    return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, e.what());
  } catch (const std::bad_alloc&) {
    return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                        "the server ran out of memory for this request; send less at once");
  } catch (const std::exception& e) {
    std::cerr << "waymarkd: " << rpc << ": internal error: " << e.what() << "\n";
    return grpc::Status(grpc::StatusCode::INTERNAL, std::string(rpc) + ": " + e.what());
  }
}

}  // namespace waymark::server
