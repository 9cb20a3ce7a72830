#include "postgres_server.hpp"

#include <libpq-fe.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <stdexcept>

#include "test_support.hpp"

namespace waymark::test {

namespace {

std::string read_first_line(const std::filesystem::path& file) {
  std::ifstream in(file);
  std::string line;
  std::getline(in, line);
  return line;
}

std::string script() {
  return (std::filesystem::path(WAYMARK_SOURCE_DIR) / "tests" / "tools" / "pg_temp.sh").string();
}

// A server started for this process alone; stopped when the process exits.
class PrivateServer {
 public:
  PrivateServer() : state_(dir_.file("server")) {
    const std::string command = "sh '" + script() + "' start '" + state_ + "'";
    if (std::system(command.c_str()) != 0) {
      throw std::runtime_error("cannot start a PostgreSQL server: " + command);
    }
    uri_ = read_first_line(state_);
  }
  ~PrivateServer() {
    const std::string command = "sh '" + script() + "' stop '" + state_ + "'";
    if (std::system(command.c_str()) != 0) {
      // Nothing to do in a destructor; the directory under /tmp stays.
    }
  }
  PrivateServer(const PrivateServer&) = delete;
  PrivateServer& operator=(const PrivateServer&) = delete;
  const std::string& uri() const { return uri_; }

 private:
  TempDir dir_;
  std::string state_;
  std::string uri_;
};

struct ConnectionCloser {
  void operator()(PGconn* c) const { PQfinish(c); }
};

}  // namespace

const std::string& postgres_server_uri() {
  static const std::string uri = [] {
    if (const char* file = std::getenv("WAYMARK_TEST_POSTGRES")) {
      const std::string line = read_first_line(file);
      if (line.empty()) throw std::runtime_error(std::string("no server URI in ") + file);
      return line;
    }
    static PrivateServer server;
    return server.uri();
  }();
  return uri;
}

void postgres_exec(const std::string& uri, const std::string& sql) {
  const std::unique_ptr<PGconn, ConnectionCloser> c(PQconnectdb(uri.c_str()));
  if (PQstatus(c.get()) != CONNECTION_OK) {
    throw std::runtime_error("cannot connect to " + uri + ": " + PQerrorMessage(c.get()));
  }
  PGresult* r = PQexec(c.get(), sql.c_str());
  const ExecStatusType status = PQresultStatus(r);
  const std::string message = PQresultErrorMessage(r);
  PQclear(r);
  if (status != PGRES_COMMAND_OK && status != PGRES_TUPLES_OK) {
    throw std::runtime_error(sql + ": " + message);
  }
}

std::string postgres_query(const std::string& uri, const std::string& sql) {
  const std::unique_ptr<PGconn, ConnectionCloser> c(PQconnectdb(uri.c_str()));
  if (PQstatus(c.get()) != CONNECTION_OK) {
    throw std::runtime_error("cannot connect to " + uri + ": " + PQerrorMessage(c.get()));
  }
  PGresult* r = PQexec(c.get(), sql.c_str());
  const bool ok = PQresultStatus(r) == PGRES_TUPLES_OK;
  const std::string message = PQresultErrorMessage(r);
  const std::string value =
      ok && PQntuples(r) > 0 && PQgetisnull(r, 0, 0) == 0 ? PQgetvalue(r, 0, 0) : "";
  PQclear(r);
  if (!ok) throw std::runtime_error(sql + ": " + message);
  return value;
}

std::string postgres_database(const std::string& name) {
  const std::string& server = postgres_server_uri();
  const std::size_t slash = server.find("/postgres?");
  if (slash == std::string::npos) throw std::runtime_error("unexpected server URI " + server);
  const std::string uri = server.substr(0, slash) + "/" + name + server.substr(slash + 9);
  const std::unique_ptr<PGconn, ConnectionCloser> probe(PQconnectdb(uri.c_str()));
  if (PQstatus(probe.get()) != CONNECTION_OK) {
    postgres_exec(server, "CREATE DATABASE " + name);  // names are ours: [a-z0-9_]
  }
  return uri;
}

}  // namespace waymark::test
