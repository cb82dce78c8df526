// What the libtorch plugins (`cnn` corner detector, `cnn` quad classifier)
// share about their model files: the SHA-256 they are pinned by and the
// folder the shipped models are installed in. Header-only: each plugin gets
// its own (hidden) copy, so ShippedModelDir() finds that plugin's library.
#pragma once

#include <dlfcn.h>
#include <openssl/evp.h>
#include <torch/script.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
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

// Reads a model file, checks its pinned SHA-256 (when `sha256` is set) and
// loads it as TorchScript in eval mode with its suitcap.json signature
// (parsed into `meta`); every error starts with `where`. With `optimize`, the
// graph then goes through torch::jit::optimize_for_inference (the C++ side of
// torch.jit.optimize_for_inference): convolutions run on oneDNN kernels, 2.4-2.6x
// faster for the quad networks at 1 thread (docs/cnn.md), outputs within 2e-5.
inline torch::jit::Module LoadPinned(const std::filesystem::path& path, const std::string& sha256,
                                     const std::string& where, nlohmann::json* meta, bool optimize = false) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw Error(where + ": file not found");
  std::stringstream ss;
  ss << f.rdbuf();
  const std::string bytes = ss.str();
  if (!sha256.empty()) {
    std::string want = sha256;
    std::transform(want.begin(), want.end(), want.begin(), ::tolower);
    const std::string got = Sha256Hex(bytes);
    if (got != want) throw Error(where + ": SHA-256 " + got + " does not match the pinned " + want);
  }
  torch::jit::ExtraFilesMap extra{{"suitcap.json", ""}};
  torch::jit::Module module;
  try {
    std::istringstream in(bytes);
    module = torch::jit::load(in, torch::kCPU, extra);
  } catch (const std::exception& e) {
    std::string msg = e.what();
    throw Error(where + ": not a TorchScript model (" + msg.substr(0, msg.find('\n')) + ")");
  }
  module.eval();
  try {
    *meta = nlohmann::json::parse(extra["suitcap.json"]);
  } catch (const std::exception&) {
    throw Error(where + ": no suitcap.json signature in the model file");
  }
  if (optimize) {
    try {
      module = torch::jit::optimize_for_inference(module);
    } catch (const std::exception& e) {
      std::string msg = e.what();
      throw Error(where + ": optimize_for_inference failed (" + msg.substr(0, msg.find('\n')) +
                  "); set the plugin option 'optimize: false'");
    }
  }
  return module;
}

}  // namespace suitcap::cnn_plugin
