#include "plugin/plugin_registry.h"

#include <dlfcn.h>

#include <algorithm>
#include <cstdlib>
#include <nlohmann/json.hpp>

#include "stages/abi_convert.h"
#include "stages/plugin_abi.h"
#include "util/atomic_file.h"
#include "util/error.h"

namespace suitcap {

namespace {

using nlohmann::json;

constexpr const char* kManifestSuffix = ".suitcap-plugin.json";

int32_t StageToC(Stage s) {
  switch (s) {
    case Stage::kCornerDetector:
      return SUITCAP_STAGE_CORNER_DETECTOR;
    case Stage::kQuadClassifier:
      return SUITCAP_STAGE_QUAD_CLASSIFIER;
    case Stage::kTriangulator:
      return SUITCAP_STAGE_TRIANGULATOR;
    case Stage::kInpainter:
      return SUITCAP_STAGE_INPAINTER;
  }
  return 0;
}

bool StageFromC(int32_t c, Stage* s) {
  for (Stage x : {Stage::kCornerDetector, Stage::kQuadClassifier, Stage::kTriangulator, Stage::kInpainter}) {
    if (StageToC(x) == c) {
      *s = x;
      return true;
    }
  }
  return false;
}

std::string Describe(const PluginManifest& m) {
  return "plugin '" + m.name + "' (" + StageName(m.stage) + ")";
}

// The directory holding the code of this function (the binary or the Python
// extension that linked the loader).
std::filesystem::path SelfDirectory() {
  Dl_info info{};
  if (dladdr(reinterpret_cast<void*>(&SelfDirectory), &info) && info.dli_fname) {
    std::error_code ec;
    auto p = std::filesystem::canonical(info.dli_fname, ec);
    if (!ec) return p.parent_path();
  }
  return {};
}

const suitcap_plugin_v1* InitTable(void* handle, const std::filesystem::path& lib) {
  dlerror();
  void* sym = dlsym(handle, SUITCAP_PLUGIN_INIT_SYMBOL_V1);
  if (sym == nullptr) {
    throw Error(lib.string() + ": not a suitcap plugin (no " SUITCAP_PLUGIN_INIT_SYMBOL_V1 " entry point)");
  }
  auto init = reinterpret_cast<suitcap_plugin_init_v1_fn>(sym);
  const suitcap_plugin_v1* table = init(SUITCAP_PLUGIN_ABI_VERSION);
  if (table == nullptr) {
    throw Error(lib.string() + ": plugin refused host ABI version " +
                std::to_string(SUITCAP_PLUGIN_ABI_VERSION) + " (rebuild it against this suitcap)");
  }
  if (table->abi_version != SUITCAP_PLUGIN_ABI_VERSION) {
    throw Error(lib.string() + ": ABI mismatch: plugin built for ABI " + std::to_string(table->abi_version) +
                ", host is ABI " + std::to_string(SUITCAP_PLUGIN_ABI_VERSION));
  }
  if (table->struct_size < sizeof(suitcap_plugin_v1)) {
    throw Error(lib.string() + ": plugin table too small (" + std::to_string(table->struct_size) +
                " bytes, expected " + std::to_string(sizeof(suitcap_plugin_v1)) + ")");
  }
  if (table->name == nullptr || table->version == nullptr || table->create == nullptr ||
      table->destroy == nullptr || table->stage_api == nullptr) {
    throw Error(lib.string() + ": plugin table is incomplete (null name/version/functions)");
  }
  return table;
}

void* OpenHandle(const std::filesystem::path& lib) {
  if (!std::filesystem::exists(lib)) throw Error(lib.string() + ": plugin library not found");
  // RTLD_NODELETE: some libraries (libtesseract, later libtorch) do not
  // survive being unloaded and reloaded; plugins stay mapped until exit.
  void* handle = dlopen(lib.c_str(), RTLD_NOW | RTLD_LOCAL | RTLD_NODELETE);
  if (handle == nullptr) {
    const char* e = dlerror();
    throw Error(lib.string() + ": cannot load plugin: " + (e ? e : "unknown dlopen error"));
  }
  return handle;
}

PluginManifest FromTable(const suitcap_plugin_v1& t, const std::filesystem::path& lib) {
  PluginManifest m;
  m.name = t.name;
  if (!StageFromC(t.stage, &m.stage)) {
    throw Error(lib.string() + ": unknown stage " + std::to_string(t.stage));
  }
  m.version = t.version;
  m.description = t.description ? t.description : "";
  m.abi_version = t.abi_version;
  m.library = lib;
  for (int32_t i = 0; i < t.num_options; ++i) m.options.push_back(OptionFromC(t.options[i]));
  return m;
}

OptionType OptionTypeFromName(const std::string& s, const std::string& src, const std::string& field) {
  for (OptionType t : {OptionType::kBool, OptionType::kInt, OptionType::kDouble, OptionType::kString}) {
    if (s == OptionTypeName(t)) return t;
  }
  ThrowInputError(src, field, "unknown option type '" + s + "'");
}

}  // namespace

struct PluginRegistry::Library {
  void* handle = nullptr;
  const suitcap_plugin_v1* table = nullptr;
  PluginManifest manifest;
};

std::string ManifestToJson(const PluginManifest& m) {
  json j;
  j["format"] = "suitcap.plugin-manifest";
  j["version"] = 1;
  j["abi"] = m.abi_version;
  j["name"] = m.name;
  j["stage"] = StageName(m.stage);
  j["plugin_version"] = m.version;
  j["description"] = m.description;
  j["library"] = m.library.filename().string();
  j["options"] = json::array();
  for (const OptionDesc& o : m.options) {
    j["options"].push_back(
        {{"name", o.name}, {"type", OptionTypeName(o.type)}, {"default", o.default_value}, {"help", o.help}});
  }
  return j.dump(2) + "\n";
}

PluginManifest ReadManifest(const std::filesystem::path& path) {
  const std::string src = path.string();
  json j;
  try {
    j = json::parse(ReadFile(path));
  } catch (const json::exception& e) {
    ThrowInputError(src, "", std::string("malformed plugin manifest: ") + e.what());
  }
  auto str = [&](const char* key) -> std::string {
    if (!j.is_object() || !j.contains(key) || !j.at(key).is_string()) {
      ThrowInputError(src, key, "missing or not a string");
    }
    return j.at(key).get<std::string>();
  };
  if (str("format") != "suitcap.plugin-manifest") {
    ThrowInputError(src, "format", "expected \"suitcap.plugin-manifest\"");
  }
  PluginManifest m;
  m.name = str("name");
  if (!StageFromName(str("stage"), &m.stage)) {
    ThrowInputError(src, "stage", "unknown stage '" + str("stage") + "'");
  }
  m.version = str("plugin_version");
  m.description = j.value("description", "");
  if (!j.contains("abi") || !j.at("abi").is_number_unsigned()) {
    ThrowInputError(src, "abi", "missing or not an unsigned integer");
  }
  m.abi_version = j.at("abi").get<uint32_t>();
  m.library = path.parent_path() / str("library");
  if (j.contains("options")) {
    const json& opts = j.at("options");
    if (!opts.is_array()) ThrowInputError(src, "options", "expected an array");
    for (size_t i = 0; i < opts.size(); ++i) {
      const std::string f = "options[" + std::to_string(i) + "]";
      if (!opts[i].is_object()) ThrowInputError(src, f, "expected an object");
      OptionDesc d;
      d.name = opts[i].value("name", "");
      d.type = OptionTypeFromName(opts[i].value("type", ""), src, f + ".type");
      d.default_value = opts[i].value("default", "");
      d.help = opts[i].value("help", "");
      if (d.name.empty()) ThrowInputError(src, f + ".name", "missing");
      m.options.push_back(d);
    }
  }
  m.manifest_path = path;
  return m;
}

PluginManifest DescribeLibrary(const std::filesystem::path& library) {
  void* handle = OpenHandle(library);
  return FromTable(*InitTable(handle, library), library);
}

std::vector<std::filesystem::path> PluginSearchPath(const std::vector<std::filesystem::path>& explicit_dirs) {
  std::vector<std::filesystem::path> out = explicit_dirs;
  if (const char* env = std::getenv("SUITCAP_PLUGIN_PATH")) {
    std::string s = env;
    size_t start = 0;
    while (start <= s.size()) {
      const size_t end = s.find(':', start);
      const std::string part = s.substr(start, end == std::string::npos ? std::string::npos : end - start);
      if (!part.empty()) out.emplace_back(part);
      if (end == std::string::npos) break;
      start = end + 1;
    }
  }
  const auto self = SelfDirectory();
  if (!self.empty()) out.push_back(self.parent_path() / "lib" / "suitcap" / "plugins");
  return out;
}

PluginRegistry::PluginRegistry(std::vector<std::filesystem::path> search_path)
    : search_path_(std::move(search_path)) {
  for (const auto& dir : search_path_) {
    std::error_code ec;
    if (!std::filesystem::is_directory(dir, ec)) continue;
    std::vector<std::filesystem::path> files;
    for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
      const std::string fn = e.path().filename().string();
      if (fn.size() > std::strlen(kManifestSuffix) &&
          fn.compare(fn.size() - std::strlen(kManifestSuffix), std::string::npos, kManifestSuffix) == 0) {
        files.push_back(e.path());
      }
    }
    std::sort(files.begin(), files.end());
    for (const auto& f : files) {
      PluginManifest m = ReadManifest(f);
      const bool shadowed = std::any_of(manifests_.begin(), manifests_.end(), [&](const auto& x) {
        return x.stage == m.stage && x.name == m.name;
      });
      if (!shadowed) manifests_.push_back(std::move(m));
    }
  }
}

const PluginManifest& PluginRegistry::Get(Stage stage, const std::string& name) const {
  for (const auto& m : manifests_) {
    if (m.stage == stage && m.name == name) return m;
  }
  std::string available;
  for (const auto& n : Names(stage)) available += (available.empty() ? "" : ", ") + n;
  std::string path;
  for (const auto& p : search_path_) path += (path.empty() ? "" : ":") + p.string();
  throw Error(std::string("no ") + StageName(stage) + " plugin named '" + name + "' (available: " +
              (available.empty() ? "none" : available) + "; plugin search path: " + path + ")");
}

std::vector<std::string> PluginRegistry::Names(Stage stage) const {
  std::vector<std::string> out;
  for (const auto& m : manifests_)
    if (m.stage == stage) out.push_back(m.name);
  return out;
}

std::shared_ptr<PluginRegistry::Library> PluginRegistry::Open(const PluginManifest& m) const {
  std::lock_guard<std::mutex> lock(mutex_);
  const std::string key = m.library.string();
  if (auto it = open_.find(key); it != open_.end()) return it->second;
  if (m.abi_version != SUITCAP_PLUGIN_ABI_VERSION) {
    throw Error(Describe(m) + ": ABI mismatch: manifest " + m.manifest_path.string() + " says ABI " +
                std::to_string(m.abi_version) + ", host is ABI " +
                std::to_string(SUITCAP_PLUGIN_ABI_VERSION));
  }
  auto lib = std::make_shared<Library>();
  try {
    lib->handle = OpenHandle(m.library);
    lib->table = InitTable(lib->handle, m.library);
  } catch (const Error& e) {
    throw Error(Describe(m) + ": " + e.what());
  }
  const PluginManifest actual = FromTable(*lib->table, m.library);
  if (actual.name != m.name || actual.stage != m.stage || actual.version != m.version) {
    throw Error(Describe(m) + ": library " + m.library.string() + " is '" + actual.name + "' (" +
                StageName(actual.stage) + ") version " + actual.version + " but manifest " +
                m.manifest_path.string() + " says version " + m.version +
                ": stale manifest, rebuild the plugin");
  }
  lib->manifest = m;
  open_[key] = lib;
  return lib;
}

namespace {

using Library = PluginRegistry::Library;

// Owns one plugin instance; destroys it through the plugin's own deleter.
class Instance {
 public:
  Instance(std::shared_ptr<Library> lib, const OptionValues& options) : lib_(std::move(lib)) {
    std::vector<suitcap_kv_v1> kv;
    for (const auto& [k, v] : options) kv.push_back({k.c_str(), v.c_str()});
    suitcap_error_v1 err{};
    if (lib_->table->create(kv.data(), static_cast<int32_t>(kv.size()), &self_, &err) != SUITCAP_OK ||
        self_ == nullptr) {
      throw Error(Describe(lib_->manifest) + ": " + err.message);
    }
  }
  ~Instance() { lib_->table->destroy(self_); }
  Instance(const Instance&) = delete;
  Instance& operator=(const Instance&) = delete;

  void* self() const { return self_; }
  template <class Api>
  const Api& api() const {
    return *static_cast<const Api*>(lib_->table->stage_api);
  }
  [[noreturn]] void Fail(const suitcap_error_v1& err) const {
    throw Error(Describe(lib_->manifest) + ": " + err.message);
  }

 private:
  std::shared_ptr<Library> lib_;
  void* self_ = nullptr;
};

class CornerDetectorProxy : public CornerDetector {
 public:
  CornerDetectorProxy(std::shared_ptr<Library> lib, const OptionValues& o) : inst_(std::move(lib), o) {}
  std::vector<Corner> Detect(const cv::Mat& image) override {
    SUITCAP_CHECK(image.type() == CV_8UC1) << "corner detectors take 8-bit grey images";
    suitcap_image_v1 img{image.cols, image.rows, static_cast<int64_t>(image.step[0]), image.data};
    std::vector<Corner> out;
    suitcap_error_v1 err{};
    auto sink = [](void* ctx, const suitcap_corner_v1* c, int32_t n) {
      auto* v = static_cast<std::vector<Corner>*>(ctx);
      for (int32_t i = 0; i < n; ++i) v->push_back({c[i].x, c[i].y, c[i].score});
    };
    if (inst_.api<suitcap_corner_detector_api_v1>().detect(inst_.self(), &img, &out, sink, &err) !=
        SUITCAP_OK) {
      inst_.Fail(err);
    }
    return out;
  }

 private:
  Instance inst_;
};

class QuadClassifierProxy : public QuadClassifier {
 public:
  QuadClassifierProxy(std::shared_ptr<Library> lib, const OptionValues& o) : inst_(std::move(lib), o) {}
  std::vector<QuadResult> Classify(const QuadBatchView& batch) override {
    suitcap_quad_batch_v1 b{batch.count, batch.size, batch.pixels};
    std::vector<QuadResult> out;
    suitcap_error_v1 err{};
    auto sink = [](void* ctx, const suitcap_quad_result_v1* r, int32_t n) {
      auto* v = static_cast<std::vector<QuadResult>*>(ctx);
      for (int32_t i = 0; i < n; ++i) v->push_back(QuadResultFromC(r[i]));
    };
    if (inst_.api<suitcap_quad_classifier_api_v1>().classify(inst_.self(), &b, &out, sink, &err) !=
        SUITCAP_OK) {
      inst_.Fail(err);
    }
    for (const QuadResult& r : out) {
      SUITCAP_CHECK(r.candidate >= 0 && r.candidate < batch.count && r.orientation >= 0 && r.orientation < 4)
          << "quad classifier returned candidate " << r.candidate << " orientation " << r.orientation
          << " outside the batch of " << batch.count;
    }
    return out;
  }

 private:
  Instance inst_;
};

class TriangulatorProxy : public Triangulator {
 public:
  TriangulatorProxy(std::shared_ptr<Library> lib, const OptionValues& o) : inst_(std::move(lib), o) {}
  std::vector<Point3> Triangulate(const Rig& rig, const std::vector<Observation>& obs) override {
    const std::vector<suitcap_camera_v1> cams = RigToC(rig);
    std::vector<suitcap_observation_v1> o(obs.size());
    for (size_t i = 0; i < obs.size(); ++i) {
      o[i] = {obs[i].corner_id, obs[i].camera, obs[i].pixel.x(), obs[i].pixel.y()};
    }
    std::vector<Point3> out;
    suitcap_error_v1 err{};
    auto sink = [](void* ctx, const suitcap_point3_v1* p, int32_t n) {
      auto* v = static_cast<std::vector<Point3>*>(ctx);
      for (int32_t i = 0; i < n; ++i) v->push_back(Point3FromC(p[i]));
    };
    if (inst_.api<suitcap_triangulator_api_v1>().triangulate(
            inst_.self(), cams.data(), static_cast<int32_t>(cams.size()), o.data(),
            static_cast<int32_t>(o.size()), &out, sink, &err) != SUITCAP_OK) {
      inst_.Fail(err);
    }
    return out;
  }

 private:
  Instance inst_;
};

class InpainterProxy : public Inpainter {
 public:
  InpainterProxy(std::shared_ptr<Library> lib, const OptionValues& o) : inst_(std::move(lib), o) {}
  InpaintResult Inpaint(const InpaintInput& input) override {
    InpaintInputC c;
    InpaintInputToC(input, &c);
    InpaintResult r;
    r.num_frames = static_cast<int>(input.frame_numbers.size());
    r.num_vertices = input.num_vertices;
    const size_t kn = static_cast<size_t>(r.num_frames) * r.num_vertices;
    r.xyz.assign(3 * kn, std::nan(""));
    std::vector<uint8_t> state(kn, 0);
    suitcap_error_v1 err{};
    if (inst_.api<suitcap_inpainter_api_v1>().inpaint(inst_.self(), &c.c, r.xyz.data(), state.data(), &err) !=
        SUITCAP_OK) {
      inst_.Fail(err);
    }
    r.state.resize(kn);
    for (size_t i = 0; i < kn; ++i) {
      SUITCAP_CHECK(state[i] <= 2) << "inpainter returned vertex state " << int(state[i]);
      r.state[i] = static_cast<VertexState>(state[i]);
    }
    return r;
  }

 private:
  Instance inst_;
};

}  // namespace

std::unique_ptr<CornerDetector> PluginRegistry::CreateCornerDetector(const std::string& name,
                                                                     const OptionValues& options) const {
  return std::make_unique<CornerDetectorProxy>(Open(Get(Stage::kCornerDetector, name)), options);
}
std::unique_ptr<QuadClassifier> PluginRegistry::CreateQuadClassifier(const std::string& name,
                                                                     const OptionValues& options) const {
  return std::make_unique<QuadClassifierProxy>(Open(Get(Stage::kQuadClassifier, name)), options);
}
std::unique_ptr<Triangulator> PluginRegistry::CreateTriangulator(const std::string& name,
                                                                 const OptionValues& options) const {
  return std::make_unique<TriangulatorProxy>(Open(Get(Stage::kTriangulator, name)), options);
}
std::unique_ptr<Inpainter> PluginRegistry::CreateInpainter(const std::string& name,
                                                           const OptionValues& options) const {
  return std::make_unique<InpainterProxy>(Open(Get(Stage::kInpainter, name)), options);
}

void PluginRegistry::Check(Stage stage, const std::string& name, const OptionValues& options) const {
  Instance(Open(Get(stage, name)), options);
}

}  // namespace suitcap
