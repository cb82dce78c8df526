// The `cnn` quad classifier plugin (cnn_quads.cc) through the plugin loader,
// with tiny hand-weighted TorchScript models synthesized here (torch::jit
// Module::define, saved with their suitcap.json), so every decision of the
// algorithm is known in advance: synthesize, don't store.
//
// The models read mean grey values of fixed regions of a 104 x 104 image:
//   RejectorNet: evidence for orientation o = the 16 x 16 corner patch that
//     orientation o puts at the top-left (orientation 0: TL, 1: TR, 2: BR,
//     3: BL of image (i, 0)); logit = kRejectScale * (mean - 0.5). Two
//     variants: "four" ([N, 4] from image (i, 0), suitcap.cnn.quadnets) and
//     "per-image" ([N] from the top-left patch of every image (i, o)).
//   RecogNet: head h reads the mean m_h of a 24 x 24 patch in the inner
//     square (h = 0 left, 1 right) and scores class a with
//     -kRecogScale * (m_h * (A - 1) - a)^2, so grey byte round(255 c / (A-1))
//     reads as character c with probability > 0.99.
#include <gtest/gtest.h>
#include <torch/script.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <random>

#include "plugin/plugin_registry.h"
#include "test_support.h"
#include "util/testing.h"

namespace suitcap::testing {
namespace {

namespace fs = std::filesystem;

constexpr int kSize = 104, kInner = 64, kMargin = 20;
constexpr const char* kAlphabet = "1234567ABCDEFGJKLMPQRTUVY";
constexpr double kRejectScale = 40, kRecogScale = 8;

nlohmann::json Meta(const std::string& format) {
  nlohmann::json m = {
      {"format", format}, {"version", 1}, {"size", kSize}, {"inner", kInner}, {"margin", kMargin}};
  if (format == "suitcap.recognet") m["alphabet"] = kAlphabet;
  return m;
}

fs::path Save(torch::jit::Module& m, const fs::path& path, const nlohmann::json& meta) {
  m.save(path.string(), {{"suitcap.json", meta.dump()}});
  return path;
}

fs::path Rejector(const fs::path& path, bool four, const nlohmann::json& meta = Meta("suitcap.rejector")) {
  torch::jit::Module m("Rejector");
  m.register_attribute("s", c10::FloatType::get(), kRejectScale);
  if (four) {
    m.define(R"JIT(
def forward(self, x):
    a = x[:, 0, 0:16, 0:16].mean(dim=[1, 2])
    b = x[:, 0, 0:16, 88:104].mean(dim=[1, 2])
    c = x[:, 0, 88:104, 88:104].mean(dim=[1, 2])
    d = x[:, 0, 88:104, 0:16].mean(dim=[1, 2])
    return (torch.stack([a, b, c, d], 1) - 0.5) * self.s
)JIT");
  } else {
    m.define(R"JIT(
def forward(self, x):
    return (x[:, 0, 0:16, 0:16].mean(dim=[1, 2]) - 0.5) * self.s
)JIT");
  }
  return Save(m, path, meta);
}

fs::path Recognet(const fs::path& path, int classes = 25,
                  const nlohmann::json& meta = Meta("suitcap.recognet")) {
  torch::jit::Module m("Recognet");
  m.register_attribute("k", c10::FloatType::get(), kRecogScale);
  m.register_buffer("g", torch::arange(classes, torch::kFloat32));
  m.define(R"JIT(
def forward(self, x):
    m0 = x[:, 0, 40:64, 24:48].mean(dim=[1, 2])
    m1 = x[:, 0, 40:64, 56:80].mean(dim=[1, 2])
    m = torch.stack([m0, m1], 1) * 24.0
    return -self.k * (m.unsqueeze(2) - self.g) ** 2
)JIT");
  return Save(m, path, meta);
}

// Any module with the given forward body (for wrong output shapes).
fs::path Custom(const fs::path& path, const std::string& body, const nlohmann::json& meta) {
  torch::jit::Module m("Custom");
  m.define("def forward(self, x):\n    " + body + "\n");
  return Save(m, path, meta);
}

// A designed candidate: its upright image's four corner patches (TL, TR, BR,
// BL grey) and the two code patches' grey bytes, presented so that
// orientation `upright` is the upright one.
struct Design {
  int upright;
  std::array<int, 4> corners;
  int code0, code1;
};

uint8_t CodeByte(int c) { return static_cast<uint8_t>(std::lround(255.0 * c / 24)); }

// The batch as candidate_quads lays it out: orientation o = orientation 0
// rotated counter-clockwise o times; random bytes outside the patches.
std::vector<uint8_t> Batch(const std::vector<Design>& designs, unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<uint8_t> px;
  for (const Design& d : designs) {
    cv::Mat up(kSize, kSize, CV_8UC1);
    for (int k = 0; k < kSize * kSize; ++k) up.data[k] = static_cast<uint8_t>(rng() % 256);
    const int e = kSize - 16;
    const std::array<cv::Rect, 4> patch = {cv::Rect(0, 0, 16, 16), cv::Rect(e, 0, 16, 16),
                                           cv::Rect(e, e, 16, 16), cv::Rect(0, e, 16, 16)};
    for (int k = 0; k < 4; ++k) up(patch[k]).setTo(d.corners[k]);
    up(cv::Rect(24, 40, 24, 24)).setTo(d.code0);
    up(cv::Rect(56, 40, 24, 24)).setTo(d.code1);
    // Orientation u is `up`, so orientation 0 is `up` turned clockwise u times.
    cv::Mat r0 = up.clone();
    for (int k = 0; k < d.upright; ++k) cv::rotate(r0, r0, cv::ROTATE_90_CLOCKWISE);
    for (int o = 0; o < 4; ++o) {
      cv::Mat r = r0.clone();
      for (int k = 0; k < o; ++k) cv::rotate(r, r, cv::ROTATE_90_COUNTERCLOCKWISE);
      px.insert(px.end(), r.datastart, r.dataend);
    }
  }
  return px;
}

class CnnQuads : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = MakeTempDir("cnn-quads");
    rejector_ = Rejector(dir_ / "rejector.pt", true);
    recognet_ = Recognet(dir_ / "recognet.pt");
  }
  std::unique_ptr<QuadClassifier> Make(OptionValues extra = {}, const fs::path& rejector = {},
                                       const fs::path& recognet = {}) const {
    OptionValues o = {{"rejector_model", (rejector.empty() ? rejector_ : rejector).string()},
                      {"recognet_model", (recognet.empty() ? recognet_ : recognet).string()}};
    // The designed batches below test steps 1-4 without the half-turn read
    // (tests/python/test_cnn_quads.py compares both settings with Python).
    if (std::none_of(extra.begin(), extra.end(), [](const auto& kv) { return kv.first == "half_turn"; })) {
      o.push_back({"half_turn", "false"});
    }
    o.insert(o.end(), extra.begin(), extra.end());
    return registry_.CreateQuadClassifier("cnn", o);
  }
  std::string ErrorMaking(OptionValues extra, const fs::path& rejector = {}, const fs::path& recognet = {}) {
    return ErrorOf([&] { Make(extra, rejector, recognet); });
  }
  PluginRegistry registry_{{PluginDir()}};
  fs::path dir_, rejector_, recognet_;
};

TEST_F(CnnQuads, SameNameAsTheCornerDetectorForAnotherStage) {
  EXPECT_EQ(registry_.Get(Stage::kQuadClassifier, "cnn").library.filename(), "suitcap_cnn_quads.so");
  EXPECT_EQ(registry_.Get(Stage::kCornerDetector, "cnn").library.filename(), "suitcap_cnn.so");
  EXPECT_NO_THROW(Make());
}

TEST_F(CnnQuads, OptionsAreValidatedWithTheirName) {
  EXPECT_TRUE(Contains(ErrorMaking({{"min_uprite", "0.5"}}), "option 'min_uprite': unknown option"));
  EXPECT_TRUE(Contains(ErrorMaking({{"min_upright", "1.5"}}), "'min_upright': must be in [0, 1]"));
  EXPECT_TRUE(Contains(ErrorMaking({{"max_other", "0"}}), "'max_other': must be in (0, 1]"));
  EXPECT_TRUE(Contains(ErrorMaking({{"max_flipped", "1.5"}}), "'max_flipped': must be in (0, 1]"));
  EXPECT_TRUE(Contains(ErrorMaking({{"half_turn", "maybe"}}), "half_turn"));
  EXPECT_TRUE(Contains(ErrorMaking({{"min_code_confidence", "-0.1"}}), "'min_code_confidence'"));
  EXPECT_TRUE(Contains(ErrorMaking({{"batch", "0"}}), "'batch': must be in [1, 65536]"));
  EXPECT_TRUE(Contains(ErrorMaking({{"threads", "-1"}}), "'threads': must be >= 0"));
  EXPECT_TRUE(
      Contains(ErrorMaking({{"rejector_sha256", "abc"}}), "'rejector_sha256': must be 64 hex digits"));
  EXPECT_TRUE(
      Contains(ErrorMaking({{"recognet_sha256", "abc"}}), "'recognet_sha256': must be 64 hex digits"));
  EXPECT_TRUE(Contains(ErrorMaking({{"rectified_inner", "4"}}), "'rectified_inner'"));
  EXPECT_TRUE(Contains(ErrorMaking({{"batch", "many"}}), "option 'batch': expected an integer, got 'many'"));
}

TEST_F(CnnQuads, MissingModelFileIsNamed) {
  const fs::path ghost = dir_ / "ghost.pt";
  std::string m = ErrorMaking({}, ghost);
  EXPECT_TRUE(Contains(m, "rejector_model '" + ghost.string() + "': file not found"));
  m = ErrorMaking({}, {}, ghost);
  EXPECT_TRUE(Contains(m, "recognet_model '" + ghost.string() + "': file not found"));
  // The default is the shipped model next to the plugin library.
  if (fs::exists(PluginDir().parent_path() / "models" / "rejector.pt"))
    GTEST_SKIP() << "shipped models present";
  m = ErrorOf([&] { registry_.CreateQuadClassifier("cnn", {}); });
  EXPECT_TRUE(Contains(m, "rejector_model '")) << m;
  EXPECT_TRUE(Contains(m, "models/rejector.pt': file not found")) << m;
}

TEST_F(CnnQuads, Sha256IsChecked) {
  std::string m = ErrorMaking({{"rejector_sha256", std::string(64, '0')}});
  EXPECT_TRUE(Contains(m, "rejector_model '" + rejector_.string() + "': SHA-256 "));
  EXPECT_TRUE(Contains(m, "does not match the pinned " + std::string(64, '0')));
  m = ErrorMaking({{"recognet_sha256", std::string(64, 'f')}});
  EXPECT_TRUE(Contains(m, "recognet_model '" + recognet_.string() + "': SHA-256 "));
}

TEST_F(CnnQuads, SignatureFieldsAreCheckedAndNamed) {
  // A RecogNet file where the RejectorNet goes (and vice versa).
  std::string m = ErrorMaking({}, recognet_);
  EXPECT_TRUE(Contains(m, "rejector_model '" + recognet_.string() + "': suitcap.json field 'format'"));
  EXPECT_TRUE(Contains(m, "expected \"suitcap.rejector\""));
  m = ErrorMaking({}, {}, rejector_);
  EXPECT_TRUE(Contains(m, "recognet_model '" + rejector_.string() + "': suitcap.json field 'format'"));

  nlohmann::json meta = Meta("suitcap.rejector");
  meta["size"] = 96;
  fs::path f = Rejector(dir_ / "size96.pt", true, meta);
  EXPECT_TRUE(
      Contains(ErrorMaking({}, f), "'" + f.string() + "': suitcap.json field 'size' is 96, expected 104"));
  meta = Meta("suitcap.rejector");
  meta["version"] = 2;
  f = Rejector(dir_ / "v2.pt", true, meta);
  EXPECT_TRUE(Contains(ErrorMaking({}, f), "field 'version' is 2, expected 1"));
  meta = Meta("suitcap.rejector");
  meta.erase("margin");
  f = Rejector(dir_ / "nomargin.pt", true, meta);
  EXPECT_TRUE(Contains(ErrorMaking({}, f), "field 'margin' is missing"));
  // The options' layout must be the file's.
  EXPECT_TRUE(Contains(ErrorMaking({{"rectified_inner", "60"}, {"rectified_margin", "22"}}),
                       "field 'inner' is 64, expected 60 (option rectified_inner)"));

  meta = Meta("suitcap.recognet");
  meta.erase("alphabet");
  f = Recognet(dir_ / "noalphabet.pt", 25, meta);
  EXPECT_TRUE(Contains(ErrorMaking({}, {}, f), "'" + f.string() + "': suitcap.json field 'alphabet'"));
  meta = Meta("suitcap.recognet");
  meta["alphabet"] = "1234567ABCDEFGJKLMPQRTUV1";
  f = Recognet(dir_ / "repeat.pt", 25, meta);
  EXPECT_TRUE(Contains(ErrorMaking({}, {}, f), "field 'alphabet' repeats '1'"));
  // 24 classes against a 25-character alphabet.
  f = Recognet(dir_ / "24.pt", 24);
  EXPECT_TRUE(Contains(ErrorMaking({}, {}, f), "field 'alphabet' has 25 characters"));

  // No signature at all, and not TorchScript.
  torch::jit::Module plain("Plain");
  plain.define("def forward(self, x):\n    return x\n");
  plain.save((dir_ / "plain.pt").string());
  EXPECT_TRUE(Contains(ErrorMaking({}, dir_ / "plain.pt"), "no suitcap.json signature"));
  std::ofstream(dir_ / "junk.pt") << "not a model";
  EXPECT_TRUE(Contains(ErrorMaking({}, dir_ / "junk.pt"), "not a TorchScript model"));
}

TEST_F(CnnQuads, DryRunChecksOutputShapes) {
  fs::path f = Custom(dir_ / "r3.pt", "return x.mean(dim=[1, 2]).sum(1, keepdim=True).repeat(1, 3)",
                      Meta("suitcap.rejector"));
  std::string m = ErrorMaking({}, f);
  EXPECT_TRUE(Contains(m, "rejector_model '" + f.string() + "': dry run output is Float [2, 3]")) << m;
  f = Custom(dir_ / "g.pt", "return x.mean(dim=[1, 2, 3])", Meta("suitcap.recognet"));
  m = ErrorMaking({}, {}, f);
  EXPECT_TRUE(Contains(m, "recognet_model '" + f.string() + "': dry run output is Float [2]")) << m;
  f = Custom(dir_ / "t.pt", "return (x, x)", Meta("suitcap.rejector"));
  EXPECT_TRUE(Contains(ErrorMaking({}, f), "forward must return one tensor"));
}

TEST_F(CnnQuads, EmptyBatchAndWrongImageSize) {
  auto cls = Make();
  EXPECT_TRUE(cls->Classify(QuadBatchView{0, kSize, nullptr}).empty());
  std::vector<uint8_t> px(4 * 96 * 96, 0);
  EXPECT_TRUE(Contains(ErrorOf([&] {
                         cls->Classify(QuadBatchView{1, 96, px.data()});
                       }),
                       "batch images are 96 px but options say 104"));
}

// Every branch of steps 2 and 4, with the answer known from the design.
const std::vector<Design>& Designs() {
  static const std::vector<Design> d = {
      {0, {255, 0, 0, 0}, CodeByte(0), CodeByte(7)},       // accepted: "1A"
      {1, {255, 0, 0, 0}, CodeByte(24), CodeByte(3)},      // accepted: "Y4"
      {2, {255, 255, 0, 0}, CodeByte(1), CodeByte(2)},     // two upright orientations: rejected
      {3, {100, 0, 0, 0}, CodeByte(1), CodeByte(2)},       // weak upright (p ~ 0.01): rejected
      {3, {230, 0, 0, 0}, CodeByte(10), CodeByte(11)},     // accepted, p ~ 1 - 1e-7: "DE"
      {0, {0, 0, 0, 0}, CodeByte(5), CodeByte(5)},         // nothing upright: rejected
      {1, {255, 0, 0, 0}, CodeByte(5), CodeByte(5) + 5},   // second character between 6 and 7: rejected
      {2, {255, 0, 120, 0}, CodeByte(17), CodeByte(21)},   // other p ~ 0.23 < max_other: "MT"
      {3, {255, 0, 0, 0}, CodeByte(5) + 5, CodeByte(20)},  // first character unsure: rejected
  };
  return d;
}

TEST_F(CnnQuads, DesignedBatchBothRejectorSignatures) {
  const std::vector<Design>& d = Designs();
  const std::vector<uint8_t> px = Batch(d, 1);
  const QuadBatchView view{static_cast<int>(d.size()), kSize, px.data()};
  const auto four = Make()->Classify(view);
  // Candidates 2, 3 and 5 fail step 2, 6 and 8 step 4.
  const std::vector<std::tuple<int, int, std::string>> want = {
      {0, 0, "1A"}, {1, 1, "Y4"}, {4, 3, "DE"}, {7, 2, "MT"}};
  ASSERT_EQ(four.size(), want.size());
  for (size_t k = 0; k < want.size(); ++k) {
    EXPECT_EQ(four[k].candidate, std::get<0>(want[k]));
    EXPECT_EQ(four[k].orientation, std::get<1>(want[k]));
    EXPECT_EQ(four[k].code, std::get<2>(want[k]));
    // p ~ 1 - 1e-7 times the weaker character's probability, > 0.998 here.
    EXPECT_GT(four[k].confidence, 0.99);
    EXPECT_LE(four[k].confidence, 1.0);
  }
  const fs::path per_image = Rejector(dir_ / "per-image.pt", false);
  const auto one = Make({}, per_image)->Classify(view);
  ASSERT_EQ(one.size(), four.size());
  for (size_t k = 0; k < one.size(); ++k) {
    EXPECT_EQ(one[k].candidate, four[k].candidate);
    EXPECT_EQ(one[k].orientation, four[k].orientation);
    EXPECT_EQ(one[k].code, four[k].code);
    // The same means, summed in another order (float32).
    EXPECT_NEAR(one[k].confidence, four[k].confidence, 1e-6);
  }
}

TEST_F(CnnQuads, ChunkingChangesNothing) {
  std::vector<Design> d;
  for (int rep = 0; rep < 5; ++rep) d.insert(d.end(), Designs().begin(), Designs().end());
  const std::vector<uint8_t> px = Batch(d, 2);
  const QuadBatchView view{static_cast<int>(d.size()), kSize, px.data()};
  const auto whole = Make()->Classify(view);
  EXPECT_EQ(whole.size(), 20u);
  for (const char* b : {"1", "3", "8"}) {
    const auto chunked = Make({{"batch", b}})->Classify(view);
    ASSERT_EQ(chunked.size(), whole.size()) << b;
    for (size_t k = 0; k < whole.size(); ++k) {
      EXPECT_EQ(chunked[k].candidate, whole[k].candidate);
      EXPECT_EQ(chunked[k].orientation, whole[k].orientation);
      EXPECT_EQ(chunked[k].code, whole[k].code);
      EXPECT_EQ(chunked[k].confidence, whole[k].confidence);
    }
  }
}

TEST_F(CnnQuads, ThresholdsMoveTheDecisions) {
  const std::vector<Design>& d = Designs();
  const std::vector<uint8_t> px = Batch(d, 3);
  const QuadBatchView view{static_cast<int>(d.size()), kSize, px.data()};
  // max_other below candidate 7's 0.23 rejects it.
  auto r = Make({{"max_other", "0.1"}})->Classify(view);
  ASSERT_EQ(r.size(), 3u);
  EXPECT_EQ(r[2].candidate, 4);  // 7 is gone
  // With no thresholds but max_other everything passes except the ambiguous
  // candidate 2 (candidate 5's four equal p: o* = 0, the lowest).
  r = Make({{"min_upright", "0"}, {"min_code_confidence", "0"}})->Classify(view);
  std::vector<int> got;
  for (const auto& q : r) got.push_back(q.candidate);
  EXPECT_EQ(got, (std::vector<int>{0, 1, 3, 4, 5, 6, 7, 8}));
  EXPECT_EQ(r[4].orientation, 0);
  // min_code_confidence 1 keeps nothing (no softmax reaches exactly 1 here).
  EXPECT_TRUE(Make({{"min_code_confidence", "1"}})->Classify(view).empty());
}

}  // namespace
}  // namespace suitcap::testing
