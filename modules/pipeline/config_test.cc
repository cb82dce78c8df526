// Unit tests of the pipeline config (YAML): block parsing, --set overrides,
// error messages naming file / block / key, and the settings hash used by
// --resume (stable under formatting, sensitive to values).
#include "pipeline/config.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "util/error.h"
#include "util/testing.h"

namespace suitcap {
namespace {

using suitcap::testing::Contains;
using suitcap::testing::ErrorOf;

const char* kConfig = R"(# a typical config
corner_detector:
  plugin: shitomasi
  quality_level: 0.01
  block_size: 5
candidate_quads:
  max_edge_px: 70
  check_corners: false
quad_classifier: {plugin: tesseract}
labeling: {require_two_quads: true, min_confidence: 0.25}
triangulator:
  plugin: ransac
  threshold_px: 2.5
inpainter: {plugin: none}
image: {bayer: RGGB}
run: {threads: 3, fps: 60, overlays: all}
plugin_path: [plugins, /opt/suitcap/plugins]
)";

// The same settings written differently: other block order, flow / block
// style swapped, quoting, comments, blank lines.
const char* kReformatted = R"(
run:
  threads: 3      # worker threads
  fps: 60
  overlays: "all"
image:
  bayer: 'RGGB'

inpainter:
  plugin: none
triangulator: {plugin: ransac, threshold_px: 2.5}
labeling:
  require_two_quads: true
  min_confidence: 0.25
quad_classifier:
  plugin: tesseract
candidate_quads: {max_edge_px: 70, check_corners: false}
corner_detector: {plugin: shitomasi, quality_level: 0.01, block_size: 5}   # detector
)";

PipelineConfig Parse(const std::string& text, const std::vector<std::string>& overrides = {}) {
  return PipelineConfig::FromYaml(text, "test.yaml", overrides);
}

TEST(PipelineConfig, ParsesStageAndModuleBlocks) {
  const PipelineConfig c = Parse(kConfig);
  EXPECT_EQ(c.source, "test.yaml");
  EXPECT_EQ(c.corner_detector.plugin, "shitomasi");
  EXPECT_EQ(c.corner_detector.options, (OptionValues{{"quality_level", "0.01"}, {"block_size", "5"}}));
  EXPECT_EQ(c.quad_classifier.plugin, "tesseract");
  EXPECT_TRUE(c.quad_classifier.options.empty());
  EXPECT_EQ(c.triangulator.plugin, "ransac");
  EXPECT_EQ(c.triangulator.options, (OptionValues{{"threshold_px", "2.5"}}));
  EXPECT_EQ(c.inpainter.plugin, "none");
  EXPECT_EQ(&c.stage(Stage::kTriangulator), &c.triangulator);
  EXPECT_EQ(&c.stage(Stage::kInpainter), &c.inpainter);
  // Module blocks are parsed into their typed options, defaults elsewhere.
  EXPECT_EQ(c.candidate_quads.max_edge_px, 70);
  EXPECT_FALSE(c.candidate_quads.check_corners);
  EXPECT_EQ(c.candidate_quads.min_edge_px, CandidateQuadOptions().min_edge_px);
  EXPECT_TRUE(c.labeling.require_two_quads);
  EXPECT_EQ(c.labeling.min_confidence, 0.25);
  EXPECT_EQ(c.image.bayer, "RGGB");
  EXPECT_EQ(c.run.threads, 3);
  EXPECT_EQ(c.run.fps, 60);
  EXPECT_EQ(c.run.overlays, "all");
  ASSERT_EQ(c.plugin_path.size(), 2u);
  EXPECT_EQ(c.plugin_path[0], "plugins");
  EXPECT_EQ(c.plugin_path[1], "/opt/suitcap/plugins");
}

TEST(PipelineConfig, MinimalConfigGetsDefaults) {
  const PipelineConfig c = Parse(
      "corner_detector: {plugin: harris}\nquad_classifier: {plugin: t}\n"
      "triangulator: {plugin: dlt}\ninpainter: {plugin: none}\n");
  EXPECT_EQ(c.image.bayer, "none");
  EXPECT_EQ(c.run.threads, 0);
  EXPECT_EQ(c.run.fps, 30);
  EXPECT_EQ(c.run.overlays, "first");
  EXPECT_FALSE(c.labeling.require_two_quads);
  EXPECT_FALSE(c.multiview.enabled);  // the paper's pipeline unless a config turns it on
  EXPECT_FALSE(c.temporal.enabled);
  EXPECT_EQ(c.temporal.window, 2);
  EXPECT_EQ(c.candidate_quads.max_edge_px, 60);
  EXPECT_TRUE(c.plugin_path.empty());
  // An empty block is allowed and means defaults.
  const PipelineConfig e = Parse(
      "corner_detector: {plugin: harris}\nquad_classifier: {plugin: t}\n"
      "triangulator: {plugin: dlt}\ninpainter: {plugin: none}\nrun:\nimage: {}\n");
  EXPECT_EQ(e.run.fps, 30);
  EXPECT_EQ(e.image.bayer, "none");
}

TEST(PipelineConfig, OverridesReplaceAndAddKeys) {
  const PipelineConfig c =
      Parse(kConfig, {"corner_detector.block_size=7", "corner_detector.k=0.04", "run.fps=120",
                      "corner_detector.plugin=harris", "image.bayer=none", "inpainter.window=a=b"});
  EXPECT_EQ(c.corner_detector.plugin, "harris");
  // Replaced in place, new keys appended, order otherwise kept.
  EXPECT_EQ(c.corner_detector.options,
            (OptionValues{{"quality_level", "0.01"}, {"block_size", "7"}, {"k", "0.04"}}));
  EXPECT_EQ(c.run.fps, 120);
  EXPECT_EQ(c.run.threads, 3);
  EXPECT_EQ(c.image.bayer, "none");
  EXPECT_EQ(c.inpainter.options, (OptionValues{{"window", "a=b"}}));  // value after the first '='
  // The last of two overrides for one key wins.
  EXPECT_EQ(Parse(kConfig, {"run.threads=1", "run.threads=2"}).run.threads, 2);
  // An override can supply a block the file lacks.
  const PipelineConfig m = Parse(
      "corner_detector: {plugin: a}\nquad_classifier: {plugin: b}\n"
      "triangulator: {plugin: c}\n",
      {"inpainter.plugin=none"});
  EXPECT_EQ(m.inpainter.plugin, "none");
}

TEST(PipelineConfig, BadOverridesNameTheOverride) {
  for (const char* bad : {"run.fps", "runfps=3", ".fps=3", "run.=3", "run=fps.3"}) {
    const std::string m = ErrorOf([&] { Parse(kConfig, {bad}); });
    EXPECT_TRUE(Contains(m, "--set"));
    EXPECT_TRUE(Contains(m, bad));
  }
  EXPECT_TRUE(Contains(ErrorOf([] { Parse(kConfig, {"cornerdetector.plugin=x"}); }),
                       "unknown block 'cornerdetector'"));
  // Override values are validated like file values.
  const std::string m = ErrorOf([] { Parse(kConfig, {"run.fps=fast"}); });
  EXPECT_TRUE(Contains(m, "test.yaml: run: option 'fps': expected a finite number, got 'fast'"));
}

TEST(PipelineConfig, StructuralErrorsNameFileAndBlock) {
  const std::string stages =
      "corner_detector: {plugin: a}\nquad_classifier: {plugin: b}\ntriangulator: {plugin: c}\n"
      "inpainter: {plugin: d}\n";
  std::string m = ErrorOf([&] { Parse(stages + "triangulatr: {plugin: x}\n"); });
  EXPECT_TRUE(Contains(m, "test.yaml: triangulatr: unknown block"));

  m = ErrorOf(
      [] { Parse("corner_detector: {plugin: a}\nquad_classifier: {plugin: b}\ninpainter: {plugin: d}\n"); });
  EXPECT_TRUE(Contains(m, "test.yaml: triangulator: missing block"));

  m = ErrorOf([] {
    Parse(
        "corner_detector: {quality_level: 0.1}\nquad_classifier: {plugin: b}\n"
        "triangulator: {plugin: c}\ninpainter: {plugin: d}\n");
  });
  EXPECT_TRUE(Contains(m, "test.yaml: corner_detector.plugin: missing plugin name"));

  m = ErrorOf([&] { Parse(stages + "run: {threads: [1, 2]}\n"); });
  EXPECT_TRUE(Contains(m, "test.yaml: run.threads: expected a single value"));
  m = ErrorOf([&] { Parse(stages + "labeling: {min_confidence: {a: 1}}\n"); });
  EXPECT_TRUE(Contains(m, "labeling.min_confidence: expected a single value"));

  m = ErrorOf([&] { Parse(stages + "image: RGGB\n"); });
  EXPECT_TRUE(Contains(m, "test.yaml: image: expected a mapping"));

  m = ErrorOf([] { Parse("corner_detector: {plugin: a\nquad_classifier: [\n"); });
  EXPECT_TRUE(Contains(m, "test.yaml: malformed YAML"));
  m = ErrorOf([] { Parse("- just\n- a list\n"); });
  EXPECT_TRUE(Contains(m, "test.yaml: expected a mapping of blocks"));
  m = ErrorOf([&] { Parse(stages + "plugin_path: {a: b}\n"); });
  EXPECT_TRUE(Contains(m, "test.yaml: plugin_path"));
}

TEST(PipelineConfig, BadModuleValuesNameFileBlockAndKey) {
  std::string m = ErrorOf([] { Parse(kConfig, {"candidate_quads.max_edge_px=wide"}); });
  EXPECT_TRUE(Contains(m, "test.yaml"));
  EXPECT_TRUE(Contains(m, "candidate_quads"));
  EXPECT_TRUE(Contains(m, "'max_edge_px'"));
  EXPECT_TRUE(Contains(m, "got 'wide'"));

  // Check(): max_edge_px must exceed min_edge_px.
  m = ErrorOf([] { Parse(kConfig, {"candidate_quads.max_edge_px=4"}); });
  EXPECT_TRUE(Contains(m, "test.yaml: candidate_quads: option 'max_edge_px'"));
  m = ErrorOf([] { Parse(kConfig, {"candidate_quads.max_edg_px=70"}); });
  EXPECT_TRUE(Contains(m, "test.yaml: candidate_quads: option 'max_edg_px': unknown option"));
  m = ErrorOf([] { Parse(kConfig, {"candidate_quads.min_contrast=nan"}); });
  EXPECT_TRUE(Contains(m, "candidate_quads: option 'min_contrast': expected a finite number, got 'nan'"));

  m = ErrorOf([] { Parse(kConfig, {"run.overlays=some"}); });
  EXPECT_TRUE(Contains(m, "test.yaml: run: option 'overlays': expected none, first or all, got 'some'"));
  m = ErrorOf([] { Parse(kConfig, {"run.threads=-1"}); });
  EXPECT_TRUE(Contains(m, "run: option 'threads'"));
  m = ErrorOf([] { Parse(kConfig, {"run.fps=0"}); });
  EXPECT_TRUE(Contains(m, "run: option 'fps'"));
  m = ErrorOf([] { Parse(kConfig, {"image.bayer=XYZ"}); });
  EXPECT_TRUE(Contains(m, "test.yaml: image: option 'bayer'"));
  m = ErrorOf([] { Parse(kConfig, {"labeling.min_confidence=1.5"}); });
  EXPECT_TRUE(Contains(m, "test.yaml: labeling: option 'min_confidence'"));
  m = ErrorOf([] { Parse(kConfig, {"multiview.max_px=-1"}); });
  EXPECT_TRUE(Contains(m, "test.yaml: multiview: option 'max_px'"));
  m = ErrorOf([] { Parse(kConfig, {"multiview.enabled=maybe"}); });
  EXPECT_TRUE(Contains(m, "test.yaml: multiview: option 'enabled'"));
  m = ErrorOf([] { Parse(kConfig, {"multiview.complete_rounds=99"}); });
  EXPECT_TRUE(Contains(m, "multiview: option 'complete_rounds'"));
  m = ErrorOf([] { Parse(kConfig, {"multiview.read_max_px=0"}); });
  EXPECT_TRUE(Contains(m, "test.yaml: multiview: option 'read_max_px'")) << m;
  m = ErrorOf([] { Parse(kConfig, {"multiview.read_unread=true"}); });
  EXPECT_TRUE(Contains(m, "read_unread")) << m;
  EXPECT_TRUE(Contains(m, "needs read_across")) << m;
  EXPECT_FALSE(Parse(kConfig, {}).multiview.read_across);
  m = ErrorOf([] { Parse(kConfig, {"temporal.window=0"}); });
  EXPECT_TRUE(Contains(m, "test.yaml: temporal: option 'window'"));
  m = ErrorOf([] { Parse(kConfig, {"temporal.max_error_mm=nan"}); });
  EXPECT_TRUE(Contains(m, "temporal: option 'max_error_mm'"));
  // The temporal stage carries the frames' checked labels: without the multi-view check it has none.
  m = ErrorOf([] { Parse(kConfig, {"temporal.enabled=true", "multiview.enabled=false"}); });
  EXPECT_TRUE(Contains(m, "test.yaml: temporal.enabled: needs multiview.enabled")) << m;
  EXPECT_TRUE(Parse(kConfig, {"temporal.enabled=true", "multiview.enabled=true"}).temporal.enabled);
}

TEST(PipelineConfig, HashIgnoresFormattingButNotValues) {
  const PipelineConfig a = Parse(kConfig);
  const PipelineConfig b = Parse(kReformatted);
  EXPECT_EQ(a.Hash().size(), 16u);
  EXPECT_EQ(a.Hash(), b.Hash()) << a.CanonicalYaml() << "---\n" << b.CanonicalYaml();
  EXPECT_EQ(a.CanonicalYaml(), b.CanonicalYaml());
  // An override that restates a value changes nothing.
  EXPECT_EQ(Parse(kConfig, {"run.fps=60"}).Hash(), a.Hash());
  // Any changed value changes the hash, whether in a stage or a module block.
  const std::string h = a.Hash();
  for (const char* change :
       {"run.fps=61", "corner_detector.block_size=7", "corner_detector.plugin=harris",
        "candidate_quads.max_edge_px=71", "triangulator.new_key=1", "image.bayer=none"}) {
    EXPECT_NE(Parse(kConfig, {change}).Hash(), h) << change;
  }
  // Where the config came from is not a setting.
  EXPECT_EQ(PipelineConfig::FromYaml(kConfig, "elsewhere.yaml").Hash(), h);
}

TEST(PipelineConfig, CanonicalYamlRoundTrips) {
  const PipelineConfig a = Parse(kConfig, {"triangulator.note=a: b # not a comment", "inpainter.empty="});
  const std::string canon = a.CanonicalYaml();
  const PipelineConfig b = PipelineConfig::FromYaml(canon, "canonical.yaml");
  EXPECT_EQ(b.Hash(), a.Hash()) << canon;
  EXPECT_EQ(b.CanonicalYaml(), canon);
  EXPECT_EQ(b.triangulator.options, a.triangulator.options);
  EXPECT_EQ(b.corner_detector.options, a.corner_detector.options);
  EXPECT_EQ(b.inpainter.options, a.inpainter.options);
  EXPECT_EQ(b.run.fps, 60);
  EXPECT_EQ(b.candidate_quads.max_edge_px, 70);
}

TEST(PipelineConfig, CanonicalYamlKeepsAwkwardValuesAsStrings) {
  // Values that YAML would otherwise read as null, a list, a map, a comment
  // or a different scalar must come back as the same string.
  for (const std::string v : {"",       "~",     "null", "Null",  "true",   "'q'",  "\"dq\"", "- x", "[a, b]",
                              "{a: 1}", "#x",    "a #b", " lead", "trail ", "a: b", "0x1F",   "1e3", "@at",
                              "%pct",   "*star", "&amp", "!tag",  "|",      ">",    "?",      "a\nb"}) {
    const PipelineConfig a = Parse(kConfig, {"triangulator.v=" + v});
    ASSERT_EQ(a.triangulator.options.back(), (std::pair<std::string, std::string>{"v", v}));
    const std::string canon = a.CanonicalYaml();
    PipelineConfig b;
    try {
      b = PipelineConfig::FromYaml(canon, "canonical.yaml");
    } catch (const Error& e) {
      ADD_FAILURE() << "value '" << v << "': " << e.what() << "\n" << canon;
      continue;
    }
    ASSERT_FALSE(b.triangulator.options.empty());
    EXPECT_EQ(b.triangulator.options.back().second, v) << canon;
    EXPECT_EQ(b.Hash(), a.Hash()) << "value '" << v << "'";
  }
}

TEST(PipelineConfig, LoadResolvesPluginPathAgainstTheFile) {
  namespace fs = std::filesystem;
  const fs::path dir = testing::MakeTempDir("config");
  fs::create_directories(dir / "cfg");
  const fs::path file = dir / "cfg" / "run.yaml";
  std::ofstream(file) << kConfig;
  const PipelineConfig c = PipelineConfig::Load(file, {"run.threads=1"});
  EXPECT_EQ(c.source, file);
  EXPECT_EQ(c.run.threads, 1);
  ASSERT_EQ(c.plugin_path.size(), 2u);
  EXPECT_EQ(c.plugin_path[0], dir / "cfg" / "plugins");
  EXPECT_EQ(c.plugin_path[1], "/opt/suitcap/plugins");
  // Errors from a file name it.
  std::ofstream(file) << std::string(kConfig).replace(std::string(kConfig).find("fps: 60"), 7, "fps: -3");
  EXPECT_TRUE(Contains(ErrorOf([&] { PipelineConfig::Load(file); }), file.string()));
  const fs::path missing = dir / "none.yaml";
  EXPECT_TRUE(Contains(ErrorOf([&] { PipelineConfig::Load(missing); }),
                       missing.string() + ": config file not found"));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace suitcap
