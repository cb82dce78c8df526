// The pipeline on the rendered studio capture, its files, and bad input.
#include "pipeline/pipeline.h"

#include <ezc3d/ezc3d_all.h>
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "test_support.h"
#include "util/atomic_file.h"
#include "util/testing.h"

namespace suitcap::testing {
namespace {

namespace fs = std::filesystem;

Capture OpenCapture(const fs::path& dir) {
  return Capture::Open(dir / "rig", dir / "suit.json", (dir / "images/{camera}/{frame}.png").string());
}

PipelineConfig Config(const std::vector<std::string>& overrides = {}) {
  auto c = PipelineConfig::Load(SourceDir() / "configs/classic-shitomasi.yaml", overrides);
  return c;
}

// Copies the capture so a test can damage it.
fs::path CopyCapture(const std::string& name) {
  const fs::path dst = MakeTempDir(name);
  fs::copy(CaptureDir(), dst, fs::copy_options::recursive);
  return dst;
}

// Whole run: labeled 3D points against the capture's truth. Bounds: the
// measured run labels ~87% of corners seen by >= 2 cameras with 0 wrong
// labels and a median error of ~0.3 mm; the issue asks >= 80% and 0 wrong.
TEST(Pipeline, ClassicRunLabelsAndTriangulatesTheCapture) {
  const PluginRegistry reg = BuiltPlugins();
  const Pipeline pipeline(Config({"run.overlays=none"}), reg);
  const Capture cap = OpenCapture(CaptureDir());
  RunOptions ro;
  ro.out_dir = MakeTempDir("run");
  ro.quiet = true;
  const RunSummary s = RunCapture(pipeline, cap, ro);
  EXPECT_EQ(s.images, 8);
  EXPECT_EQ(s.frames, 2);

  int seen2 = 0, good = 0, wrong = 0;
  std::vector<double> err;
  for (int f : cap.frames()) {
    const auto truth = ReadFrameTruth(f);
    std::map<int, int> views;
    for (size_t k = 0; k < cap.rig().size(); ++k)
      for (const auto& c : ReadImageTruth(cap.rig()[k].name(), f).corners) views[c.id] += c.visible;
    for (auto& [id, n] : views) seen2 += n >= 2;
    char name[32];
    std::snprintf(name, sizeof(name), "%06d.json", f);
    const auto j = nlohmann::json::parse(ReadFile(ro.out_dir / "frames" / name));
    for (const auto& p : j.at("points")) {
      const int id = p.at("id");
      const Eigen::Vector3d x(p.at("xyz_mm")[0], p.at("xyz_mm")[1], p.at("xyz_mm")[2]);
      const double e = (x - truth.at(id)).norm();
      if (e > 10) {
        ++wrong;
      } else {
        ++good;
        err.push_back(e);
      }
    }
  }
  std::sort(err.begin(), err.end());
  const double coverage = static_cast<double>(good) / seen2;
  RecordProperty("coverage", std::to_string(coverage));
  EXPECT_EQ(wrong, 0);
  EXPECT_GE(coverage, 0.80);
  ASSERT_FALSE(err.empty());
  EXPECT_LT(err[err.size() / 2], 0.6);
  EXPECT_LT(err[err.size() * 95 / 100], 2.0);

  // Every output file is in place and complete.
  EXPECT_TRUE(fs::exists(ro.out_dir / "summary.json"));
  EXPECT_TRUE(fs::exists(ro.out_dir / "trajectories.c3d"));
  EXPECT_TRUE(fs::exists(ro.out_dir / "images/cam03/000001.json"));
  for (const auto& e : fs::recursive_directory_iterator(ro.out_dir)) {
    EXPECT_EQ(e.path().string().find(".tmp."), std::string::npos) << e.path();
  }

  // The C3D holds exactly the frame files' points.
  ezc3d::c3d c3d((ro.out_dir / "trajectories.c3d").string());
  EXPECT_EQ(c3d.pointNames().size(), static_cast<size_t>(cap.suit().num_corners()));
  const auto j0 = nlohmann::json::parse(ReadFile(ro.out_dir / "frames/000000.json"));
  for (const auto& p : j0.at("points")) {
    const int id = p.at("id");
    const auto& pt = c3d.data().frame(0).points().point(id);
    EXPECT_NEAR(pt.x(), p.at("xyz_mm")[0].get<double>(), 1e-3);
    EXPECT_NEAR(pt.z(), p.at("xyz_mm")[2].get<double>(), 1e-3);
  }

  // Re-running into the same directory refuses to clobber it...
  EXPECT_NE(ErrorOf([&] { RunCapture(pipeline, cap, ro); }).find("--resume"), std::string::npos);
  // ...resuming reuses every image result and gives the same points...
  RunOptions again = ro;
  again.resume = true;
  const RunSummary r = RunCapture(pipeline, cap, again);
  EXPECT_EQ(r.reused_images, 8);
  EXPECT_EQ(r.points, s.points);
  const auto j1 = nlohmann::json::parse(ReadFile(ro.out_dir / "frames/000000.json"));
  EXPECT_EQ(j1.at("points"), j0.at("points"));
  // ...and a changed config recomputes.
  const Pipeline other(Config({"run.overlays=none", "corner_detector.plugin=harris"}), reg);
  EXPECT_EQ(RunCapture(other, cap, again).reused_images, 0);
}

TEST(Pipeline, ImageResultJsonKeepsHowEachQuadLabeled) {
  // The image result file (what --resume reuses) records each labeling
  // quad's source and the topology counts; an unknown source names the field.
  ImageResult r;
  r.camera = "cam00";
  r.width = 64;
  r.height = 48;
  for (int i = 0; i < 8; ++i) r.corners.push_back({1.0 + i, 2.0 + i, 0.5});
  const QuadSource sources[3] = {QuadSource::kRead, QuadSource::kConfirmed, QuadSource::kInferred};
  for (int k = 0; k < 3; ++k) {
    AcceptedQuad q;
    q.code = std::string("A") + static_cast<char>('B' + k);
    q.corners = {k, k + 1, k + 2, k + 3};
    q.confidence = 0.25 * (k + 1);
    q.source = sources[k];
    r.labeling.quads.push_back(q);
  }
  AcceptedQuad unsure;  // an unsure read and an unread square (the multi-view stage's read_across)
  unsure.code = "CD";
  unsure.corners = {4, 5, 6, 7};
  unsure.confidence = 0.4;
  r.labeling.unsure.push_back(unsure);
  unsure.code = "";
  unsure.corners = {7, 6, 5, 4};
  r.labeling.unsure.push_back(unsure);
  r.labeling.labels = {{0, 10}, {1, 11}};
  r.labeling.counts.confirmed_reads = 2;
  r.labeling.counts.unconfirmed_reads = 3;
  r.labeling.counts.inferred_squares = 4;
  r.labeling.counts.misread_squares = 1;
  const std::string text = ImageResultToJson(r, "img.png", "hash", "stamp");
  const ImageResult back = ImageResultFromJson(text, "x.json");
  ASSERT_EQ(back.labeling.quads.size(), 3u);
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ(back.labeling.quads[k].source, sources[k]);
    EXPECT_EQ(back.labeling.quads[k].code, r.labeling.quads[k].code);
  }
  EXPECT_EQ(back.labeling.counts.confirmed_reads, 2);
  EXPECT_EQ(back.labeling.counts.unconfirmed_reads, 3);
  EXPECT_EQ(back.labeling.counts.inferred_squares, 4);
  EXPECT_EQ(back.labeling.counts.misread_squares, 1);
  ASSERT_EQ(back.labeling.unsure.size(), 2u);
  EXPECT_EQ(back.labeling.unsure[0].code, "CD");
  EXPECT_EQ(back.labeling.unsure[1].code, "");
  EXPECT_EQ(back.labeling.unsure[1].corners, (std::array<int, 4>{7, 6, 5, 4}));
  EXPECT_DOUBLE_EQ(back.labeling.unsure[0].confidence, 0.4);
  // Files from before the fields: every quad was read, and there are no unsure quads.
  nlohmann::json j = nlohmann::json::parse(text);
  {
    nlohmann::json old = j;
    old.erase("unsure_quads");
    EXPECT_TRUE(ImageResultFromJson(old.dump(), "old.json").labeling.unsure.empty());
    old = j;
    old["unsure_quads"][0]["corners"][2] = 8;  // only 8 detections
    try {
      ImageResultFromJson(old.dump(), "bad.json");
      FAIL() << "an unsure quad's corner out of range was accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("unsure_quads[].corners"), std::string::npos) << e.what();
    }
  }
  EXPECT_TRUE(back.corner_axes.empty());  // without multiview.max_axis_deg there are none
  EXPECT_FALSE(j.contains("corner_axes"));
  {
    // The detections' axes (multiview.max_axis_deg) round-trip; NaN is null; a wrong count or type names
    // the field.
    ImageResult a = r;
    for (int i = 0; i < 8; ++i) a.corner_axes.push_back(i == 3 ? std::nanf("") : 0.25f * i - 1);
    const nlohmann::json ja = nlohmann::json::parse(ImageResultToJson(a, "img.png", "hash", "stamp"));
    EXPECT_TRUE(ja["corner_axes"][3].is_null());
    const ImageResult ab = ImageResultFromJson(ja.dump(), "axes.json");
    ASSERT_EQ(ab.corner_axes.size(), 8u);
    for (int i = 0; i < 8; ++i) {
      if (i == 3) {
        EXPECT_TRUE(std::isnan(ab.corner_axes[i]));
      } else {
        EXPECT_NEAR(ab.corner_axes[i], a.corner_axes[i], 1e-4);
      }
    }
    nlohmann::json short_list = ja, not_a_number = ja;
    short_list["corner_axes"] = nlohmann::json::array({0.1, 0.2});
    not_a_number["corner_axes"][0] = "x";
    for (const nlohmann::json& jb : {short_list, not_a_number}) {
      try {
        ImageResultFromJson(jb.dump(), "axes.json");
        FAIL() << "bad corner_axes accepted: " << jb["corner_axes"].dump();
      } catch (const Error& e) {
        EXPECT_NE(std::string(e.what()).find("corner_axes"), std::string::npos) << e.what();
      }
    }
  }
  for (auto& q : j["quads"]) q.erase("source");
  for (const AcceptedQuad& q : ImageResultFromJson(j.dump(), "old.json").labeling.quads)
    EXPECT_EQ(q.source, QuadSource::kRead);
  j["quads"][1]["source"] = "guessed";
  try {
    ImageResultFromJson(j.dump(), "bad.json");
    FAIL() << "an unknown source was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("bad.json"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("quads[].source"), std::string::npos) << e.what();
  }
}

// Temporal tasks run as soon as the frame results they read exist (an online mode's schedule): on one
// thread with window 1, frame 0's temporal result (frames 0 and 1) is written before frame 2's images are
// read, and every frame gets one. The capture's first frame is repeated as a third.
TEST(Pipeline, TemporalTasksRunOnceTheirFramesAreDone) {
  const fs::path dir = CopyCapture("capture-three-frames");
  for (const auto& cam : fs::directory_iterator(dir / "images"))
    fs::copy_file(cam.path() / "000000.png", cam.path() / "000002.png");
  const PluginRegistry reg = BuiltPlugins();
  const Pipeline pipeline(Config({"run.overlays=none", "run.threads=1", "multiview.enabled=true",
                                  "temporal.enabled=true", "temporal.window=1"}),
                          reg);
  RunOptions ro;
  ro.out_dir = MakeTempDir("run-three-frames");
  ro.quiet = true;
  const RunSummary s = RunCapture(pipeline, OpenCapture(dir), ro);
  EXPECT_EQ(s.frames, 3);
  const auto mtime = [&](const std::string& rel) { return fs::last_write_time(ro.out_dir / rel); };
  for (int f = 0; f < 3; ++f) {
    char name[32];
    std::snprintf(name, sizeof(name), "temporal/%06d.json", f);
    ASSERT_TRUE(fs::exists(ro.out_dir / name)) << name;
    EXPECT_EQ(nlohmann::json::parse(ReadFile(ro.out_dir / name)).at("frame").get<int>(), f);
  }
  EXPECT_GT(mtime("temporal/000000.json"), mtime("frames/000001.json"));
  EXPECT_LT(mtime("temporal/000000.json"), mtime("images/cam00/000002.json"));
  EXPECT_GT(mtime("temporal/000001.json"), mtime("frames/000002.json"));
}

TEST(Pipeline, C3dRoundTripWithMoreThan255Labels) {
  InpaintResult r;
  r.num_frames = 3;
  r.num_vertices = 1487;  // the paper's medium suit
  r.xyz.resize(3 * 3 * 1487);
  r.state.resize(3 * 1487);
  for (size_t i = 0; i < r.state.size(); ++i) {
    r.state[i] =
        i % 7 == 0 ? VertexState::kMissing : (i % 11 == 0 ? VertexState::kFilled : VertexState::kObserved);
    for (int k = 0; k < 3; ++k)
      r.xyz[3 * i + k] = r.state[i] == VertexState::kMissing ? NAN : 0.25 * i + 100 * k - 7;
  }
  const fs::path p = MakeTempDir("c3d") / "t.c3d";
  WriteC3d(p, r, 30);
  const ezc3d::c3d c(p.string());
  EXPECT_EQ(c.parameters().group("POINT").parameter("UNITS").valuesAsString()[0], "mm");
  const auto names = c.pointNames();
  ASSERT_EQ(names.size(), 1487u);
  EXPECT_EQ(names[0], "C0000");
  EXPECT_EQ(names[300], "C0300");
  EXPECT_EQ(names[1486], "C1486");
  ASSERT_EQ(c.data().nbFrames(), 3u);
  for (int f = 0; f < 3; ++f) {
    for (int v = 0; v < 1487; ++v) {
      const size_t i = static_cast<size_t>(f) * 1487 + v;
      const auto& pt = c.data().frame(f).points().point(v);
      if (r.state[i] == VertexState::kMissing) {
        EXPECT_TRUE(std::isnan(pt.x()));
        EXPECT_LT(pt.residual(), 0);
      } else {
        // C3D stores 32-bit floats: exact at float precision.
        EXPECT_EQ(static_cast<float>(pt.x()), static_cast<float>(r.xyz[3 * i]));
        EXPECT_EQ(static_cast<float>(pt.z()), static_cast<float>(r.xyz[3 * i + 2]));
        EXPECT_EQ(pt.residual(), r.state[i] == VertexState::kObserved ? 0.0 : 1.0);
      }
    }
  }
}

TEST(Pipeline, BadImagesNameTheFileAndLeaveNoSummary) {
  const PluginRegistry reg = BuiltPlugins();
  const Pipeline pipeline(Config({"run.overlays=none", "run.threads=1"}), reg);
  {
    const fs::path dir = CopyCapture("corrupt");
    WriteFileAtomic(dir / "images/cam00/000000.png", "definitely not a png");
    RunOptions ro;
    ro.out_dir = MakeTempDir("out-corrupt");
    ro.quiet = true;
    const std::string m = ErrorOf([&] { RunCapture(pipeline, OpenCapture(dir), ro); });
    EXPECT_NE(m.find("images/cam00/000000.png: cannot decode image"), std::string::npos) << m;
    EXPECT_FALSE(fs::exists(ro.out_dir / "summary.json"));
    EXPECT_FALSE(fs::exists(ro.out_dir / "images/cam00/000000.json"));
  }
  {
    const fs::path dir = CopyCapture("wrongsize");
    const cv::Mat small(100, 120, CV_8UC1, cv::Scalar(0));
    cv::imwrite((dir / "images/cam00/000000.png").string(), small);
    RunOptions ro;
    ro.out_dir = MakeTempDir("out-wrongsize");
    ro.quiet = true;
    const std::string m = ErrorOf([&] { RunCapture(pipeline, OpenCapture(dir), ro); });
    EXPECT_NE(m.find("cam00/000000.png: image is 120x100 but camera model cam00 says"), std::string::npos)
        << m;
    EXPECT_FALSE(fs::exists(ro.out_dir / "summary.json"));
  }
  {
    const fs::path dir = CopyCapture("missing");
    fs::remove(dir / "images/cam03/000001.png");
    const std::string m = ErrorOf([&] { OpenCapture(dir); });
    EXPECT_NE(m.find("cam03/000001.png: missing image"), std::string::npos) << m;
  }
}

TEST(Pipeline, BadRigAndSuitNameTheFile) {
  {
    const fs::path dir = CopyCapture("nanrig");
    std::string text = ReadFile(dir / "rig/cam01.cameramodel");
    const size_t pos = text.find("'intrinsics'");
    const size_t lb = text.find('[', pos);
    text.replace(lb + 1, text.find(',', lb) - lb - 1, "nan");
    WriteFileAtomic(dir / "rig/cam01.cameramodel", text);
    const std::string m = ErrorOf([&] { OpenCapture(dir); });
    EXPECT_NE(m.find("cam01.cameramodel"), std::string::npos) << m;
  }
  {
    const fs::path dir = CopyCapture("badsuit");
    WriteFileAtomic(dir / "suit.json", R"({"format": "suitcap.suit", "version": 1, "alphabet": "AB",
      "num_corners": 4, "codes": [{"code": "AZ", "corners": [0, 1, 2, 3]}]})");
    const std::string m = ErrorOf([&] { OpenCapture(dir); });
    EXPECT_NE(m.find("suit.json: codes[0].code"), std::string::npos) << m;
  }
  EXPECT_NE(ErrorOf([&] {
              Rig::FromDirectory("/nonexistent/rig");
            }).find("/nonexistent/rig: rig directory not found"),
            std::string::npos);
}

TEST(Pipeline, ConfigErrorsNameFileBlockAndKey) {
  const PluginRegistry reg = BuiltPlugins();
  const fs::path cfg = SourceDir() / "configs/classic-shitomasi.yaml";
  std::string m = ErrorOf([&] { Pipeline(PipelineConfig::Load(cfg, {"corner_detector.plugin=sift"}), reg); });
  EXPECT_NE(m.find("classic-shitomasi.yaml: corner_detector: no corner_detector plugin named 'sift'"),
            std::string::npos)
      << m;
  m = ErrorOf([&] { Pipeline(PipelineConfig::Load(cfg, {"corner_detector.block_size=4.5"}), reg); });
  EXPECT_NE(m.find("corner_detector: plugin 'shitomasi' (corner_detector): option 'block_size'"),
            std::string::npos)
      << m;
  m = ErrorOf([&] { Pipeline(PipelineConfig::Load(cfg, {"triangulator.max_mean_reproj_px=-1"}), reg); });
  EXPECT_NE(m.find("triangulator: plugin 'ransac'"), std::string::npos) << m;
}

}  // namespace
}  // namespace suitcap::testing
