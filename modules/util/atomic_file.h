// Atomic output files.
//
// Every file suitcap writes goes through here: the bytes go to a temporary
// file in the destination's directory ("<name>.tmp.<pid>.<n>"), are flushed
// and fsync'ed, and the temporary is renamed over the destination. A crashed
// or failed run therefore never leaves a half-written file under the final
// name, and readers (a viewer, a distributed engine polling for results) only
// ever see complete files.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <string_view>

namespace suitcap {

// Writes `contents` to `path` atomically. Creates parent directories.
// Throws Error naming the path on failure.
void WriteFileAtomic(const std::filesystem::path& path, std::string_view contents);

// Calls writer(tmp_path) to produce the file at a temporary path (for
// libraries such as ezc3d that write by file name), then renames it to `path`.
// The temporary is removed if writer throws.
void WriteFileAtomicWith(const std::filesystem::path& path,
                         const std::function<void(const std::filesystem::path& tmp)>& writer);

// Reads a whole file; throws Error naming the path if it cannot.
std::string ReadFile(const std::filesystem::path& path);

}  // namespace suitcap
