// Conformance kits, one per stage interface, run against every plugin of that
// stage found in the build (Ceres manifold_test_utils.h style): each plugin —
// ours or a user's — must meet the same invariants and accuracy bounds on the
// same seeded studio capture. A new plugin joins by being built; a CNN plugin
// later gets the same suites.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <set>
#include <thread>

#include "quads/candidate_quads.h"
#include "test_support.h"

namespace suitcap::testing {
namespace {

std::vector<std::string> PluginsOf(Stage stage) { return PluginRegistry({PluginDir()}).Names(stage); }

struct MatchStats {
  int visible = 0, matched = 0, false_pos = 0;
  std::vector<double> errors;
};

// One-to-one greedy matching of detections to visible truth within radius.
MatchStats Match(const std::vector<Corner>& det, const ImageTruth& truth, double radius) {
  MatchStats s;
  std::vector<Eigen::Vector2d> vis;
  for (const auto& c : truth.corners)
    if (c.visible) vis.push_back(c.xy);
  s.visible = static_cast<int>(vis.size());
  std::vector<std::tuple<double, int, int>> pairs;
  for (size_t i = 0; i < det.size(); ++i)
    for (size_t j = 0; j < vis.size(); ++j) {
      const double d = (Eigen::Vector2d(det[i].x, det[i].y) - vis[j]).norm();
      if (d < radius) pairs.emplace_back(d, static_cast<int>(i), static_cast<int>(j));
    }
  std::sort(pairs.begin(), pairs.end());
  std::vector<bool> used_d(det.size()), used_t(vis.size());
  for (auto [d, i, j] : pairs) {
    if (used_d[i] || used_t[j]) continue;
    used_d[i] = used_t[j] = true;
    s.errors.push_back(d);
  }
  s.matched = static_cast<int>(s.errors.size());
  s.false_pos = static_cast<int>(det.size()) - s.matched;
  return s;
}

// ---------------------------------------------------------------- corners --
class CornerDetectorConformance : public ::testing::TestWithParam<std::string> {
 protected:
  std::unique_ptr<CornerDetector> Make() { return registry_.CreateCornerDetector(GetParam(), {}); }
  PluginRegistry registry_{{PluginDir()}};
};

TEST_P(CornerDetectorConformance, FlatImageHasNoCorners) {
  const cv::Mat flat(240, 320, CV_8UC1, cv::Scalar(128));
  EXPECT_TRUE(Make()->Detect(flat).empty());
}

// Accuracy on the studio capture: every visible suit corner found within
// 1.5 px (the paper's matching radius), localisation well below a pixel.
// Bounds: the classic detectors' measured recall is 1.000 and mean error
// 0.21 px here (cornerSubPix); 0.99 / 0.35 px leave room for noise seeds.
TEST_P(CornerDetectorConformance, FindsSuitCornersOnStudioCapture) {
  auto det = Make();
  const Rig rig = CaptureRig();
  MatchStats all;
  for (size_t k = 0; k < rig.size(); ++k) {
    const cv::Mat img = ReadCaptureImage(rig[k].name(), 0);
    ASSERT_FALSE(img.empty());
    const MatchStats s = Match(det->Detect(img), ReadImageTruth(rig[k].name(), 0), 1.5);
    all.visible += s.visible;
    all.matched += s.matched;
    all.errors.insert(all.errors.end(), s.errors.begin(), s.errors.end());
  }
  ASSERT_GT(all.visible, 300);
  const double recall = static_cast<double>(all.matched) / all.visible;
  double mean = 0;
  for (double e : all.errors) mean += e / all.errors.size();
  std::sort(all.errors.begin(), all.errors.end());
  const double p99 = all.errors[static_cast<size_t>(0.99 * (all.errors.size() - 1))];
  RecordProperty("recall", std::to_string(recall));
  RecordProperty("mean_error_px", std::to_string(mean));
  EXPECT_GE(recall, 0.99) << GetParam();
  EXPECT_LE(mean, 0.35) << GetParam();
  EXPECT_LE(p99, 1.0) << GetParam();
}

TEST_P(CornerDetectorConformance, ClusteredInBoundsFiniteAndDeterministic) {
  auto det = Make();
  const cv::Mat img = ReadCaptureImage("cam00", 0);
  const auto a = det->Detect(img);
  const auto b = det->Detect(img);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].x, b[i].x);
    EXPECT_EQ(a[i].y, b[i].y);
    ASSERT_TRUE(std::isfinite(a[i].x) && std::isfinite(a[i].y) && std::isfinite(a[i].score));
    EXPECT_GE(a[i].x, 0);
    EXPECT_GE(a[i].y, 0);
    EXPECT_LE(a[i].x, img.cols - 1);
    EXPECT_LE(a[i].y, img.rows - 1);
  }
  // Paper A.1: no two detections closer than 3 px.
  for (size_t i = 0; i < a.size(); ++i)
    for (size_t j = i + 1; j < a.size(); ++j)
      ASSERT_GE(std::hypot(a[i].x - a[j].x, a[i].y - a[j].y), 3.0 - 1e-9);
}

TEST_P(CornerDetectorConformance, NonContinuousViewGivesSameCornersAsCopy) {
  auto det = Make();
  const cv::Mat img = ReadCaptureImage("cam01", 0);
  const cv::Rect roi(img.cols / 4, img.rows / 4, img.cols / 2, img.rows / 2);
  const cv::Mat view = img(roi);
  ASSERT_FALSE(view.isContinuous());
  const auto a = det->Detect(view);
  const auto b = det->Detect(view.clone());
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_EQ(a[i].x, b[i].x);
}

TEST_P(CornerDetectorConformance, InstancesRunConcurrently) {
  const cv::Mat img = ReadCaptureImage("cam02", 0);
  const size_t expected = Make()->Detect(img).size();
  std::vector<size_t> got(3);
  std::vector<std::thread> threads;
  for (int t = 0; t < 3; ++t) {
    threads.emplace_back([&, t] { got[t] = Make()->Detect(img).size(); });
  }
  for (auto& th : threads) th.join();
  for (size_t g : got) EXPECT_EQ(g, expected);
}

INSTANTIATE_TEST_SUITE_P(AllPlugins, CornerDetectorConformance,
                         ::testing::ValuesIn(PluginsOf(Stage::kCornerDetector)));

// ------------------------------------------------------------------ quads --
class QuadClassifierConformance : public ::testing::TestWithParam<std::string> {
 protected:
  // The `cnn` quad classifier's defaults are its shipped models
  // (models/quadnets/, copied next to the plugins); a build made before they
  // exist has none to test.
  void SetUp() override {
    const auto models = PluginDir().parent_path() / "models";
    if (GetParam() == "cnn" && !(std::filesystem::exists(models / "rejector.pt") &&
                                 std::filesystem::exists(models / "recognet.pt"))) {
      GTEST_SKIP() << "no shipped RejectorNet / RecogNet in " << models;
    }
  }
  std::unique_ptr<QuadClassifier> Make() { return registry_.CreateQuadClassifier(GetParam(), {}); }
  PluginRegistry registry_{{PluginDir()}};
};

TEST_P(QuadClassifierConformance, EmptyAndBlankBatchesAcceptNothing) {
  auto cls = Make();
  EXPECT_TRUE(cls->Classify(QuadBatchView{0, 104, nullptr}).empty());
  // Black, white and noise quads carry no code.
  std::vector<uint8_t> px(3 * 4 * 104 * 104);
  std::mt19937 rng(3);
  for (size_t i = 0; i < px.size(); ++i) {
    const size_t cand = i / (4 * 104 * 104);
    px[i] = cand == 0 ? 0 : cand == 1 ? 255 : static_cast<uint8_t>(rng() % 256);
  }
  EXPECT_TRUE(cls->Classify(QuadBatchView{3, 104, px.data()}).empty());
}

// The truth squares of the studio capture, rectified by the run-time
// generator from their exact corners: a classifier may reject (conservative)
// but should almost never accept a wrong code or orientation. Bounds: at most
// 1% of accepted quads wrong (the paper's RecogNet is 99.9% right; Tesseract
// measured 0-0.3% here, its misreads are upside-down pairs such as ER/Y3,
// which the labeling redundancy check and the triangulator's outlier filter
// remove downstream), and at least half read (Tesseract reads ~70%).
TEST_P(QuadClassifierConformance, NeverMisreadsTruthSquares) {
  auto cls = Make();
  const Rig rig = CaptureRig();
  CandidateQuadOptions opts;
  int total = 0, accepted = 0, wrong = 0;
  for (size_t k = 0; k < rig.size(); ++k) {
    const cv::Mat img = ReadCaptureImage(rig[k].name(), 0);
    const ImageTruth t = ReadImageTruth(rig[k].name(), 0);
    std::map<int, Eigen::Vector2d> xy;
    for (const auto& c : t.corners) xy[c.id] = c.xy;
    std::vector<std::string> codes;
    std::vector<uint8_t> px;
    int n = 0;
    for (const auto& s : t.squares) {
      if (!s.fully_visible) continue;
      // Present it starting from a rotated corner so orientation matters.
      const int rot = n % 4;
      std::array<cv::Point2d, 4> q;
      for (int i = 0; i < 4; ++i) {
        const auto& p = xy.at(s.corners[(i + rot) % 4]);
        q[i] = cv::Point2d(p.x(), p.y());
      }
      const cv::Mat r0 = RectifyQuad(img, q, opts);
      for (int o = 0; o < 4; ++o) {
        cv::Mat r;
        if (o == 0) r = r0;
        if (o == 1) cv::rotate(r0, r, cv::ROTATE_90_COUNTERCLOCKWISE);
        if (o == 2) cv::rotate(r0, r, cv::ROTATE_180);
        if (o == 3) cv::rotate(r0, r, cv::ROTATE_90_CLOCKWISE);
        px.insert(px.end(), r.datastart, r.dataend);
      }
      codes.push_back(s.code + std::to_string((4 - rot) % 4));
      ++n;
    }
    const auto results = cls->Classify(QuadBatchView{n, 104, px.data()});
    total += n;
    for (const QuadResult& r : results) {
      ++accepted;
      ASSERT_GE(r.candidate, 0);
      ASSERT_LT(r.candidate, n);
      EXPECT_GE(r.confidence, 0.0);
      EXPECT_LE(r.confidence, 1.0);
      const std::string expect = codes[r.candidate];
      if (r.code + std::to_string(r.orientation) != expect) ++wrong;
    }
  }
  RecordProperty("recall", std::to_string(static_cast<double>(accepted) / total));
  RecordProperty("wrong", std::to_string(wrong));
  EXPECT_GT(total, 150);
  EXPECT_LE(wrong, 0.01 * accepted) << GetParam();
  // Acceptance floor (the test must not pass by rejecting everything). The
  // fixture is the analytic `synth patch` scene, outside the studio images
  // the shipped CNNs were trained on; they stay conservative there: measured
  // 0.19 accepted with 0 wrong (docs/cnn.md). Tesseract: >= 0.5.
  const double floor = GetParam() == "cnn" ? 0.15 : 0.5;
  EXPECT_GE(static_cast<double>(accepted) / total, floor) << GetParam();
}

INSTANTIATE_TEST_SUITE_P(AllPlugins, QuadClassifierConformance,
                         ::testing::ValuesIn(PluginsOf(Stage::kQuadClassifier)));

// ----------------------------------------------------------- triangulation --
class TriangulatorConformance : public ::testing::TestWithParam<std::string> {
 protected:
  std::unique_ptr<Triangulator> Make() { return registry_.CreateTriangulator(GetParam(), {}); }
  // Observations of the capture's truth points, optionally noisy.
  std::vector<Observation> Observe(double noise_px, unsigned seed) {
    const Rig rig = CaptureRig();
    std::mt19937 rng(seed);
    std::normal_distribution<double> n(0, noise_px);
    std::vector<Observation> obs;
    for (const auto& [id, x] : ReadFrameTruth(0)) {
      for (size_t k = 0; k < rig.size(); ++k) {
        Eigen::Vector2d q;
        if (!rig[k].Project(x, &q)) continue;
        obs.push_back({id, static_cast<int>(k), q + Eigen::Vector2d(n(rng), n(rng))});
      }
    }
    return obs;
  }
  PluginRegistry registry_{{PluginDir()}};
};

TEST_P(TriangulatorConformance, ExactOnNoiseFreeObservations) {
  const auto truth = ReadFrameTruth(0);
  const auto pts = Make()->Triangulate(CaptureRig(), Observe(0, 1));
  ASSERT_EQ(pts.size(), truth.size());
  for (const Point3& p : pts) {
    EXPECT_LT((p.xyz_mm - truth.at(p.corner_id)).norm(), 1e-6);
    EXPECT_EQ(p.cameras.size(), p.residuals_px.size());
    EXPECT_LT(p.mean_reproj_px, 1e-6);
  }
}

// 0.2 px noise, 4 cameras ~1.3 m away: the point error is ~0.1-0.3 mm.
TEST_P(TriangulatorConformance, AccurateUnderPixelNoise) {
  const auto truth = ReadFrameTruth(0);
  const auto pts = Make()->Triangulate(CaptureRig(), Observe(0.2, 2));
  ASSERT_GT(pts.size(), truth.size() * 9 / 10);
  double mean = 0;
  for (const Point3& p : pts) mean += (p.xyz_mm - truth.at(p.corner_id)).norm() / pts.size();
  EXPECT_LT(mean, 0.5) << GetParam();
}

TEST_P(TriangulatorConformance, RejectsBadInput) {
  auto tri = Make();
  const Rig rig = CaptureRig();
  EXPECT_THROW(tri->Triangulate(rig, {{1, 99, Eigen::Vector2d(1, 1)}, {1, 0, Eigen::Vector2d(1, 1)}}), Error);
  EXPECT_THROW(tri->Triangulate(rig, {{1, 0, Eigen::Vector2d(NAN, 1)}, {1, 1, Eigen::Vector2d(1, 1)}}),
               Error);
  EXPECT_TRUE(tri->Triangulate(rig, {{1, 0, Eigen::Vector2d(100, 100)}}).empty());  // one camera
}

INSTANTIATE_TEST_SUITE_P(AllPlugins, TriangulatorConformance,
                         ::testing::ValuesIn(PluginsOf(Stage::kTriangulator)));

// The paper's RANSAC-type filter: a camera that mislabeled a corner (its
// observation belongs to another corner) is flagged and the point stays put.
TEST(RansacTriangulator, RejectsMislabeledCamera) {
  PluginRegistry reg({PluginDir()});
  auto tri = reg.CreateTriangulator("ransac", {});
  const Rig rig = CaptureRig();
  const auto truth = ReadFrameTruth(0);
  auto it = truth.begin();
  const auto [id, x] = *it++;
  const Eigen::Vector3d other = std::next(it, 20)->second;
  std::vector<Observation> obs;
  for (size_t k = 0; k < rig.size(); ++k) {
    Eigen::Vector2d q;
    rig[k].Project(k == 2 ? other : x, &q);
    obs.push_back({id, static_cast<int>(k), q});
  }
  const auto pts = tri->Triangulate(rig, obs);
  ASSERT_EQ(pts.size(), 1u);
  EXPECT_EQ(pts[0].rejected_cameras, std::vector<int>{2});
  EXPECT_LT((pts[0].xyz_mm - x).norm(), 1e-6);
  // The baseline has no filter: the same input pulls its point away.
  auto dlt = reg.CreateTriangulator("dlt", {});
  const auto base = dlt->Triangulate(rig, obs);
  ASSERT_EQ(base.size(), 1u);
  EXPECT_GT((base[0].xyz_mm - x).norm(), 5.0);
}

// ------------------------------------------------------------- inpainting --
class InpainterConformance : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    // The body-model inpainters need an actor model file (option `model`):
    // plugins/inpaint_body/inpaint_body_test.cc covers them with one.
    PluginRegistry reg({PluginDir()});
    const auto& o = reg.Get(Stage::kInpainter, GetParam()).options;
    if (std::any_of(o.begin(), o.end(),
                    [](const OptionDesc& d) { return d.name == "model" && d.default_value.empty(); })) {
      GTEST_SKIP() << "needs an actor model: covered by inpaint_body_test";
    }
  }
};

TEST_P(InpainterConformance, KeepsObservedPointsAndShapes) {
  PluginRegistry reg({PluginDir()});
  auto inp = reg.CreateInpainter(GetParam(), {});
  InpaintInput in;
  in.num_vertices = 5;
  in.frame_numbers = {10, 11, 12};
  in.points.resize(3);
  in.points[0].push_back({1, Eigen::Vector3d(1, 2, 3), 0.1, {0, 1}, {0.1, 0.1}, {}});
  in.points[2].push_back({4, Eigen::Vector3d(4, 5, 6), 0.2, {0, 1}, {0.2, 0.2}, {}});
  in.quads = {{0, 1, 2, 3}};
  const InpaintResult r = inp->Inpaint(in);
  ASSERT_EQ(r.num_frames, 3);
  ASSERT_EQ(r.num_vertices, 5);
  ASSERT_EQ(r.xyz.size(), 45u);
  EXPECT_EQ(r.state[0 * 5 + 1], VertexState::kObserved);
  EXPECT_EQ(r.state[2 * 5 + 4], VertexState::kObserved);
  EXPECT_DOUBLE_EQ(r.xyz[3 * (2 * 5 + 4) + 2], 6.0);
  for (size_t i = 0; i < r.state.size(); ++i) {
    if (r.state[i] == VertexState::kMissing) {
      EXPECT_TRUE(std::isnan(r.xyz[3 * i]));
    } else {
      EXPECT_TRUE(std::isfinite(r.xyz[3 * i]));
    }
  }
}

TEST_P(InpainterConformance, RejectsOutOfRangeIds) {
  PluginRegistry reg({PluginDir()});
  auto inp = reg.CreateInpainter(GetParam(), {});
  InpaintInput in;
  in.num_vertices = 2;
  in.frame_numbers = {0};
  in.points.resize(1);
  in.points[0].push_back({7, Eigen::Vector3d(1, 2, 3), 0.1, {0, 1}, {0.1, 0.1}, {}});
  EXPECT_THROW(inp->Inpaint(in), Error);
}

INSTANTIATE_TEST_SUITE_P(AllPlugins, InpainterConformance, ::testing::ValuesIn(PluginsOf(Stage::kInpainter)));

}  // namespace
}  // namespace suitcap::testing
