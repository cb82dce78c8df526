// The `lbs` and `laplacian` inpainters through the plugin registry (the C
// ABI, as suitcap-run uses them), on a synthetic sequence of the 16-joint
// stick actor: a smooth motion plus a breathing-like rest-frame inflation
// (a non-articulated displacement), 60 % of the vertices observed per frame.
// Observed points come back exactly; laplacian recovers the hidden ones far
// better than the articulated baseline; too few points and bad options are
// clear errors.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <numeric>
#include <random>

#include "body/test_models.h"
#include "plugin/plugin_registry.h"
#include "util/testing.h"

namespace suitcap {
namespace {

using body_testing::RandomPose;
using body_testing::StickActor;

struct Sequence {
  ActorModel model = StickActor();
  std::filesystem::path model_path;
  InpaintInput input;
  std::vector<Eigen::MatrixX3d> truth;  // K x (N x 3)

  // K frames; every vertex observed with probability `seen`; frame
  // `sparse_frame` (if >= 0) keeps only 10 points.
  Sequence(int frames, double seen, int sparse_frame, unsigned seed) {
    model_path = testing::MakeTempDir("inpaint-body") / "actor.json";
    model.WriteFile(model_path);
    std::mt19937 rng(seed);
    const ActorPose a = RandomPose(16, rng, 15, 20), b = RandomPose(16, rng, 15, 20);
    const int n = model.num_vertices();
    // Inflation direction: away from the centre of each ring of 10 vertices
    // (StickActor's layout), amplitude 4 mm, period 30 frames.
    Eigen::MatrixX3d radial(n, 3);
    for (int i = 0; i < n; i += 10) {
      const Eigen::RowVector3d c = model.rest_vertices().middleRows(i, 10).colwise().mean();
      for (int k = 0; k < 10; ++k) radial.row(i + k) = (model.rest_vertices().row(i + k) - c).normalized();
    }
    input.num_vertices = n;
    input.quads = model.quads();
    std::bernoulli_distribution see(seen);
    for (int f = 0; f < frames; ++f) {
      const double s = f / std::max(1.0, frames - 1.0);
      ActorPose p = a;
      p.root_translation_mm = (1 - s) * a.root_translation_mm + s * b.root_translation_mm;
      for (int j = 0; j < 16; ++j) p.rotations[j] = (1 - s) * a.rotations[j] + s * b.rotations[j];
      const Eigen::MatrixX3d rest =
          model.rest_vertices() + 4.0 * std::sin(2 * std::numbers::pi * f / 30.0) * radial;
      truth.push_back(Skin(model, p, rest));
      input.frame_numbers.push_back(100 + f);
      std::vector<Point3> pts;
      for (int i = 0; i < n; ++i) {
        if (!see(rng) || (f == sparse_frame && pts.size() >= 10)) continue;
        Point3 q;
        q.corner_id = i;
        q.xyz_mm = truth.back().row(i).transpose();
        pts.push_back(q);
      }
      input.points.push_back(std::move(pts));
    }
  }

  // The inflation's direction per vertex (unit, rest frame).
  Eigen::MatrixX3d Radial() const {
    const int n = model.num_vertices();
    Eigen::MatrixX3d radial(n, 3);
    for (int i = 0; i < n; i += 10) {
      const Eigen::RowVector3d c = model.rest_vertices().middleRows(i, 10).colwise().mean();
      for (int k = 0; k < 10; ++k) radial.row(i + k) = (model.rest_vertices().row(i + k) - c).normalized();
    }
    return radial;
  }

  // RMS error (mm) of the vertices in [first, last), every frame.
  double RangeRms(const InpaintResult& r, int first, int last) const {
    double s = 0;
    for (int f = 0; f < r.num_frames; ++f) {
      for (int i = first; i < last; ++i) {
        const size_t e = static_cast<size_t>(f) * r.num_vertices + i;
        s += (Eigen::Vector3d(r.xyz[3 * e], r.xyz[3 * e + 1], r.xyz[3 * e + 2]) - truth[f].row(i).transpose())
                 .squaredNorm();
      }
    }
    return std::sqrt(s / (static_cast<double>(r.num_frames) * (last - first)));
  }

  // RMS error (mm) of the filled (non-observed) vertices.
  double FilledRms(const InpaintResult& r) const {
    double s = 0;
    long long c = 0;
    for (int f = 0; f < r.num_frames; ++f) {
      for (int i = 0; i < r.num_vertices; ++i) {
        const size_t e = static_cast<size_t>(f) * r.num_vertices + i;
        if (r.state[e] != VertexState::kFilled) continue;
        s += (Eigen::Vector3d(r.xyz[3 * e], r.xyz[3 * e + 1], r.xyz[3 * e + 2]) - truth[f].row(i).transpose())
                 .squaredNorm();
        ++c;
      }
    }
    return std::sqrt(s / std::max<long long>(c, 1));
  }
};

PluginRegistry Registry() { return PluginRegistry({SUITCAP_BODY_TEST_PLUGIN_DIR}); }

void ExpectObservedExact(const Sequence& seq, const InpaintResult& r) {
  ASSERT_EQ(r.num_frames, static_cast<int>(seq.input.frame_numbers.size()));
  ASSERT_EQ(r.num_vertices, seq.model.num_vertices());
  std::vector<char> obs(r.state.size(), 0);
  for (int f = 0; f < r.num_frames; ++f) {
    for (const Point3& p : seq.input.points[f]) {
      const size_t e = static_cast<size_t>(f) * r.num_vertices + p.corner_id;
      obs[e] = 1;
      ASSERT_EQ(r.state[e], VertexState::kObserved);
      for (int c = 0; c < 3; ++c) ASSERT_EQ(r.xyz[3 * e + c], p.xyz_mm[c]);
    }
  }
  for (size_t e = 0; e < r.state.size(); ++e) {
    if (obs[e]) continue;
    ASSERT_EQ(r.state[e], VertexState::kFilled) << e;
    ASSERT_TRUE(std::isfinite(r.xyz[3 * e]) && std::isfinite(r.xyz[3 * e + 1]) &&
                std::isfinite(r.xyz[3 * e + 2]));
  }
}

TEST(BodyInpainters, AreListedWithTheirOptions) {
  const PluginRegistry reg = Registry();
  for (const char* name : {"laplacian", "lbs"}) {
    const PluginManifest& m = reg.Get(Stage::kInpainter, name);
    auto has = [&](const char* o) {
      return std::any_of(m.options.begin(), m.options.end(), [&](auto& d) { return d.name == o; });
    };
    EXPECT_TRUE(has("model") && has("huber_mm") && has("threads") && has("min_points")) << name;
    EXPECT_EQ(has("w_temporal") && has("window") && has("overlap"), std::string(name) == "laplacian") << name;
  }
}

TEST(BodyInpainters, LaplacianRecoversHiddenCornersBetterThanLbs) {
  const Sequence seq(60, 0.6, 7, 21);
  const PluginRegistry reg = Registry();
  const OptionValues opts = {{"model", seq.model_path.string()}};
  const InpaintResult lbs = reg.CreateInpainter("lbs", opts)->Inpaint(seq.input);
  const InpaintResult lap = reg.CreateInpainter("laplacian", opts)->Inpaint(seq.input);
  ExpectObservedExact(seq, lbs);
  ExpectObservedExact(seq, lap);
  const double e_lbs = seq.FilledRms(lbs), e_lap = seq.FilledRms(lap);
  std::printf(
      "[ inpaint ] stick actor, 60 frames, 60%% observed, 4 mm breathing: filled-vertex rms lbs %.3f mm, "
      "laplacian %.3f mm\n",
      e_lbs, e_lap);
  // The articulated baseline misses the inflation (4 mm amplitude: ~2.8 mm
  // rms over a period, plus the pose error it causes).
  EXPECT_GT(e_lbs, 2.0);
  // Hole filling interpolates it from the neighbours in space and time; what
  // is left is mostly the pose bias the inflation causes (0.3–0.4 mm) and
  // frame 7, whose pose is interpolated from frames 6 and 8.
  EXPECT_LT(e_lap, 0.8);
}

// Displacement modes (docs/body.md): with the inflation as the model's one
// mode, three rings of vertices hidden in every frame follow it; the
// Laplacian alone only interpolates their neighbours' displacements.
TEST(BodyInpainters, DisplacementModesFillARegionHiddenInEveryFrame) {
  Sequence seq(60, 0.8, -1, 5);
  const int first = 40, last = 70;  // three rings
  for (auto& pts : seq.input.points) {
    pts.erase(std::remove_if(pts.begin(), pts.end(),
                             [&](const Point3& p) { return p.corner_id >= first && p.corner_id < last; }),
              pts.end());
  }
  ActorModel with_modes = seq.model;
  // The inflation is 4 sin(·) along Radial(): unit-variance coefficient × 4/√2.
  with_modes.set_displacement_modes(Eigen::MatrixX3d::Zero(seq.model.num_vertices(), 3),
                                    {Eigen::MatrixX3d(4.0 / std::sqrt(2.0) * seq.Radial())});
  const std::filesystem::path path = seq.model_path.parent_path() / "actor-modes.json";
  with_modes.WriteFile(path);
  EXPECT_EQ(ActorModel::FromFile(path).modes().size(), 1u);
  const PluginRegistry reg = Registry();
  const InpaintResult plain =
      reg.CreateInpainter("laplacian", {{"model", path.string()}, {"modes", "false"}})->Inpaint(seq.input);
  const InpaintResult modes =
      reg.CreateInpainter("laplacian", {{"model", path.string()}})->Inpaint(seq.input);
  ExpectObservedExact(seq, modes);
  const double e_plain = seq.RangeRms(plain, first, last), e_modes = seq.RangeRms(modes, first, last);
  std::printf("[ inpaint ] 3 rings hidden in 60 frames: rms without modes %.3f mm, with %.3f mm\n", e_plain,
              e_modes);
  EXPECT_LT(e_modes, 0.5);
  EXPECT_LT(e_modes, 0.5 * e_plain);
  // A model's modes must match its vertices.
  EXPECT_TRUE(testing::Contains(
      testing::ErrorOf([&] { with_modes.set_displacement_modes(Eigen::MatrixX3d::Zero(3, 3), {}); }),
      "the mean must be"));
}

// A model may have more vertices than the suit has corners (mesh vertices
// added to close the rest mesh, never observed): the inpainter returns the
// first in.num_vertices model vertices, so asking for the corners gives the
// corners and asking for all gives the added ones filled too.
TEST(BodyInpainters, ModelsWithAddedMeshVertices) {
  const PluginRegistry reg = Registry();
  const Sequence seq(6, 0.6, -1, 4);
  const int n = seq.model.num_vertices();
  const int corners = n - 10;
  InpaintInput in = seq.input;
  for (auto& pts : in.points) {
    pts.erase(std::remove_if(pts.begin(), pts.end(), [&](const Point3& p) { return p.corner_id >= corners; }),
              pts.end());
  }
  const OptionValues opts = {{"model", seq.model_path.string()}};
  for (const char* name : {"laplacian", "lbs"}) {
    in.num_vertices = corners;
    const InpaintResult c = reg.CreateInpainter(name, opts)->Inpaint(in);
    EXPECT_EQ(c.num_vertices, corners) << name;
    in.num_vertices = n;
    const InpaintResult m = reg.CreateInpainter(name, opts)->Inpaint(in);
    ASSERT_EQ(m.num_vertices, n) << name;
    for (int f = 0; f < m.num_frames; ++f) {
      for (int i = corners; i < n; ++i) {
        const size_t e = static_cast<size_t>(f) * n + i;
        EXPECT_EQ(m.state[e], VertexState::kFilled);
        EXPECT_TRUE(std::isfinite(m.xyz[3 * e]));
      }
      for (int i = 0; i < corners; ++i) {  // the corners are the same in both
        EXPECT_EQ(m.xyz[3 * (static_cast<size_t>(f) * n + i)],
                  c.xyz[3 * (static_cast<size_t>(f) * corners + i)]);
      }
    }
  }
}

TEST(BodyInpainters, BadOptionsAndInputsAreClearErrors) {
  const PluginRegistry reg = Registry();
  for (const char* name : {"laplacian", "lbs"}) {
    EXPECT_TRUE(testing::Contains(testing::ErrorOf([&] { reg.CreateInpainter(name, {}); }),
                                  "option 'model': required"))
        << name;
    EXPECT_TRUE(testing::Contains(testing::ErrorOf([&] {
                                    reg.CreateInpainter(name, {{"model", "/nonexistent/actor.json"}});
                                  }),
                                  "/nonexistent/actor.json: actor model file not found"))
        << name;
  }
  const Sequence seq(5, 0.6, -1, 3);
  const OptionValues opts = {{"model", seq.model_path.string()}};
  EXPECT_TRUE(
      testing::Contains(testing::ErrorOf([&] {
                          reg.CreateInpainter("laplacian", {{"model", "x.json"}, {"spatial", "cubic"}});
                        }),
                        "'spatial': expected dirichlet or bilaplacian"));
  InpaintInput wrong = seq.input;
  wrong.num_vertices += 1;
  EXPECT_TRUE(testing::Contains(testing::ErrorOf([&] { reg.CreateInpainter("lbs", opts)->Inpaint(wrong); }),
                                "vertices but the suit has"));
  InpaintInput few = seq.input;
  for (auto& p : few.points) p.resize(std::min<size_t>(p.size(), 20));
  EXPECT_TRUE(
      testing::Contains(testing::ErrorOf([&] { reg.CreateInpainter("laplacian", opts)->Inpaint(few); }),
                        "no frame has at least min_points = 50"));
  InpaintInput bad = seq.input;
  bad.points[2][0].corner_id = 5000;
  EXPECT_TRUE(testing::Contains(testing::ErrorOf([&] { reg.CreateInpainter("lbs", opts)->Inpaint(bad); }),
                                "has corner_id 5000"));  // caught by the host side of the ABI
}

}  // namespace
}  // namespace suitcap
