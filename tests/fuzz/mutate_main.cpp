// A deterministic mutation driver for builds without libFuzzer: feeds every
// seed file, then N mutants of the seeds (bit flips, byte changes, numbers
// written into text headers, truncations, splices, repeated blocks) to the
// target. The same --seed gives the same inputs, so a failure reproduces.
//
// Like libFuzzer's -malloc_limit_mb (scripts/fuzz.sh passes 1024), one
// allocation larger than the cap is a failure: a decoder that trusts a size
// field must not get away with it because the machine happens to have the
// memory. WAYMARK_FUZZ_MALLOC_LIMIT_MB changes the cap.
#include <algorithm>
#include <cctype>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <new>
#include <random>
#include <sstream>
#include <string>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size);

namespace {

std::size_t allocation_cap_bytes() {
  static const std::size_t cap = [] {
    const char* text = std::getenv("WAYMARK_FUZZ_MALLOC_LIMIT_MB");
    const unsigned long long mb = text != nullptr ? std::strtoull(text, nullptr, 10) : 1024;
    return static_cast<std::size_t>(mb == 0 ? 1024 : mb) << 20;
  }();
  return cap;
}

// Every operator new of the target passes here. std::fprintf, not iostream:
// the report must not allocate.
void* checked_allocation(std::size_t size, std::size_t alignment) {
  if (size > allocation_cap_bytes()) {
    std::fprintf(stderr,
                 "fuzz: a single allocation of %zu bytes exceeds the cap of %zu MB "
                 "(like libFuzzer's -malloc_limit_mb)\n",
                 size, allocation_cap_bytes() >> 20);
    std::abort();
  }
  void* p = alignment <= alignof(std::max_align_t)
                ? std::malloc(size == 0 ? 1 : size)
                : std::aligned_alloc(alignment, (size + alignment - 1) / alignment * alignment);
  if (p == nullptr) throw std::bad_alloc();
  return p;
}

std::vector<std::string> load_seeds(const std::filesystem::path& dir) {
  std::vector<std::string> seeds;
  std::vector<std::filesystem::path> files;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    if (entry.is_regular_file()) files.push_back(entry.path());
  }
  std::sort(files.begin(), files.end());
  for (const auto& f : files) {
    std::ifstream in(f, std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    seeds.push_back(ss.str());
  }
  return seeds;
}

std::string mutate(std::string s, const std::vector<std::string>& seeds, std::mt19937_64& rng) {
  const auto pick = [&](std::size_t n) { return n == 0 ? 0 : static_cast<std::size_t>(rng() % n); };
  static const char* const kNumbers[] = {"0",     "-1",  "4294967295", "99999999999",
                                         "1e308", "nan", "7"};
  const int rounds = 1 + static_cast<int>(rng() % 4);
  for (int r = 0; r < rounds; ++r) {
    switch (rng() % 7) {
      case 0:  // flip a bit
        if (!s.empty()) s[pick(s.size())] ^= static_cast<char>(1 << (rng() % 8));
        break;
      case 1:  // set a byte to an edge value
        if (!s.empty()) s[pick(s.size())] = static_cast<char>("\x00\xff\x7f\x80"[rng() % 4]);
        break;
      case 2:  // truncate
        s.resize(pick(s.size() + 1));
        break;
      case 3: {  // overwrite a run of digits with another number
        const std::size_t at = pick(s.size());
        std::size_t end = at;
        while (end < s.size() && std::isdigit(static_cast<unsigned char>(s[end]))) ++end;
        s.replace(at, end - at, kNumbers[rng() % 7]);
        break;
      }
      case 4: {  // splice with another seed
        const std::string& other = seeds[pick(seeds.size())];
        s = s.substr(0, pick(s.size() + 1)) + other.substr(pick(other.size() + 1));
        break;
      }
      case 5: {  // duplicate a block
        const std::size_t at = pick(s.size() + 1);
        const std::size_t len = std::min<std::size_t>(pick(64) + 1, s.size() - at);
        s.insert(at, s.substr(at, len));
        break;
      }
      default: {  // write a random 32-bit value at a random offset
        if (s.size() >= 4) {
          const std::uint32_t v = static_cast<std::uint32_t>(rng());
          std::memcpy(&s[pick(s.size() - 3)], &v, 4);
        }
        break;
      }
    }
  }
  return s;
}

}  // namespace

void* operator new(std::size_t size) {
  return checked_allocation(size, 0);
}
void* operator new[](std::size_t size) {
  return checked_allocation(size, 0);
}
void* operator new(std::size_t size, std::align_val_t a) {
  return checked_allocation(size, static_cast<std::size_t>(a));
}
void* operator new[](std::size_t size, std::align_val_t a) {
  return checked_allocation(size, static_cast<std::size_t>(a));
}
void* operator new(std::size_t size, const std::nothrow_t&) noexcept {
  try {
    return checked_allocation(size, 0);
  } catch (const std::bad_alloc&) {
    return nullptr;
  }
}
void* operator new[](std::size_t size, const std::nothrow_t& tag) noexcept {
  return operator new(size, tag);
}
void operator delete(void* p) noexcept {
  std::free(p);
}
void operator delete[](void* p) noexcept {
  std::free(p);
}
void operator delete(void* p, std::size_t) noexcept {
  std::free(p);
}
void operator delete[](void* p, std::size_t) noexcept {
  std::free(p);
}
void operator delete(void* p, std::align_val_t) noexcept {
  std::free(p);
}
void operator delete[](void* p, std::align_val_t) noexcept {
  std::free(p);
}
void operator delete(void* p, std::size_t, std::align_val_t) noexcept {
  std::free(p);
}
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept {
  std::free(p);
}

int main(int argc, char** argv) {
  if (argc < 2) {
    std::cerr << "usage: " << argv[0] << " SEED_DIR [ITERATIONS] [SEED]\n";
    return 2;
  }
  const std::vector<std::string> seeds = load_seeds(argv[1]);
  if (seeds.empty()) {
    std::cerr << "no seed files in " << argv[1] << "\n";
    return 2;
  }
  const long iterations = argc > 2 ? std::stol(argv[2]) : 20000;
  std::mt19937_64 rng(argc > 3 ? std::stoull(argv[3]) : 1);
  const auto run = [](const std::string& input) {
    LLVMFuzzerTestOneInput(reinterpret_cast<const std::uint8_t*>(input.data()), input.size());
  };
  for (const std::string& s : seeds) run(s);
  for (long i = 0; i < iterations; ++i) run(mutate(seeds[rng() % seeds.size()], seeds, rng));
  std::cout << "fuzz: " << seeds.size() << " seeds, " << iterations << " mutants, no failure\n";
  return 0;
}
