#include "health_probe.hpp"

#include <grpcpp/grpcpp.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>

#include "health.grpc.pb.h"

namespace waymark::server {

namespace {

using grpc::health::v1::HealthCheckRequest;
using grpc::health::v1::HealthCheckResponse;

// False when the file cannot be read; the caller names the file.
bool read_file(const std::string& path, std::string& text) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  std::ostringstream buffer;
  buffer << in.rdbuf();
  text = buffer.str();
  return true;
}

std::shared_ptr<grpc::Channel> open_channel(const HealthProbeOptions& options, std::string& error) {
  grpc::ChannelArguments arguments;
  if (options.tls_ca.empty() && options.tls_cert.empty()) {
    return grpc::CreateCustomChannel(options.address, grpc::InsecureChannelCredentials(),
                                     arguments);
  }
  grpc::SslCredentialsOptions ssl;
  const std::pair<const std::string*, std::string*> files[] = {
      {&options.tls_ca, &ssl.pem_root_certs},
      {&options.tls_cert, &ssl.pem_cert_chain},
      {&options.tls_key, &ssl.pem_private_key}};
  for (const auto& [path, pem] : files) {
    if (!path->empty() && !read_file(*path, *pem)) {
      error = "cannot read " + *path;
      return nullptr;
    }
  }
  if (!options.tls_server_name.empty()) {
    arguments.SetSslTargetNameOverride(options.tls_server_name);
  }
  return grpc::CreateCustomChannel(options.address, grpc::SslCredentials(ssl), arguments);
}

const char* status_name(HealthCheckResponse::ServingStatus status) {
  switch (status) {
    case HealthCheckResponse::SERVING:
      return "SERVING";
    case HealthCheckResponse::NOT_SERVING:
      return "NOT_SERVING";
    case HealthCheckResponse::SERVICE_UNKNOWN:
      return "SERVICE_UNKNOWN";
    default:
      return "UNKNOWN";
  }
}

}  // namespace

int run_health_probe(const HealthProbeOptions& options) {
  std::string error;
  const std::shared_ptr<grpc::Channel> channel = open_channel(options, error);
  if (!channel) {
    std::cout << "health check failed: " << error << "\n";
    return 1;
  }
  auto stub = grpc::health::v1::Health::NewStub(channel);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() +
                       std::chrono::milliseconds(static_cast<long>(options.timeout_seconds * 1e3)));
  HealthCheckRequest request;
  request.set_service(options.service);
  HealthCheckResponse reply;
  const grpc::Status status = stub->Check(&context, request, &reply);
  if (!status.ok()) {
    std::cout << "health check failed: " << options.address << ": " << status.error_message()
              << " (gRPC status " << status.error_code() << ")\n";
    return 1;
  }
  std::cout << status_name(reply.status()) << "\n";
  return reply.status() == HealthCheckResponse::SERVING ? 0 : 1;
}

int health_probe_main(int argc, char** argv) {
  constexpr const char* kProbeUsage =
      "usage: waymarkd --health-check HOST:PORT [--service NAME] [--timeout S]\n"
      "                [--tls-ca PEM [--tls-cert PEM --tls-key PEM] [--tls-server-name NAME]]\n";
  if (argc < 3) {
    std::cerr << "waymarkd: --health-check needs an address\n" << kProbeUsage;
    return 2;
  }
  HealthProbeOptions options;
  options.address = argv[2];
  const std::pair<const char*, std::string*> text_flags[] = {
      {"--service", &options.service},
      {"--tls-ca", &options.tls_ca},
      {"--tls-cert", &options.tls_cert},
      {"--tls-key", &options.tls_key},
      {"--tls-server-name", &options.tls_server_name}};
  for (int i = 3; i < argc; i += 2) {
    const std::string flag = argv[i];
    if (i + 1 >= argc) {
      std::cerr << "waymarkd: " << flag << " needs a value\n" << kProbeUsage;
      return 2;
    }
    const std::string value = argv[i + 1];
    bool known = false;
    for (const auto& [name, target] : text_flags) {
      if (flag == name) {
        *target = value;
        known = true;
      }
    }
    if (flag == "--timeout") {
      char* end = nullptr;
      options.timeout_seconds = std::strtod(value.c_str(), &end);
      if (end == value.c_str() || *end != '\0' || !(options.timeout_seconds > 0) ||
          options.timeout_seconds > 3600) {
        std::cerr << "waymarkd: --timeout must be a number of seconds in (0, 3600]\n";
        return 2;
      }
      known = true;
    }
    if (!known) {
      std::cerr << "waymarkd: unknown flag " << flag << " for --health-check\n" << kProbeUsage;
      return 2;
    }
  }
  if (options.tls_cert.empty() != options.tls_key.empty()) {
    std::cerr << "waymarkd: --tls-cert and --tls-key go together\n";
    return 2;
  }
  return run_health_probe(options);
}

}  // namespace waymark::server
