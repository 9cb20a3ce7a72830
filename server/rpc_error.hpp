#pragma once
// How handlers fail: throw an RpcError with the status code and a message
// that says what to fix; `guarded` turns it (and every other exception) into
// the grpc::Status the call returns, so no exception leaves a handler.
#include <grpcpp/support/status.h>

#include <functional>
#include <stdexcept>
#include <string>

namespace waymark::server {

class RpcError : public std::runtime_error {
 public:
  RpcError(grpc::StatusCode code, const std::string& message)
      : std::runtime_error(message), code_(code) {}
  grpc::StatusCode code() const { return code_; }
  grpc::Status status() const { return grpc::Status(code_, what()); }

 private:
  grpc::StatusCode code_;
};

// Runs `body`; maps RpcError to its status, InvalidRequest to
// INVALID_ARGUMENT (RESOURCE_EXHAUSTED for a limit), InputError to
// INVALID_ARGUMENT, bad_alloc to RESOURCE_EXHAUSTED and anything else to
// INTERNAL (logged to stderr with the RPC's name).
grpc::Status guarded(const char* rpc, const std::function<void()>& body);

}  // namespace waymark::server
