// The pipeline config file (YAML, docs/config.md): one block per stage with
// `plugin:` and the plugin's options, blocks for the non-plugin modules, and
// run settings. Comparing detectors = changing `corner_detector.plugin`.
//
//   corner_detector: {plugin: shitomasi, quality_level: 0.01}
//   candidate_quads: {max_edge_px: 60}
//   quad_classifier: {plugin: tesseract}
//   labeling:        {require_two_quads: false}
//   multiview:       {enabled: true}
//   temporal:        {enabled: true, window: 2}
//   triangulator:    {plugin: ransac}
//   inpainter:       {plugin: none}
//   image:           {bayer: none}
//   run:             {threads: 0, fps: 30, overlays: first}
//   plugin_path:     [dir, ...]   # relative to the config file
//
// Overrides "block.key=value" (suitcap-run --set) apply after the file.
// Errors name the config file, the block and the key.
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "image/image_io.h"
#include "labeling/labeling.h"
#include "labeling/multiview.h"
#include "labeling/temporal.h"
#include "plugin/plugin_registry.h"
#include "quads/candidate_quads.h"
#include "util/options.h"

namespace suitcap {

struct StageConfig {
  std::string plugin;
  OptionValues options;  // everything in the block except `plugin`
};

struct RunSettings {
  // Worker threads for images (0 = all cores).
  int threads = 0;
  // Frame rate written to the C3D file.
  double fps = 30;
  // Overlay images: "none", "first" (first frame) or "all".
  std::string overlays = "first";

  bool Check(std::string* error) const;
  static OptionBinder<RunSettings> Binder();
};

struct PipelineConfig {
  std::filesystem::path source;  // the config file ("" if built in code)
  std::vector<std::filesystem::path> plugin_path;
  StageConfig corner_detector, quad_classifier, triangulator, inpainter;
  ImageReadOptions image;
  CandidateQuadOptions candidate_quads;
  LabelingOptions labeling;
  MultiviewOptions multiview;
  TemporalOptions temporal;
  RunSettings run;
  // The raw key/values of every block as finally applied (for the canonical
  // dump and the hash).
  std::map<std::string, OptionValues> raw;

  // Reads `path`, applies `overrides` ("block.key=value"), validates the
  // non-plugin blocks. Throws Error naming the file/block/key.
  static PipelineConfig Load(const std::filesystem::path& path,
                             const std::vector<std::string>& overrides = {});
  static PipelineConfig FromYaml(const std::string& text, const std::string& source,
                                 const std::vector<std::string>& overrides = {});

  // Validates every stage block against its plugin (unknown plugin, unknown
  // option, bad value, ABI mismatch); errors name file, block and key.
  void CheckPlugins(const PluginRegistry& registry) const;

  const StageConfig& stage(Stage s) const;
  // Canonical YAML of the applied settings, and a stable hash of it.
  std::string CanonicalYaml() const;
  std::string Hash() const;
};

}  // namespace suitcap
