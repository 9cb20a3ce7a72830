#pragma once
// Files named by users, read with caps. A path that is a FIFO, a device or a
// directory is refused before it is opened (opening a FIFO blocks; /dev/zero
// never ends), and a file or a declared point count above its cap is refused
// before anything is allocated for it. Errors are InputError naming the path.
#include <cstdint>
#include <string>

namespace waymark {

struct InputLimits {
  std::uint64_t max_file_bytes = std::uint64_t{4} << 30;  // 4 GiB
  std::uint64_t max_points = 100'000'000;                 // ~ 2.4 GB as a PointCloud
};

// The process-wide limits: the defaults above, overridden once from the
// environment (WAYMARK_MAX_FILE_MB, WAYMARK_MAX_POINTS) on first use. A value
// that is not a positive integer is ignored with the defaults kept, so a typo
// can never lift a cap.
const InputLimits& input_limits();

// Throws InputError unless `path` names an existing regular file no larger
// than `max_bytes`.
void check_input_file(const std::string& path,
                      std::uint64_t max_bytes = input_limits().max_file_bytes);

// check_input_file, then the whole file. Throws InputError naming the path.
std::string read_input_file(const std::string& path,
                            std::uint64_t max_bytes = input_limits().max_file_bytes);

// Throws InputError when a header promises more points than the cap.
void check_point_count(std::uint64_t count, const std::string& source,
                       std::uint64_t max_points = input_limits().max_points);

}  // namespace waymark
