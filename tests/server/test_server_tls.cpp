// waymarkd over TLS and mutual TLS on 127.0.0.1, with a throwaway CA made by
// the openssl command for the test; and the flags' refusals.
#include <gtest/gtest.h>

#include <cstdlib>
#include <memory>
#include <stdexcept>

#include "server.hpp"
#include "server_test_support.hpp"
#include "test_support.hpp"
#include "waymark_client.hpp"

namespace waymark::server {
namespace {

// A CA, a server certificate for 127.0.0.1 and a client certificate.
class TestPki {
 public:
  TestPki() {
    const std::string d = "'" + dir_.path().string() + "'";
    const std::string script =
        "cd " + d +
        " && openssl req -x509 -newkey rsa:2048 -nodes -keyout ca.key -out ca.pem -days 2"
        " -subj '/CN=waymark test CA'"
        " && openssl req -newkey rsa:2048 -nodes -keyout server.key -out server.csr"
        " -subj '/CN=127.0.0.1'"
        " && printf 'subjectAltName=IP:127.0.0.1,DNS:localhost\\n' > server.ext"
        " && openssl x509 -req -in server.csr -CA ca.pem -CAkey ca.key -CAcreateserial"
        " -out server.pem -days 2 -extfile server.ext"
        " && openssl req -newkey rsa:2048 -nodes -keyout client.key -out client.csr"
        " -subj '/CN=robot-7'"
        " && openssl x509 -req -in client.csr -CA ca.pem -CAkey ca.key -CAcreateserial"
        " -out client.pem -days 2";
    if (std::system((script + " >/dev/null 2>&1").c_str()) != 0) {
      throw std::runtime_error("openssl could not make the test certificates");
    }
  }
  std::string file(const std::string& name) const { return dir_.file(name); }

 private:
  test::TempDir dir_;
};

class ServerTlsTest : public ::testing::Test {
 protected:
  void start(bool mutual) {
    ServerOptions options;
    options.grpc_address = "127.0.0.1:0";
    options.store_uri = store_;
    options.tls_cert = pki_.file("server.pem");
    options.tls_key = pki_.file("server.key");
    if (mutual) options.tls_client_ca = pki_.file("ca.pem");
    server_ = std::make_unique<WaymarkServer>(options);
    server_->start();
  }
  client::Client client(bool tls, bool with_cert) {
    client::ClientOptions options;
    options.address = "127.0.0.1:" + std::to_string(server_->port());
    options.key = keys_.acme_read;
    options.timeout_s = 10.0;
    if (tls) options.tls_ca = pki_.file("ca.pem");
    if (with_cert) {
      options.tls_cert = pki_.file("client.pem");
      options.tls_key = pki_.file("client.key");
    }
    return client::Client(options);
  }
  static grpc::StatusCode list(client::Client c) {
    try {
      c.list_maps();
    } catch (const client::ClientError& e) {
      return e.code();
    }
    return grpc::StatusCode::OK;
  }

  TestPki pki_;
  test::TempDir dir_;
  std::string store_ = "sqlite:" + dir_.file("store.db");
  test::Keys keys_ = test::make_keys(store_);
  std::unique_ptr<WaymarkServer> server_;
};

TEST_F(ServerTlsTest, ServerSpeaksOnlyTlsWhenGivenACertificate) {
  start(false);
  EXPECT_EQ(list(client(true, false)), grpc::StatusCode::OK);
  EXPECT_NE(list(client(false, false)), grpc::StatusCode::OK);  // plaintext is refused
}

TEST_F(ServerTlsTest, ServerWithAClientCaDemandsAClientCertificate) {
  start(true);
  EXPECT_EQ(list(client(true, true)), grpc::StatusCode::OK);
  EXPECT_NE(list(client(true, false)), grpc::StatusCode::OK);
}

TEST_F(ServerTlsTest, ServerRefusesIncompleteTlsFlags) {
  ServerOptions options;
  options.grpc_address = "127.0.0.1:0";
  options.store_uri = store_;
  options.tls_cert = pki_.file("server.pem");
  WaymarkServer no_key(options);
  EXPECT_THROW(no_key.start(), std::runtime_error);
  options.tls_cert.clear();
  options.tls_client_ca = pki_.file("ca.pem");
  WaymarkServer no_cert(options);
  EXPECT_THROW(no_cert.start(), std::runtime_error);
  options.tls_client_ca.clear();
  options.tls_cert = pki_.file("missing.pem");
  options.tls_key = pki_.file("server.key");
  WaymarkServer missing(options);
  EXPECT_THROW(missing.start(), std::runtime_error);
}

}  // namespace
}  // namespace waymark::server
