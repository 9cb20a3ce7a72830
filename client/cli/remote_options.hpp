#pragma once
// What every command that talks to waymarkd shares: --server, --key (or
// WAYMARK_KEY), the TLS flags and --json.
#include "args.hpp"
#include "waymark_client.hpp"

namespace waymark::cli {

void add_server_options(ArgParser& parser);
// The client's options from those flags; UsageError without a key.
client::ClientOptions client_options(const ArgParser& parser);

}  // namespace waymark::cli
