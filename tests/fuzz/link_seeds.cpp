// Seeds for the signed-link fuzz target: real links and near misses
// (OUT_DIR/signed_link).
#include <filesystem>
#include <fstream>
#include <string>
#include <utility>
#include <vector>

int main(int argc, char** argv) {
  if (argc != 2) return 2;
  const std::filesystem::path dir = std::filesystem::path(argv[1]) / "signed_link";
  std::filesystem::create_directories(dir);
  const std::vector<std::pair<const char*, std::string>> seeds = {
      {"link.txt",
       "/api/v1/maps/site/export\nexpires=1500&format=las&key_id=0123456789abcdef&"
       "version=1.2&sig=" +
           std::string(64, 'a')},
      {"unsigned.txt", "/api/v1/maps/site/export\nformat=ply&frame=utm"},
      {"repeated.txt", "/a\nsig=00&sig=11&key_id=x&key_id=y&expires=-1"},
      {"empty_values.txt", "/\n=&&=&sig=&expires=&key_id="},
      {"no_query.txt", "/api/v1/maps"}};
  for (const auto& [name, text] : seeds) std::ofstream(dir / name, std::ios::binary) << text;
  return 0;
}
