// suitcap-plugin-manifest LIBRARY OUT.json: writes the manifest of a built
// plugin from its own table (run by the build after each plugin links).
#include <cstdio>

#include "plugin/plugin_registry.h"
#include "util/atomic_file.h"

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: suitcap-plugin-manifest LIBRARY OUT.json\n");
    return 2;
  }
  try {
    const suitcap::PluginManifest m = suitcap::DescribeLibrary(argv[1]);
    suitcap::WriteFileAtomic(argv[2], suitcap::ManifestToJson(m));
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "suitcap-plugin-manifest: %s\n", e.what());
    return 1;
  }
}
