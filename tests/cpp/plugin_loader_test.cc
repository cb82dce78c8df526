// The plugin loader's failure modes, with real broken plugin libraries
// (plugins/testing) and hand-made manifests (class_loader utest style).
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>

#include "plugin/plugin_registry.h"
#include "test_support.h"
#include "util/atomic_file.h"
#include "util/testing.h"

namespace suitcap::testing {
namespace {

namespace fs = std::filesystem;

// A plugin dir holding `library` (copied from the broken-plugin build dir or
// the real one) and a manifest with the given fields.
fs::path DirWith(const std::string& name, const fs::path& library, const nlohmann::json& manifest) {
  const fs::path dir = MakeTempDir("plugins-" + name);
  if (!library.empty()) fs::copy_file(library, dir / library.filename());
  WriteFileAtomic(dir / (name + ".suitcap-plugin.json"), manifest.dump());
  return dir;
}

nlohmann::json Manifest(const std::string& name, const std::string& library, int abi = 1,
                        const std::string& version = "0.0.1", const std::string& stage = "corner_detector") {
  return {{"format", "suitcap.plugin-manifest"},
          {"version", 1},
          {"abi", abi},
          {"name", name},
          {"stage", stage},
          {"plugin_version", version},
          {"library", library},
          {"options", nlohmann::json::array()}};
}

TEST(PluginLoader, ListsTheShippedPluginsFromManifests) {
  const PluginRegistry reg({PluginDir()});
#ifdef SUITCAP_TEST_HAVE_CNN  // built when the torch wheel is present (docs/cnn.md)
  EXPECT_EQ(reg.Names(Stage::kCornerDetector), (std::vector<std::string>{"cnn", "harris", "shitomasi"}));
#else
  EXPECT_EQ(reg.Names(Stage::kCornerDetector), (std::vector<std::string>{"harris", "shitomasi"}));
#endif
#ifdef SUITCAP_TEST_HAVE_CNN_QUADS  // the same name for another stage: the registry keys on (stage, name)
  EXPECT_EQ(reg.Names(Stage::kQuadClassifier), (std::vector<std::string>{"cnn", "tesseract"}));
  EXPECT_EQ(reg.Get(Stage::kQuadClassifier, "cnn").library.filename(), "suitcap_cnn_quads.so");
#else
  EXPECT_EQ(reg.Names(Stage::kQuadClassifier), (std::vector<std::string>{"tesseract"}));
#endif
  EXPECT_EQ(reg.Names(Stage::kTriangulator), (std::vector<std::string>{"dlt", "ransac"}));
  EXPECT_EQ(reg.Names(Stage::kInpainter), (std::vector<std::string>{"laplacian", "lbs", "none"}));
  const PluginManifest& h = reg.Get(Stage::kCornerDetector, "harris");
  EXPECT_EQ(h.abi_version, 1u);
  EXPECT_TRUE(std::any_of(h.options.begin(), h.options.end(), [](auto& o) { return o.name == "harris_k"; }));
}

TEST(PluginLoader, ListingLoadsNothing) {
  // The manifest points at a library that does not exist: listing works,
  // only creating fails.
  const fs::path dir = DirWith("ghost", "", Manifest("ghost", "suitcap_ghost.so"));
  const PluginRegistry reg({dir});
  EXPECT_EQ(reg.Names(Stage::kCornerDetector), std::vector<std::string>{"ghost"});
  EXPECT_NE(ErrorOf([&] { reg.CreateCornerDetector("ghost", {}); }).find("plugin library not found"),
            std::string::npos);
}

TEST(PluginLoader, UnknownPluginListsAvailable) {
  const PluginRegistry reg({PluginDir()});
  const std::string m = ErrorOf([&] { reg.CreateCornerDetector("sift", {}); });
  EXPECT_NE(m.find("no corner_detector plugin named 'sift'"), std::string::npos) << m;
  EXPECT_NE(m.find("harris, shitomasi"), std::string::npos) << m;
}

TEST(PluginLoader, LibraryWithoutEntryPoint) {
  const fs::path lib = BrokenPluginDir() / "suitcap_test_noentry.so";
  const PluginRegistry reg({DirWith("noentry", lib, Manifest("noentry", lib.filename()))});
  const std::string m = ErrorOf([&] { reg.CreateCornerDetector("noentry", {}); });
  EXPECT_NE(m.find("not a suitcap plugin"), std::string::npos) << m;
}

TEST(PluginLoader, AbiMismatchInTable) {
  const fs::path lib = BrokenPluginDir() / "suitcap_test_badabi.so";
  const PluginRegistry reg({DirWith("badabi", lib, Manifest("badabi", lib.filename()))});
  const std::string m = ErrorOf([&] { reg.CreateCornerDetector("badabi", {}); });
  EXPECT_NE(m.find("ABI mismatch"), std::string::npos) << m;
  EXPECT_NE(m.find("999"), std::string::npos) << m;
}

TEST(PluginLoader, AbiMismatchInManifest) {
  const fs::path lib = PluginDir() / "suitcap_harris.so";
  const PluginRegistry reg({DirWith("harris2", lib, Manifest("harris", lib.filename(), 2, "1.0.0"))});
  const std::string m = ErrorOf([&] { reg.CreateCornerDetector("harris", {}); });
  EXPECT_NE(m.find("ABI mismatch: manifest"), std::string::npos) << m;
}

TEST(PluginLoader, PluginRefusingHostAbi) {
  const fs::path lib = BrokenPluginDir() / "suitcap_test_refuse.so";
  const PluginRegistry reg({DirWith("refuse", lib, Manifest("refuse", lib.filename()))});
  const std::string m = ErrorOf([&] { reg.CreateCornerDetector("refuse", {}); });
  EXPECT_NE(m.find("refused host ABI version 1"), std::string::npos) << m;
}

TEST(PluginLoader, StaleManifest) {
  const fs::path lib = PluginDir() / "suitcap_harris.so";
  const PluginRegistry reg({DirWith("stale", lib, Manifest("harris", lib.filename(), 1, "0.9.0"))});
  const std::string m = ErrorOf([&] { reg.CreateCornerDetector("harris", {}); });
  EXPECT_NE(m.find("stale manifest"), std::string::npos) << m;
}

TEST(PluginLoader, WrongStageInManifestIsCaught) {
  // The manifest claims a quad classifier; the library is a corner detector.
  const fs::path lib = PluginDir() / "suitcap_harris.so";
  const PluginRegistry reg(
      {DirWith("wrongstage", lib, Manifest("harris", lib.filename(), 1, "1.0.0", "quad_classifier"))});
  const std::string m = ErrorOf([&] { reg.CreateQuadClassifier("harris", {}); });
  EXPECT_NE(m.find("stale manifest"), std::string::npos) << m;
}

TEST(PluginLoader, MalformedManifestNamesTheFile) {
  const fs::path dir = MakeTempDir("badmanifest");
  WriteFileAtomic(dir / "x.suitcap-plugin.json", "{ not json");
  const std::string m = ErrorOf([&] { PluginRegistry reg({dir}); });
  EXPECT_NE(m.find((dir / "x.suitcap-plugin.json").string()), std::string::npos) << m;
  WriteFileAtomic(dir / "x.suitcap-plugin.json", Manifest("x", "x.so", 1, "1", "painter").dump());
  const std::string m2 = ErrorOf([&] { PluginRegistry reg({dir}); });
  EXPECT_NE(m2.find("stage"), std::string::npos) << m2;
}

TEST(PluginLoader, OptionsAreValidatedWithTheirKey) {
  const PluginRegistry reg({PluginDir()});
  std::string m = ErrorOf([&] { reg.CreateCornerDetector("harris", {{"blocksize", "3"}}); });
  EXPECT_NE(m.find("option 'blocksize': unknown option"), std::string::npos) << m;
  EXPECT_NE(m.find("block_size"), std::string::npos) << m;  // lists the known ones
  m = ErrorOf([&] { reg.CreateCornerDetector("harris", {{"block_size", "three"}}); });
  EXPECT_NE(m.find("option 'block_size': expected an integer, got 'three'"), std::string::npos) << m;
  m = ErrorOf([&] { reg.CreateCornerDetector("harris", {{"aperture", "4"}}); });
  EXPECT_NE(m.find("'aperture': must be 1, 3, 5 or 7"), std::string::npos) << m;
  m = ErrorOf([&] { reg.CreateCornerDetector("harris", {{"quality_level", "nan"}}); });
  EXPECT_NE(m.find("expected a finite number"), std::string::npos) << m;
  EXPECT_NO_THROW(reg.CreateCornerDetector("harris", {{"block_size", "7"}}));
}

TEST(PluginLoader, ExceptionsInsidePluginsBecomeErrors) {
  const PluginRegistry reg({BrokenPluginDir()});
  std::string m = ErrorOf([&] { reg.CreateCornerDetector("test_throws", {{"fail_create", "true"}}); });
  EXPECT_NE(m.find("deliberate failure in constructor"), std::string::npos) << m;
  m = ErrorOf([&] { reg.CreateCornerDetector("test_throws", {{"must_be_positive", "0"}}); });
  EXPECT_NE(m.find("must_be_positive"), std::string::npos) << m;
  auto det = reg.CreateCornerDetector("test_throws", {});
  const cv::Mat img(10, 10, CV_8UC1, cv::Scalar(0));
  m = ErrorOf([&] { det->Detect(img); });
  EXPECT_NE(m.find("plugin 'test_throws' (corner_detector): deliberate failure in Detect"), std::string::npos)
      << m;
}

TEST(PluginLoader, FirstDirectoryOnTheSearchPathWins) {
  const fs::path lib = PluginDir() / "suitcap_harris.so";
  const fs::path stale = DirWith("shadow", lib, Manifest("harris", lib.filename(), 1, "0.9.0"));
  const PluginRegistry first_real({PluginDir(), stale});
  EXPECT_NO_THROW(first_real.CreateCornerDetector("harris", {}));
  const PluginRegistry first_stale({stale, PluginDir()});
  EXPECT_THROW(first_stale.CreateCornerDetector("harris", {}), Error);
}

TEST(PluginLoader, EnvironmentVariableExtendsTheSearchPath) {
  ::setenv("SUITCAP_PLUGIN_PATH", ("/nonexistent:" + BrokenPluginDir().string()).c_str(), 1);
  const auto path = PluginSearchPath({});
  ::unsetenv("SUITCAP_PLUGIN_PATH");
  ASSERT_GE(path.size(), 2u);
  EXPECT_EQ(path[0], fs::path("/nonexistent"));
  EXPECT_EQ(path[1], BrokenPluginDir());
  // The broken-plugin dir comes before the default (installed) directory.
  const PluginRegistry reg(path);
  const auto names = reg.Names(Stage::kCornerDetector);
  ASSERT_FALSE(names.empty());
  EXPECT_EQ(names[0], "test_throws");
}

TEST(PluginLoader, ConcurrentCreationLoadsOnce) {
  const PluginRegistry reg({PluginDir()});
  std::vector<std::thread> threads;
  std::atomic<int> ok{0};
  for (int i = 0; i < 8; ++i) {
    threads.emplace_back([&, i] {
      auto det = reg.CreateCornerDetector(i % 2 ? "harris" : "shitomasi", {});
      const cv::Mat img(64, 64, CV_8UC1, cv::Scalar(90));
      if (det->Detect(img).empty()) ++ok;
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(ok, 8);
}

TEST(PluginLoader, GeneratedManifestMatchesLibrary) {
  std::vector<std::string> names = {"harris", "shitomasi", "tesseract", "ransac",
                                    "dlt",    "none",      "laplacian", "lbs"};
#ifdef SUITCAP_TEST_HAVE_CNN
  names.push_back("cnn");
#endif
#ifdef SUITCAP_TEST_HAVE_CNN_QUADS
  names.push_back("cnn_quads");
#endif
  for (const std::string& name : names) {
    const fs::path lib = PluginDir() / ("suitcap_" + name + ".so");
    const PluginManifest from_lib = DescribeLibrary(lib);
    const PluginManifest from_file = ReadManifest(PluginDir() / ("suitcap_" + name + ".suitcap-plugin.json"));
    EXPECT_EQ(from_lib.name, from_file.name);
    EXPECT_EQ(from_lib.version, from_file.version);
    ASSERT_EQ(from_lib.options.size(), from_file.options.size());
    for (size_t i = 0; i < from_lib.options.size(); ++i) {
      EXPECT_EQ(from_lib.options[i].name, from_file.options[i].name);
      EXPECT_EQ(from_lib.options[i].default_value, from_file.options[i].default_value);
    }
  }
}

}  // namespace
}  // namespace suitcap::testing
