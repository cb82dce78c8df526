// Finding, listing and loading stage plugins.
//
// Each plugin is a shared library plus a manifest next to it,
// "<library stem>.suitcap-plugin.json", generated at build time from the
// library's own table (suitcap-plugin-manifest). Listing plugins reads only
// manifests: nothing is loaded or run. Creating a stage dlopen()s the library
// (RTLD_NOW | RTLD_LOCAL | RTLD_NODELETE), calls its versioned C entry point
// and checks that the table agrees with the manifest (name, stage, version,
// ABI) before anything else is called.
//
// Search path, first match of (stage, name) wins (docs/plugins.md):
//   1. directories given explicitly (suitcap-run --plugin-path, config
//      `plugin_path`), in order;
//   2. $SUITCAP_PLUGIN_PATH, colon-separated;
//   3. <directory of the running binary or module>/../lib/suitcap/plugins.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "stages/stages.h"
#include "util/options.h"

namespace suitcap {

struct PluginManifest {
  std::string name;
  Stage stage = Stage::kCornerDetector;
  std::string version;
  std::string description;
  uint32_t abi_version = 0;
  std::filesystem::path library;  // absolute path of the shared library
  std::vector<OptionDesc> options;
  std::filesystem::path manifest_path;  // where it was read from (empty if built)
};

// The manifest file's JSON text for `m` (library stored as a file name).
std::string ManifestToJson(const PluginManifest& m);
// Reads a manifest; throws Error naming the file and field.
PluginManifest ReadManifest(const std::filesystem::path& path);
// dlopen()s `library` and describes it from its own table (used at build time
// to generate manifests). Throws Error naming the library.
PluginManifest DescribeLibrary(const std::filesystem::path& library);

// The default search path: $SUITCAP_PLUGIN_PATH then the directory installed
// next to the running binary/module (see above), after `explicit_dirs`.
std::vector<std::filesystem::path> PluginSearchPath(const std::vector<std::filesystem::path>& explicit_dirs);

class PluginRegistry {
 public:
  // Scans `search_path` for manifests. Missing directories are skipped; a
  // malformed manifest throws (naming the file).
  explicit PluginRegistry(std::vector<std::filesystem::path> search_path);

  const std::vector<std::filesystem::path>& search_path() const { return search_path_; }
  const std::vector<PluginManifest>& manifests() const { return manifests_; }
  // The manifest for (stage, name); throws Error listing what is available.
  const PluginManifest& Get(Stage stage, const std::string& name) const;
  std::vector<std::string> Names(Stage stage) const;

  // Load (if needed) and create an instance with validated options. Throws
  // Error "plugin 'x' (stage): ..." for load failures, ABI mismatch, unknown
  // options, bad values.
  std::unique_ptr<CornerDetector> CreateCornerDetector(const std::string& name,
                                                       const OptionValues& options) const;
  std::unique_ptr<QuadClassifier> CreateQuadClassifier(const std::string& name,
                                                       const OptionValues& options) const;
  std::unique_ptr<Triangulator> CreateTriangulator(const std::string& name,
                                                   const OptionValues& options) const;
  std::unique_ptr<Inpainter> CreateInpainter(const std::string& name, const OptionValues& options) const;

  // Creates and destroys an instance: the full validation of a config block.
  void Check(Stage stage, const std::string& name, const OptionValues& options) const;

  struct Library;  // an opened plugin library (implementation detail)

 private:
  std::shared_ptr<Library> Open(const PluginManifest& manifest) const;

  std::vector<std::filesystem::path> search_path_;
  std::vector<PluginManifest> manifests_;
  mutable std::mutex mutex_;
  mutable std::map<std::string, std::shared_ptr<Library>> open_;
};

}  // namespace suitcap
