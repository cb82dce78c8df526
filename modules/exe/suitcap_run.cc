// suitcap-run: the headless pipeline over a capture (docs/cli.md).
//
//   suitcap-run --config configs/classic-shitomasi.yaml --rig CAP/rig \
//               --suit CAP/suit.json --images 'CAP/images/{camera}/{frame}.png' \
//               --out OUT [--set corner_detector.plugin=harris]
//   suitcap-run --list-plugins
//
// Exit status: 0 success, 1 bad input or failed stage (the message names the
// file and field), 2 bad command line.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <iostream>

#include "pipeline/pipeline.h"
#include "util/error.h"

namespace {

void ListPlugins(const suitcap::PluginRegistry& registry) {
  std::printf("plugin search path:\n");
  for (const auto& p : registry.search_path()) std::printf("  %s\n", p.string().c_str());
  for (suitcap::Stage s : {suitcap::Stage::kCornerDetector, suitcap::Stage::kQuadClassifier,
                           suitcap::Stage::kTriangulator, suitcap::Stage::kInpainter}) {
    std::printf("\n%s:\n", suitcap::StageName(s));
    for (const auto& m : registry.manifests()) {
      if (m.stage != s) continue;
      std::printf("  %-12s %-8s abi %u  %s\n", m.name.c_str(), m.version.c_str(), m.abi_version,
                  m.description.c_str());
      std::printf("      %s\n", m.library.string().c_str());
      for (const auto& o : m.options) {
        std::printf("      %-24s %-7s default %-10s %s\n", o.name.c_str(), suitcap::OptionTypeName(o.type),
                    o.default_value.empty() ? "\"\"" : o.default_value.c_str(), o.help.c_str());
      }
    }
  }
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"suitcap-run: labeled 3D points from multi-camera images of a suit"};
  std::string config, rig, suit, images, out;
  std::vector<std::string> sets, plugin_paths;
  bool list = false, resume = false, overwrite = false, allow_missing = false, quiet = false;
  app.add_flag("--list-plugins", list, "list the plugins found (reads manifests, loads nothing)");
  app.add_option("--config", config, "pipeline config (YAML)");
  app.add_option("--rig", rig, "directory of mrcal .cameramodel files, one per camera");
  app.add_option("--suit", suit, "suit definition (JSON)");
  app.add_option("--images", images, "image pattern with {camera} and {frame}");
  app.add_option("--out", out, "output directory");
  app.add_option("--set", sets, "override a config value: block.key=value");
  app.add_option("--plugin-path", plugin_paths, "extra plugin directory (searched first)");
  app.add_flag("--resume", resume, "continue an interrupted run in --out");
  app.add_flag("--overwrite", overwrite, "replace the results of a previous run in --out");
  app.add_flag("--allow-missing-images", allow_missing, "skip (camera, frame) images that are missing");
  app.add_flag("--quiet", quiet, "no progress lines");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  try {
    std::vector<std::filesystem::path> explicit_dirs(plugin_paths.begin(), plugin_paths.end());
    if (list) {
      suitcap::PluginRegistry registry(suitcap::PluginSearchPath(explicit_dirs));
      ListPlugins(registry);
      return 0;
    }
    std::string missing;
    for (auto [name, value] : {std::pair{"--config", &config},
                               {"--rig", &rig},
                               {"--suit", &suit},
                               {"--images", &images},
                               {"--out", &out}}) {
      if (value->empty()) missing += std::string(missing.empty() ? "" : ", ") + name;
    }
    if (!missing.empty()) {
      std::fprintf(stderr, "suitcap-run: missing %s (see --help)\n", missing.c_str());
      return 2;
    }
    if (resume && overwrite) {
      std::fprintf(stderr, "suitcap-run: --resume and --overwrite exclude each other\n");
      return 2;
    }
    suitcap::PipelineConfig cfg = suitcap::PipelineConfig::Load(config, sets);
    for (const auto& p : cfg.plugin_path) explicit_dirs.push_back(p);
    suitcap::PluginRegistry registry(suitcap::PluginSearchPath(explicit_dirs));
    const suitcap::Pipeline pipeline(cfg, registry);
    const suitcap::Capture capture = suitcap::Capture::Open(rig, suit, images, allow_missing);
    if (!quiet) {
      std::fprintf(
          stderr,
          "suitcap-run: %zu cameras, %zu frames, suit '%s' (%d corners, %zu codes); %s / %s / %s / %s\n",
          capture.rig().size(), capture.frames().size(), capture.suit().name().c_str(),
          capture.suit().num_corners(), capture.suit().codes().size(), cfg.corner_detector.plugin.c_str(),
          cfg.quad_classifier.plugin.c_str(), cfg.triangulator.plugin.c_str(), cfg.inpainter.plugin.c_str());
    }
    suitcap::RunOptions ro;
    ro.out_dir = out;
    ro.resume = resume;
    ro.overwrite = overwrite;
    ro.quiet = quiet;
    const suitcap::RunSummary s = suitcap::RunCapture(pipeline, capture, ro);
    std::printf(
        "suitcap-run: %d images (%d reused), %d frames: %lld corners, %lld candidate quads, "
        "%lld accepted, %lld labels, %lld 3D points in %.1f s\n",
        s.images, s.reused_images, s.frames, static_cast<long long>(s.corners),
        static_cast<long long>(s.candidates), static_cast<long long>(s.accepted_quads),
        static_cast<long long>(s.labels), static_cast<long long>(s.points), s.seconds);
    std::printf("suitcap-run: results in %s (summary.json, trajectories.c3d, frames/, images/, overlays/)\n",
                out.c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "suitcap-run: error: %s\n", e.what());
    return 1;
  }
}
