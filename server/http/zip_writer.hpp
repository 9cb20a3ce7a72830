#pragma once
// A folder as one .zip (entries stored, not deflated: the 3D Tiles it holds
// are Draco-compressed already), so a browser downloads an export of many
// files as one. Plain ZIP without ZIP64: at most 65,535 files and 4 GiB.
#include <filesystem>
#include <string>
#include <vector>

namespace waymark::server::http {

// Writes `files` (paths relative to `root`, '/'-separated, in this order) to
// `out`. Throws std::runtime_error naming the file when one cannot be read
// or written, or the archive would need ZIP64.
void write_zip(const std::filesystem::path& root, const std::vector<std::string>& files,
               const std::filesystem::path& out);

}  // namespace waymark::server::http
