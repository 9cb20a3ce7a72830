#pragma once
// A real PostgreSQL server for the store tests. Under CTest a fixture starts
// one for the whole run (tests/tools/pg_temp.sh) and WAYMARK_TEST_POSTGRES
// names the file holding its URI; a test binary run by hand starts a private
// one through the same script and stops it at exit. Each test gets its own
// database in it.
#include <string>

namespace waymark::test {

// The server's URI (to its `postgres` maintenance database). Throws
// std::runtime_error with the script's complaint when no server can start.
const std::string& postgres_server_uri();

// A URI to the database `name` on that server, created when missing.
std::string postgres_database(const std::string& name);

// Runs one SQL statement on the database at `uri` (for tests that tamper
// with a store behind its back); throws std::runtime_error on failure.
void postgres_exec(const std::string& uri, const std::string& sql);

// The first column of the first row of a query, as text ("" for no row or
// NULL); throws std::runtime_error on failure.
std::string postgres_query(const std::string& uri, const std::string& sql);

}  // namespace waymark::test
