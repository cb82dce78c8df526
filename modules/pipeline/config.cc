#include "pipeline/config.h"

#include <yaml-cpp/yaml.h>

#include <cstdint>
#include <cstdio>
#include <set>

#include "util/atomic_file.h"
#include "util/error.h"

namespace suitcap {
namespace {

const std::set<std::string> kStageBlocks = {"corner_detector", "quad_classifier", "triangulator",
                                            "inpainter"};
const std::set<std::string> kModuleBlocks = {"image",     "candidate_quads", "labeling",
                                             "multiview", "temporal",        "run"};

template <class Opts>
Opts ParseBlock(const std::string& source, const std::string& block, const OptionValues& values,
                const OptionBinder<Opts>& binder) {
  try {
    return binder.Parse(values);
  } catch (const Error& e) {
    ThrowInputError(source, block, e.what());
  }
}

OptionBinder<ImageReadOptions> ImageBinder() {
  OptionBinder<ImageReadOptions> b;
  b.Add("bayer", &ImageReadOptions::bayer, "Bayer pattern of raw frames: none, RGGB, BGGR, GRBG, GBRG");
  return b;
}

}  // namespace

bool RunSettings::Check(std::string* error) const {
  if (threads < 0) {
    *error = "'threads': must be >= 0 (0 = all cores)";
    return false;
  }
  if (!(fps > 0)) {
    *error = "'fps': must be > 0";
    return false;
  }
  if (overlays != "none" && overlays != "first" && overlays != "all") {
    *error = "'overlays': expected none, first or all, got '" + overlays + "'";
    return false;
  }
  return true;
}

OptionBinder<RunSettings> RunSettings::Binder() {
  OptionBinder<RunSettings> b;
  b.Add("threads", &RunSettings::threads, "worker threads (0 = all cores)")
      .Add("fps", &RunSettings::fps, "frame rate of the capture (C3D POINT:RATE)")
      .Add("overlays", &RunSettings::overlays, "overlay images: none, first or all");
  return b;
}

PipelineConfig PipelineConfig::Load(const std::filesystem::path& path,
                                    const std::vector<std::string>& overrides) {
  if (!std::filesystem::exists(path)) ThrowInputError(path.string(), "", "config file not found");
  PipelineConfig c = FromYaml(ReadFile(path), path.string(), overrides);
  c.source = path;
  for (auto& p : c.plugin_path) {
    if (p.is_relative()) p = path.parent_path() / p;
  }
  return c;
}

PipelineConfig PipelineConfig::FromYaml(const std::string& text, const std::string& source,
                                        const std::vector<std::string>& overrides) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    ThrowInputError(source, "", std::string("malformed YAML: ") + e.what());
  }
  if (!root.IsMap()) ThrowInputError(source, "", "expected a mapping of blocks (corner_detector:, ...)");
  PipelineConfig c;
  c.source = source;
  for (const auto& kv : root) {
    const std::string block = kv.first.as<std::string>();
    if (block == "plugin_path") {
      if (kv.second.IsScalar()) {
        c.plugin_path.emplace_back(kv.second.as<std::string>());
      } else if (kv.second.IsSequence()) {
        for (const auto& p : kv.second) {
          if (!p.IsScalar()) ThrowInputError(source, "plugin_path", "expected directory names");
          c.plugin_path.emplace_back(p.as<std::string>());
        }
      } else {
        ThrowInputError(source, "plugin_path", "expected a directory or a list of directories");
      }
      continue;
    }
    if (!kStageBlocks.count(block) && !kModuleBlocks.count(block)) {
      ThrowInputError(
          source, block,
          "unknown block (expected corner_detector, quad_classifier, triangulator, "
          "inpainter, image, candidate_quads, labeling, multiview, temporal, run or plugin_path)");
    }
    if (kv.second.IsNull()) {
      c.raw[block];
      continue;
    }
    if (!kv.second.IsMap()) ThrowInputError(source, block, "expected a mapping of key: value");
    OptionValues& values = c.raw[block];
    for (const auto& opt : kv.second) {
      const std::string key = opt.first.as<std::string>();
      if (!opt.second.IsScalar()) ThrowInputError(source, block + "." + key, "expected a single value");
      values.emplace_back(key, opt.second.as<std::string>());
    }
  }
  for (const std::string& o : overrides) {
    const size_t eq = o.find('=');
    const size_t dot = o.find('.');
    if (eq == std::string::npos || dot == std::string::npos || dot > eq || dot == 0 || dot + 1 == eq) {
      ThrowInputError("--set", o, "expected block.key=value");
    }
    const std::string block = o.substr(0, dot), key = o.substr(dot + 1, eq - dot - 1),
                      value = o.substr(eq + 1);
    if (!kStageBlocks.count(block) && !kModuleBlocks.count(block)) {
      ThrowInputError("--set", o, "unknown block '" + block + "'");
    }
    OptionValues& values = c.raw[block];
    bool replaced = false;
    for (auto& [k, v] : values) {
      if (k == key) {
        v = value;
        replaced = true;
      }
    }
    if (!replaced) values.emplace_back(key, value);
  }

  for (const std::string& block : kStageBlocks) {
    StageConfig& sc = block == "corner_detector"   ? c.corner_detector
                      : block == "quad_classifier" ? c.quad_classifier
                      : block == "triangulator"    ? c.triangulator
                                                   : c.inpainter;
    auto it = c.raw.find(block);
    if (it == c.raw.end()) ThrowInputError(source, block, "missing block (needs at least `plugin:`)");
    for (const auto& [k, v] : it->second) {
      if (k == "plugin") {
        sc.plugin = v;
      } else {
        sc.options.emplace_back(k, v);
      }
    }
    if (sc.plugin.empty()) ThrowInputError(source, block + ".plugin", "missing plugin name");
  }
  c.image = ParseBlock(source, "image", c.raw["image"], ImageBinder());
  c.candidate_quads =
      ParseBlock(source, "candidate_quads", c.raw["candidate_quads"], CandidateQuadOptions::Binder());
  c.labeling = ParseBlock(source, "labeling", c.raw["labeling"], LabelingOptions::Binder());
  c.multiview = ParseBlock(source, "multiview", c.raw["multiview"], MultiviewOptions::Binder());
  c.temporal = ParseBlock(source, "temporal", c.raw["temporal"], TemporalOptions::Binder());
  if (c.temporal.enabled && !c.multiview.enabled) {
    ThrowInputError(source, "temporal.enabled",
                    "needs multiview.enabled: true (it carries the frames' checked labels and points)");
  }
  c.run = ParseBlock(source, "run", c.raw["run"], RunSettings::Binder());
  return c;
}

const StageConfig& PipelineConfig::stage(Stage s) const {
  switch (s) {
    case Stage::kCornerDetector:
      return corner_detector;
    case Stage::kQuadClassifier:
      return quad_classifier;
    case Stage::kTriangulator:
      return triangulator;
    case Stage::kInpainter:
      return inpainter;
  }
  return corner_detector;
}

void PipelineConfig::CheckPlugins(const PluginRegistry& registry) const {
  for (Stage s : {Stage::kCornerDetector, Stage::kQuadClassifier, Stage::kTriangulator, Stage::kInpainter}) {
    const StageConfig& sc = stage(s);
    try {
      registry.Check(s, sc.plugin, sc.options);
    } catch (const Error& e) {
      ThrowInputError(source.string(), StageName(s), e.what());
    }
  }
}

std::string PipelineConfig::CanonicalYaml() const {
  YAML::Emitter out;
  out << YAML::BeginMap;
  for (const auto& [block, values] : raw) {
    out << YAML::Key << block << YAML::Value << YAML::BeginMap;
    for (const auto& [k, v] : values) out << YAML::Key << k << YAML::Value << v;
    out << YAML::EndMap;
  }
  out << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

std::string PipelineConfig::Hash() const {
  // FNV-1a 64 of the canonical dump: identifies the settings for --resume.
  uint64_t h = 1469598103934665603ull;
  for (unsigned char ch : CanonicalYaml()) {
    h ^= ch;
    h *= 1099511628211ull;
  }
  char buf[17];
  std::snprintf(buf, sizeof(buf), "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

}  // namespace suitcap
