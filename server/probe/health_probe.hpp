#pragma once
// `waymarkd --health-check ADDR`: asks a running waymarkd's gRPC health
// service whether it serves, for container health checks and Kubernetes
// exec probes, so images need no separate probe binary.
#include <string>

namespace waymark::server {

struct HealthProbeOptions {
  std::string address;            // host:port of the server
  std::string service;            // empty: the server as a whole
  std::string tls_ca;             // PEM; set when the server speaks TLS
  std::string tls_cert, tls_key;  // PEM; a client certificate for mutual TLS
  std::string tls_server_name;    // the name the certificate carries, when it is not the host
  double timeout_seconds = 3.0;
};

// Prints one line (SERVING, NOT_SERVING, or why the check failed) on stdout
// and returns the exit code: 0 when the server answered SERVING, 1 otherwise.
int run_health_probe(const HealthProbeOptions& options);

// The command line `waymarkd --health-check ADDR [flags]` (argv[1] is
// --health-check): parses the flags and runs the probe; 2 on a usage error.
int health_probe_main(int argc, char** argv);

}  // namespace waymark::server
