// What the libtorch plugins (`cnn` corner detector, `cnn` quad classifier)
// share about their model files: the SHA-256 they are pinned by and the
// folder the shipped models are installed in. Header-only: each plugin gets
// its own (hidden) copy, so ShippedModelDir() finds that plugin's library.
#pragma once

#include <dlfcn.h>
#include <openssl/evp.h>

#include <filesystem>
#include <string>

#include "util/error.h"

namespace suitcap::cnn_plugin {

// Lower-case hex SHA-256 of `bytes`.
inline std::string Sha256Hex(const std::string& bytes) {
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int n = 0;
  if (EVP_Digest(bytes.data(), bytes.size(), md, &n, EVP_sha256(), nullptr) != 1) {
    throw Error("SHA-256 failed");
  }
  static const char* hex = "0123456789abcdef";
  std::string out;
  for (unsigned int i = 0; i < n; ++i) {
    out += hex[md[i] >> 4];
    out += hex[md[i] & 15];
  }
  return out;
}

// The shipped models' folder: <this plugin library's directory>/../models
// (lib/suitcap/models next to lib/suitcap/plugins); empty if unknown.
inline std::filesystem::path ShippedModelDir() {
  Dl_info info;
  if (dladdr(reinterpret_cast<void*>(&ShippedModelDir), &info) == 0 || info.dli_fname == nullptr) return {};
  return std::filesystem::path(info.dli_fname).parent_path().parent_path() / "models";
}

}  // namespace suitcap::cnn_plugin
