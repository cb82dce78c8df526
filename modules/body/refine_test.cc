// Model refinement (paper eq. 5–7) on seeded synthetic sequences of the
// 16-joint stick actor: a true model is posed in random-ish poses, its
// skinned vertices observed with 0.5 mm noise per coordinate and 20–40 % of
// the vertices hidden per frame; the initial model is the truth with joints
// moved 15–25 mm, rest vertices moved by N(0, 3 mm) and a quarter of every
// weight shifted to the neighbouring joint. Checked: the held-out fit error
// (poses refit with the model fixed) falls to near the noise, L_A never
// increases (per step and per round), the weights stay on the simplex, the
// joints approach the truth, mislabels are counted as outliers, g has known
// values on a flat grid, and bad inputs and options throw.
#include "body/refine.h"

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <random>

#include "body/test_models.h"
#include "util/testing.h"

namespace suitcap {
namespace {

using body_testing::MakeGrid;
using body_testing::RandomPose;
using body_testing::StickActor;
using SparseW = Eigen::SparseMatrix<double, Eigen::RowMajor>;

constexpr double kNoise = 0.5;  // mm per coordinate: 0.87 mm 3-D RMS

// Frames of `truth` in random poses, 20–40 % of the vertices hidden per
// frame; `mislabels` points per frame moved 100–200 mm.
std::vector<RefineFrame> Sequence(const ActorModel& truth, int frames, std::mt19937& rng, int mislabels = 0) {
  std::vector<RefineFrame> out;
  std::normal_distribution<double> noise(0, kNoise);
  std::uniform_real_distribution<double> hidden(0.2, 0.4), far(100, 200);
  for (int k = 0; k < frames; ++k) {
    const ActorPose pose = RandomPose(truth.num_joints(), rng, 20, 30);
    const Eigen::MatrixX3d v = Skin(truth, pose);
    std::vector<int> ids(truth.num_vertices());
    std::iota(ids.begin(), ids.end(), 0);
    std::shuffle(ids.begin(), ids.end(), rng);
    ids.resize(static_cast<size_t>((1 - hidden(rng)) * ids.size()));
    std::sort(ids.begin(), ids.end());
    RefineFrame f;
    f.vertices = ids;
    f.points.resize(ids.size(), 3);
    for (size_t r = 0; r < ids.size(); ++r)
      f.points.row(r) = v.row(ids[r]) + Eigen::RowVector3d(noise(rng), noise(rng), noise(rng));
    for (int m = 0; m < mislabels; ++m) {
      const Eigen::RowVector3d dir = Eigen::RowVector3d(noise(rng), noise(rng), noise(rng)).normalized();
      f.points.row(m * 7 % ids.size()) += far(rng) * dir;
    }
    out.push_back(std::move(f));
  }
  return out;
}

// The truth perturbed as described at the top.
ActorModel Perturb(const ActorModel& truth, std::mt19937& rng) {
  std::normal_distribution<double> g(0, 1);
  std::uniform_real_distribution<double> len(15, 25);
  std::vector<ActorJoint> joints = truth.joints();
  for (ActorJoint& j : joints) j.rest_mm += len(rng) * Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized();
  Eigen::MatrixX3d v = truth.rest_vertices();
  for (int i = 0; i < v.rows(); ++i) v.row(i) += 3.0 * Eigen::RowVector3d(g(rng), g(rng), g(rng));
  // A quarter of each influence goes to its joint's parent (the root's to
  // its first child).
  const int m = truth.num_joints();
  std::vector<int> neighbour(m, -1);
  for (int j = 0; j < m; ++j) {
    neighbour[j] = truth.joints()[j].parent;
    if (neighbour[j] < 0)
      for (int c = 0; c < m && neighbour[j] < 0; ++c)
        if (truth.joints()[c].parent == j) neighbour[j] = c;
  }
  Eigen::MatrixXd w = Eigen::MatrixXd(truth.weights());
  Eigen::MatrixXd w0 = 0.75 * w;
  for (int i = 0; i < w.rows(); ++i)
    for (int j = 0; j < m; ++j) w0(i, neighbour[j]) += 0.25 * w(i, j);
  SparseW sw = w0.sparseView();
  return ActorModel(v, joints, sw, truth.quads(), {}, "perturbed stick actor");
}

// RMS over all points of frames fitted with `model` fixed (rigid start, then
// a second fit warm-started from the first).
double HeldOutRms(const ActorModel& model, const std::vector<RefineFrame>& frames) {
  double s = 0;
  int n = 0;
  for (const RefineFrame& f : frames) {
    PoseFitResult r = FitPose(model, f.vertices, f.points, RigidStartPose(model, f.vertices, f.points));
    r = FitPose(model, f.vertices, f.points, r.pose);
    s += r.rms_mm * r.rms_mm * f.vertices.size();
    n += static_cast<int>(f.vertices.size());
  }
  return std::sqrt(s / n);
}

// Mean distance of the non-root joints to the truth (the root's position is
// a gauge: a per-frame root translation compensates it exactly).
double JointError(const ActorModel& m, const ActorModel& truth) {
  double s = 0;
  for (int j = 1; j < m.num_joints(); ++j) s += (m.joints()[j].rest_mm - truth.joints()[j].rest_mm).norm();
  return s / (m.num_joints() - 1);
}

struct Fixture {
  // 16 bones x 3 rings x 8 = 384 vertices.
  ActorModel truth = StickActor(3, 8, 55);
  std::mt19937 rng{7};
  ActorModel initial = Perturb(truth, rng);
  std::vector<RefineFrame> train, held_out;
  Fixture(int frames, int mislabels) {
    train = Sequence(truth, frames, rng, mislabels);
    held_out = Sequence(truth, 10, rng);
  }
};

void ExpectMonotone(const RefineResult& r) {
  double prev = r.initial.loss;
  for (const RefineRound& rr : r.rounds) {
    for (double s : rr.step_loss) {
      EXPECT_LE(s, prev * (1 + 1e-12)) << "round " << rr.round;
      prev = s;
    }
    EXPECT_EQ(rr.loss, rr.step_loss[3]);
  }
}

void ExpectSimplex(const ActorModel& m) {
  const Eigen::MatrixXd w(m.weights());
  EXPECT_GE(w.minCoeff(), 0.0);
  EXPECT_LE((w.rowwise().sum().array() - 1).abs().maxCoeff(), 1e-9);
}

// The paper's λ_g = 1000, λ_J = 1 with L_f a mean (eq. 5–6, literally): on
// 30 frames (~8000 points) the regularisers dominate; the joints stay where
// they start (L_J: moving one 20 mm costs 400 mm², the mean fit error is a
// few mm²) and W and Ṽ absorb what they can.
TEST(Refine, PaperWeights) {
  Fixture fx(30, 0);
  RefineOptions o;
  o.max_rounds = 20;
  o.num_threads = 2;
  const auto t0 = std::chrono::steady_clock::now();
  const RefineResult r = RefineModel(fx.initial, fx.train, o);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double before = HeldOutRms(fx.initial, fx.held_out), after = HeldOutRms(r.model, fx.held_out);
  const double truth = HeldOutRms(fx.truth, fx.held_out);
  const double joints_before = JointError(fx.initial, fx.truth), joints_after = JointError(r.model, fx.truth);
  std::printf(
      "paper weights: %zu rounds %.2f s; train rms %.3f -> %.3f mm; held-out rms initial %.3f refined %.3f "
      "truth %.3f mm; joint error %.2f -> %.2f mm; L_A %.4g -> %.4g (L_f %.4g, L_g %.4g, L_J %.4g)\n",
      r.rounds.size(), secs, r.initial_rms_mm, r.final_rms_mm, before, after, truth, joints_before,
      joints_after, r.initial.loss, r.rounds.back().loss, r.rounds.back().fit, r.rounds.back().geodesic,
      r.rounds.back().joints);
  ExpectMonotone(r);
  ExpectSimplex(r.model);
  // Measured: 13.9 -> 3.55 mm (truth 0.84); joints 20.54 -> 20.51 mm.
  EXPECT_LT(after, 4.0);
  EXPECT_GT(before, 10.0);
  EXPECT_LT(joints_after, joints_before);
  EXPECT_GT(joints_after, joints_before - 0.5);  // the joints barely move at the paper's λ_J
  EXPECT_EQ(r.unobserved_vertices, 0);
  EXPECT_EQ(r.outliers, 0);
}

// λ_g and λ_J divided by the number of points (= L_f as a sum, eq. 5 with
// the regularisers per point): the held-out error reaches near the noise.
TEST(Refine, PerPointWeightsReachTheNoise) {
  Fixture fx(30, 0);
  RefineOptions o;
  o.max_rounds = 60;
  o.num_threads = 2;
  int points = 0;
  for (const auto& f : fx.train) points += static_cast<int>(f.vertices.size());
  o.lambda_g = 1000.0 / points;
  o.lambda_j = 1.0 / points;
  const auto t0 = std::chrono::steady_clock::now();
  int calls = 0;
  const RefineResult r = RefineModel(fx.initial, fx.train, o, [&](const RefineRound& rr) {
    ++calls;
    EXPECT_EQ(rr.round, calls);
  });
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(calls, static_cast<int>(r.rounds.size()));
  const double before = HeldOutRms(fx.initial, fx.held_out), after = HeldOutRms(r.model, fx.held_out);
  const double truth = HeldOutRms(fx.truth, fx.held_out);
  const double joints_before = JointError(fx.initial, fx.truth), joints_after = JointError(r.model, fx.truth);
  std::printf(
      "per-point weights: %zu rounds %.2f s; train rms %.3f -> %.3f mm; held-out rms initial %.3f refined "
      "%.3f "
      "truth %.3f mm; joint error %.2f -> %.2f mm; L_A %.4g -> %.4g\n",
      r.rounds.size(), secs, r.initial_rms_mm, r.final_rms_mm, before, after, truth, joints_before,
      joints_after, r.initial.loss, r.rounds.back().loss);
  ExpectMonotone(r);
  ExpectSimplex(r.model);
  // Measured: held-out 13.9 -> 1.21 mm (truth 0.84 mm: the noise), joints
  // 20.5 -> 8.8 mm (part of it a gauge: a rigid move of the whole rest model
  // is undone by the root pose, and only λ_J L_J pins it).
  EXPECT_GT(before, 10.0);
  EXPECT_LT(after, 1.4);
  EXPECT_LT(joints_after, 0.5 * joints_before);
  // The model keeps the topology and the suit.
  EXPECT_EQ(r.model.quads(), fx.initial.quads());
  EXPECT_EQ(r.model.joints()[3].name, fx.initial.joints()[3].name);
  EXPECT_TRUE(testing::Contains(r.model.provenance_json(), "\"refined\""));
  // The reported loss is EvaluateRefineLoss of the result.
  Eigen::MatrixX3d j0(fx.initial.num_joints(), 3);
  for (int j = 0; j < j0.rows(); ++j) j0.row(j) = fx.initial.joints()[j].rest_mm.transpose();
  const RefineLoss l = EvaluateRefineLoss(r.model, r.poses, fx.train, j0, r.geodesic_mm, o);
  EXPECT_NEAR(l.loss, r.rounds.back().loss, 1e-9 * l.loss);
}

// From the true model, 3 points per frame moved 100–200 mm: exactly those
// are outliers, and the refinement stays at the truth.
TEST(Refine, MislabelsAreOutliers) {
  Fixture fx(20, 3);
  RefineOptions o;
  o.max_rounds = 5;
  o.num_threads = 2;
  const RefineResult r = RefineModel(fx.truth, fx.train, o);
  EXPECT_EQ(r.outliers, 3 * 20);
  EXPECT_EQ(r.rounds.back().outliers, 3 * 20);
  ExpectMonotone(r);
  const double after = HeldOutRms(r.model, fx.held_out), truth = HeldOutRms(fx.truth, fx.held_out);
  std::printf("mislabels, from the truth: held-out rms %.3f (truth %.3f) mm, train rms %.3f mm\n", after,
              truth, r.final_rms_mm);
  EXPECT_LT(after, truth + 0.1);
}

// Two joints on a 7 x 4 grid of 10 mm (joint 0 weighs columns x <= 2, joint 1
// columns x >= 3) plus a separate 2 x 2 grid 100 mm above the first column
// weighted to joint 0: g(·, 1) is (3 − x)·10 on the grid and the Euclidean
// distance to the nearest column-3 vertex on the separate piece.
TEST(Refine, GeodesicMatrixKnownAnswer) {
  const body_testing::GridMesh grid = MakeGrid(7, 4, 10.0);
  const body_testing::GridMesh piece = MakeGrid(2, 2, 10.0);
  const int n0 = static_cast<int>(grid.v.rows());
  Eigen::MatrixX3d v(n0 + 4, 3);
  v.topRows(n0) = grid.v;
  v.bottomRows(4) = piece.v.rowwise() + Eigen::RowVector3d(0, 0, 100);
  std::vector<std::array<int, 4>> quads = grid.quads;
  for (auto q : piece.quads) quads.push_back({q[0] + n0, q[1] + n0, q[2] + n0, q[3] + n0});
  std::vector<Eigen::Triplet<double>> t;
  for (int y = 0; y < 4; ++y)
    for (int x = 0; x < 7; ++x) t.emplace_back(grid.id(x, y), x <= 2 ? 0 : 1, 1.0);
  for (int i = 0; i < 4; ++i) t.emplace_back(n0 + i, 0, 1.0);
  SparseW w(n0 + 4, 2);
  w.setFromTriplets(t.begin(), t.end());
  const ActorModel m(v, {{"a", -1, Eigen::Vector3d(0, 0, 0)}, {"b", 0, Eigen::Vector3d(30, 0, 0)}}, w, quads);
  const Eigen::MatrixXd g = GeodesicMatrix(m);
  for (int y = 0; y < 4; ++y) {
    for (int x = 0; x < 7; ++x) {
      const int i = grid.id(x, y);
      EXPECT_EQ(g(i, x <= 2 ? 0 : 1), 0.0);
      // CGAL's exact method on a regular grid: within 0.25 % (mesh_ops.h).
      const double want = x <= 2 ? (3 - x) * 10.0 : (x - 2) * 10.0;
      EXPECT_NEAR(g(i, x <= 2 ? 1 : 0), want, 0.0025 * want + 1e-9) << x << "," << y;
    }
  }
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(g(n0 + i, 0), 0.0);
    const Eigen::RowVector3d p = v.row(n0 + i);
    double best = 1e300;
    for (int y = 0; y < 4; ++y) best = std::min(best, (p - grid.v.row(grid.id(3, y))).norm());
    EXPECT_NEAR(g(n0 + i, 1), best, 1e-9);
    EXPECT_GT(g(n0 + i, 1), 100.0);
  }
}

TEST(Refine, BadInputsThrow) {
  const ActorModel m = StickActor(2, 4);
  std::mt19937 rng(3);
  std::vector<RefineFrame> ok = Sequence(m, 3, rng);
  auto err = [&](std::vector<RefineFrame> f, RefineOptions o = {}) {
    return testing::ErrorOf([&] { RefineModel(m, f, o); });
  };
  EXPECT_TRUE(testing::Contains(err({}), "no training frames"));
  {
    auto f = ok;
    f[1].vertices[2] = m.num_vertices();
    EXPECT_TRUE(testing::Contains(err(f), "refine frame 1: vertices[2]: vertex id"));
  }
  {
    auto f = ok;
    f[2].points(4, 1) = std::nan("");
    EXPECT_TRUE(testing::Contains(err(f), "refine frame 2: points[4]: not finite"));
  }
  {
    auto f = ok;
    f[0].points.conservativeResize(f[0].points.rows() - 1, 3);
    EXPECT_TRUE(testing::Contains(err(f), "refine frame 0: points:"));
  }
  {
    auto f = ok;
    f[1].vertices[1] = f[1].vertices[0];
    EXPECT_TRUE(testing::Contains(err(f), "repeated"));
  }
  {
    auto f = ok;
    f[0].start_pose = ActorPose::Identity(3);
    EXPECT_TRUE(testing::Contains(err(f), "refine frame 0: start_pose"));
  }
  {
    RefineOptions o;
    o.min_points = 100000;
    EXPECT_TRUE(testing::Contains(err(ok, o), "min_points"));
  }
  {
    RefineOptions o;
    o.lambda_g = -1;
    EXPECT_TRUE(testing::Contains(err(ok, o), "refine option 'lambda_g'"));
  }
}

TEST(Refine, OptionsCheck) {
  std::string e;
  EXPECT_TRUE(RefineOptions{}.Check(&e)) << e;
  auto bad = [&](auto set, const char* field) {
    RefineOptions o;
    set(o);
    std::string msg;
    EXPECT_FALSE(o.Check(&msg)) << field;
    EXPECT_TRUE(testing::Contains(msg, field));
  };
  bad([](RefineOptions& o) { o.lambda_j = -1; }, "'lambda_j'");
  bad([](RefineOptions& o) { o.max_rounds = 0; }, "'max_rounds'");
  bad([](RefineOptions& o) { o.min_relative_decrease = -1; }, "'min_relative_decrease'");
  bad([](RefineOptions& o) { o.weight_radius_mm = 0; }, "'weight_radius_mm'");
  bad([](RefineOptions& o) { o.outlier_mm = 0; }, "'outlier_mm'");
  bad([](RefineOptions& o) { o.num_threads = 0; }, "'num_threads'");
  bad([](RefineOptions& o) { o.pose.huber_mm = 0; }, "'pose.huber_mm'");
}

}  // namespace
}  // namespace suitcap
