#include "http/http_support.hpp"

#include <chrono>
#include <cstdlib>
#include <iostream>

#include "auth/api_key.hpp"
#include "common/error.hpp"
#include "convert.hpp"
#include "rpc_error.hpp"
#include "service_context.hpp"

namespace waymark::server::http {

namespace {

int status_of(grpc::StatusCode code) {
  switch (code) {
    case grpc::StatusCode::INVALID_ARGUMENT:
    case grpc::StatusCode::OUT_OF_RANGE:
      return 400;
    case grpc::StatusCode::UNAUTHENTICATED:
      return 401;
    case grpc::StatusCode::PERMISSION_DENIED:
      return 403;
    case grpc::StatusCode::NOT_FOUND:
      return 404;
    case grpc::StatusCode::ALREADY_EXISTS:
    case grpc::StatusCode::FAILED_PRECONDITION:
    case grpc::StatusCode::ABORTED:
      return 409;
    case grpc::StatusCode::RESOURCE_EXHAUSTED:
      return 429;
    case grpc::StatusCode::UNIMPLEMENTED:
      return 501;
    case grpc::StatusCode::UNAVAILABLE:
      return 503;
    default:
      return 500;
  }
}

const char* code_name(int status) {
  switch (status) {
    case 400:
      return "bad_request";
    case 401:
      return "unauthenticated";
    case 403:
      return "permission_denied";
    case 404:
      return "not_found";
    case 405:
      return "method_not_allowed";
    case 409:
      return "conflict";
    case 413:
      return "payload_too_large";
    case 429:
      return "resource_exhausted";
    case 501:
      return "not_implemented";
    case 503:
      return "unavailable";
    default:
      return status >= 500 ? "internal" : "error";
  }
}

// The record behind a signed link's key id, as the key itself would be
// checked: it must still exist, be unrevoked and reach the role.
Principal principal_of_key_id(ServiceContext& context, const std::string& key_id,
                              map::KeyRole needed) {
  auto store = context.stores().lease();
  const std::optional<map::ApiKeyRecord> record = store->find_api_key(key_id);
  if (!record || record->revoked) {
    throw HttpError(401, "the link's key " + key_id + " is unknown or revoked");
  }
  if (!auth::role_allows(record->role, needed)) {
    throw HttpError(403, std::string("this needs a key with role ") + auth::role_name(needed));
  }
  return Principal{record->tenant, store->get_tenant(record->tenant).name, record->role,
                   record->id};
}

}  // namespace

void error_body(httplib::Response& response, int status, const std::string& message) {
  response.status = status;
  const nlohmann::json body = {
      {"error", {{"status", status}, {"code", code_name(status)}, {"message", message}}}};
  response.set_content(body.dump(), "application/json");
}

void guarded(const httplib::Request& request, httplib::Response& response,
             const std::function<void()>& route) {
  try {
    route();
  } catch (const HttpError& e) {
    error_body(response, e.status(), e.what());
  } catch (const RpcError& e) {
    error_body(response, status_of(e.code()), e.what());
  } catch (const InvalidRequest& e) {
    error_body(response, e.limit() ? 413 : 400, e.what());
  } catch (const InputError& e) {
    error_body(response, 400, e.what());
  } catch (const std::bad_alloc&) {
    error_body(response, 503, "the server ran out of memory for this request");
  } catch (const std::exception& e) {
    std::cerr << "waymarkd: http " << request.method << " " << request.path
              << ": internal error: " << e.what() << "\n";
    error_body(response, 500, e.what());
  }
}

void send_json(httplib::Response& response, const nlohmann::json& body) {
  response.set_content(body.dump(), "application/json");
}

bool not_modified(const httplib::Request& request, httplib::Response& response,
                  const std::string& etag) {
  const std::string quoted = "\"" + etag + "\"";
  response.set_header("ETag", quoted);
  const std::string asked = request.get_header_value("If-None-Match");
  if (asked.empty()) return false;
  // A list of tags, or "*"; weak tags compare equal to strong ones here.
  if (asked == "*" || asked.find(quoted) != std::string::npos) {
    response.status = 304;
    return true;
  }
  return false;
}

Principal caller(ServiceContext& context, const LinkSigner& links, const httplib::Request& request,
                 bool allow_link) {
  const std::string authorization = request.get_header_value("Authorization");
  if (!authorization.empty())
    return context.auth().authenticate(authorization, map::KeyRole::kRead);
  if (allow_link && request.has_param(kLinkSignatureParam)) {
    const auto now = std::chrono::duration_cast<std::chrono::seconds>(
                         std::chrono::system_clock::now().time_since_epoch())
                         .count();
    std::string key_id;
    switch (links.verify(request.path, request.params, now, &key_id)) {
      case LinkSigner::Check::kValid:
        return principal_of_key_id(context, key_id, map::KeyRole::kRead);
      case LinkSigner::Check::kExpired:
        throw HttpError(401, "this download link has expired: ask for a new one");
      default:
        throw HttpError(401, "this download link's signature does not match its path and query");
    }
  }
  throw HttpError(401,
                  "no API key: send 'Authorization: Bearer <key>' (waymark admin create-key makes"
                  " one)" +
                      std::string(allow_link ? ", or use a signed link from export-link" : ""));
}

std::string param(const httplib::Request& request, const std::string& name,
                  const std::string& fallback) {
  return request.has_param(name) ? request.get_param_value(name) : fallback;
}

long long int_param(const httplib::Request& request, const std::string& name, long long fallback,
                    long long min, long long max) {
  if (!request.has_param(name)) return fallback;
  const std::string text = request.get_param_value(name);
  char* end = nullptr;
  const long long v = std::strtoll(text.c_str(), &end, 10);
  if (text.empty() || *end != '\0' || v < min || v > max) {
    throw HttpError(400, "query parameter " + name + " must be an integer in [" +
                             std::to_string(min) + ", " + std::to_string(max) + "], not '" + text +
                             "'");
  }
  return v;
}

}  // namespace waymark::server::http
