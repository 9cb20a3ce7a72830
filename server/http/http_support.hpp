#pragma once
// What every HTTP route shares: errors as precise status codes with a JSON
// body, the caller's key (bearer or signed link), ETags.
#include "http/httplib_include.hpp"

#include <functional>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

#include "auth.hpp"
#include "http/signed_link.hpp"

namespace waymark::server {
class ServiceContext;
}

namespace waymark::server::http {

// A refusal with its HTTP status; the message says what to fix.
class HttpError : public std::runtime_error {
 public:
  HttpError(int status, const std::string& message)
      : std::runtime_error(message), status_(status) {}
  int status() const { return status_; }

 private:
  int status_;
};

// Runs a route; every exception becomes a status and a JSON body
// {"error": {"status", "code", "message"}} (RpcError codes map to their
// HTTP counterparts; anything unexpected is a 500, logged with the path).
void guarded(const httplib::Request& request, httplib::Response& response,
             const std::function<void()>& route);

// Writes the JSON error body for `status`.
void error_body(httplib::Response& response, int status, const std::string& message);

void send_json(httplib::Response& response, const nlohmann::json& body);

// Sets the ETag and answers 304 when the request's If-None-Match names it.
// True when the caller is done (304 sent).
bool not_modified(const httplib::Request& request, httplib::Response& response,
                  const std::string& etag);

// The caller: an `Authorization: Bearer` key, or, when `allow_link`, a valid
// signed link for this path. Throws HttpError 401 / 403.
Principal caller(ServiceContext& context, const LinkSigner& links, const httplib::Request& request,
                 bool allow_link);

// A query parameter, or `fallback` when absent.
std::string param(const httplib::Request& request, const std::string& name,
                  const std::string& fallback = "");
// An integer query parameter in [min, max]; HttpError 400 otherwise.
long long int_param(const httplib::Request& request, const std::string& name, long long fallback,
                    long long min, long long max);

}  // namespace waymark::server::http
