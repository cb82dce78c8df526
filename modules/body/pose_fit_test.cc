// The per-frame pose fit: analytic Jacobians against central differences,
// recovery of random poses of the 16-joint stick actor from 60 % of its
// vertices with 1 mm noise, robustness to gross outliers (Huber), and the
// warm start along a smooth motion.
#include "body/pose_fit.h"

#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <numeric>
#include <random>

#include "body/test_models.h"
#include "util/testing.h"

namespace suitcap {
namespace {

using body_testing::RandomPose;
using body_testing::StickActor;

// 60 % of the vertices, with N(0, sigma) noise per coordinate.
void Observe(const ActorModel& m, const ActorPose& pose, double fraction, double sigma, std::mt19937& rng,
             std::vector<int>* ids, Eigen::MatrixX3d* pts) {
  std::vector<int> all(m.num_vertices());
  std::iota(all.begin(), all.end(), 0);
  std::shuffle(all.begin(), all.end(), rng);
  ids->assign(all.begin(), all.begin() + static_cast<int>(fraction * all.size()));
  std::sort(ids->begin(), ids->end());
  const Eigen::MatrixX3d v = Skin(m, pose);
  std::normal_distribution<double> g(0, sigma);
  pts->resize(ids->size(), 3);
  for (size_t k = 0; k < ids->size(); ++k) {
    pts->row(k) = v.row((*ids)[k]) + Eigen::RowVector3d(g(rng), g(rng), g(rng));
  }
}

double AllVertexRms(const ActorModel& m, const ActorPose& a, const ActorPose& b) {
  return std::sqrt((Skin(m, a) - Skin(m, b)).rowwise().squaredNorm().mean());
}

TEST(PoseFit, JacobianMatchesCentralDifferences) {
  const ActorModel m = StickActor(4, 6);
  std::mt19937 rng(2);
  const ActorPose pose = RandomPose(16, rng, 35, 60);
  std::vector<int> ids;
  Eigen::MatrixX3d pts;
  Observe(m, RandomPose(16, rng), 0.5, 0, rng, &ids, &pts);
  // 0: the plain residuals; 20 mm: the robustified ones, most points (tens
  // of mm off at this pose) beyond the Huber scale.
  for (double huber : {0.0, 20.0}) {
    Eigen::MatrixXd jac;
    const Eigen::VectorXd r = PoseFitResiduals(m, ids, pts, pose, &jac, huber);
    ASSERT_EQ(jac.rows(), r.size());
    ASSERT_EQ(jac.cols(), 3 + 3 * 16);
    const double h = 1e-6;
    double worst = 0;
    for (int c = 0; c < jac.cols(); ++c) {
      ActorPose p = pose, q = pose;
      if (c < 3) {
        p.root_translation_mm[c] += h;
        q.root_translation_mm[c] -= h;
      } else {
        p.rotations[(c - 3) / 3][(c - 3) % 3] += h;
        q.rotations[(c - 3) / 3][(c - 3) % 3] -= h;
      }
      const Eigen::VectorXd fd = (PoseFitResiduals(m, ids, pts, p, nullptr, huber) -
                                  PoseFitResiduals(m, ids, pts, q, nullptr, huber)) /
                                 (2 * h);
      worst = std::max(worst, (fd - jac.col(c)).cwiseAbs().maxCoeff());
    }
    // Entries are up to ~1000 mm/rad; central differences with h = 1e-6 are
    // good to ~1e-5 there.
    EXPECT_LT(worst, 1e-4) << "huber " << huber;
    if (huber > 0) {
      int beyond = 0;
      for (Eigen::Index k = 0; k < r.size() / 3; ++k)
        beyond += PoseFitResiduals(m, {ids[k]}, pts.row(k), pose).norm() > huber;
      EXPECT_GT(beyond, r.size() / 6) << "most points should lie beyond the Huber scale";
    }
  }
}

TEST(PoseFit, RecoversRandomPosesFrom60PercentOfNoisyPoints) {
  const ActorModel m = StickActor();
  std::mt19937 rng(7);
  double total_ms = 0;
  for (int trial = 0; trial < 8; ++trial) {
    const ActorPose truth = RandomPose(16, rng, 15, 25);
    std::vector<int> ids;
    Eigen::MatrixX3d pts;
    Observe(m, truth, 0.6, 1.0, rng, &ids, &pts);
    const auto t0 = std::chrono::steady_clock::now();
    const PoseFitResult fit = FitPose(m, ids, pts, RigidStartPose(m, ids, pts));
    total_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    EXPECT_TRUE(fit.converged) << trial;
    // 1 mm per coordinate: the residual RMS is the noise, sqrt(3) mm ...
    EXPECT_NEAR(fit.rms_mm, std::sqrt(3.0), 0.15) << trial;
    // ... and the pose error on all vertices (seen or not) is the noise
    // averaged over ~580 points for 51 parameters: ~0.5 mm (1 mm bound).
    EXPECT_LT(AllVertexRms(m, fit.pose, truth), 1.0) << trial;
    for (int j = 0; j < 16; ++j) {
      const Eigen::Matrix3d d =
          RotationFromVector(fit.pose.rotations[j]).transpose() * RotationFromVector(truth.rotations[j]);
      EXPECT_LT(Eigen::AngleAxisd(d).angle() * 180 / std::numbers::pi, 2.0)
          << "trial " << trial << " joint " << j;
    }
  }
  RecordProperty("mean_fit_ms", std::to_string(total_ms / 8));
}

TEST(PoseFit, HuberLossIgnoresGrossOutliers) {
  const ActorModel m = StickActor();
  std::mt19937 rng(9);
  const ActorPose truth = RandomPose(16, rng);
  std::vector<int> ids;
  Eigen::MatrixX3d pts;
  Observe(m, truth, 0.6, 0.5, rng, &ids, &pts);
  // 3 % of the points are 150 mm off (mislabeled corners).
  std::uniform_real_distribution<double> u(-1, 1);
  for (size_t k = 0; k < ids.size(); k += 33)
    pts.row(k) += 150 * Eigen::RowVector3d(u(rng), u(rng), u(rng)).normalized();
  const PoseFitResult robust = FitPose(m, ids, pts, RigidStartPose(m, ids, pts));
  PoseFitOptions plain;
  plain.huber_mm = 1e6;  // effectively least squares
  const PoseFitResult ls = FitPose(m, ids, pts, RigidStartPose(m, ids, pts), plain);
  EXPECT_LT(AllVertexRms(m, robust.pose, truth), 1.0);
  EXPECT_GT(AllVertexRms(m, ls.pose, truth), 2 * AllVertexRms(m, robust.pose, truth));
}

TEST(PoseFit, WarmStartTracksASmoothMotion) {
  const ActorModel m = StickActor();
  std::mt19937 rng(4);
  const ActorPose a = RandomPose(16, rng, 20, 30), b = RandomPose(16, rng, 20, 30);
  ActorPose prev = ActorPose::Identity(16);
  bool first = true;
  int iterations = 0, cold_iterations = 0;
  for (int f = 0; f <= 20; ++f) {
    const double s = f / 20.0;
    ActorPose truth = a;
    truth.root_translation_mm = (1 - s) * a.root_translation_mm + s * b.root_translation_mm;
    for (int j = 0; j < 16; ++j) truth.rotations[j] = (1 - s) * a.rotations[j] + s * b.rotations[j];
    std::vector<int> ids;
    Eigen::MatrixX3d pts;
    Observe(m, truth, 0.6, 1.0, rng, &ids, &pts);
    const PoseFitResult fit = FitPose(m, ids, pts, first ? RigidStartPose(m, ids, pts) : prev);
    EXPECT_LT(AllVertexRms(m, fit.pose, truth), 1.0) << "frame " << f;
    if (!first) {
      iterations += fit.iterations;
      cold_iterations += FitPose(m, ids, pts, RigidStartPose(m, ids, pts)).iterations;
    }
    prev = fit.pose;
    first = false;
  }
  // Warm-started frames converge in far fewer iterations than from a rigid
  // start (measured: 14.2 against 33.5 a frame).
  std::printf("[ pose fit ] iterations a frame: warm start %.1f, rigid start %.1f\n", iterations / 20.0,
              cold_iterations / 20.0);
  EXPECT_LT(iterations, 0.7 * cold_iterations);
  EXPECT_LT(iterations / 20.0, 20);
}

TEST(PoseFit, TrackPosesInChunksDoesNotDependOnTheThreadCount) {
  const ActorModel m = StickActor();
  std::mt19937 rng(9);
  const ActorPose a = RandomPose(16, rng, 20, 30), b = RandomPose(16, rng, 20, 30);
  std::vector<ActorPose> truth;
  std::vector<std::vector<int>> ids(30);
  std::vector<Eigen::MatrixX3d> pts(30);
  for (int f = 0; f < 30; ++f) {
    const double s = f / 29.0;
    ActorPose t = a;
    t.root_translation_mm = (1 - s) * a.root_translation_mm + s * b.root_translation_mm;
    for (int j = 0; j < 16; ++j) t.rotations[j] = (1 - s) * a.rotations[j] + s * b.rotations[j];
    truth.push_back(t);
    Observe(m, t, 0.6, 1.0, rng, &ids[f], &pts[f]);
  }
  ids[13].resize(20);  // too few points for a fit of its own
  pts[13].conservativeResize(20, 3);
  PoseTrackOptions o;
  o.min_points = 50;
  o.chunk_frames = 7;
  o.num_threads = 1;
  const PoseTrack one = TrackPoses(m, ids, pts, o);
  o.num_threads = 3;
  const PoseTrack three = TrackPoses(m, ids, pts, o);
  for (int f = 0; f < 30; ++f) {
    EXPECT_EQ(one.fitted[f], f != 13) << "frame " << f;
    if (!one.fitted[f]) continue;
    EXPECT_LT(AllVertexRms(m, one.fits[f].pose, truth[f]), 1.0) << "frame " << f;
    EXPECT_EQ(one.fits[f].pose.root_translation_mm, three.fits[f].pose.root_translation_mm) << "frame " << f;
    for (int j = 0; j < 16; ++j) EXPECT_EQ(one.fits[f].pose.rotations[j], three.fits[f].pose.rotations[j]);
  }
  o.chunk_frames = 0;
  EXPECT_THROW(TrackPoses(m, ids, pts, o), Error);
  ids.pop_back();
  o.chunk_frames = 7;
  EXPECT_THROW(TrackPoses(m, ids, pts, o), Error);
}

TEST(PoseFit, GroupedResidualsCostTheSumOfPerPointHuberCosts) {
  // FitPose puts the points that share joints in one residual block with
  // robustified residuals; its cost must be Σ ½ρ(‖D_i(ṽ_i) − x_i‖²) exactly,
  // for points inside and far beyond the Huber scale.
  const ActorModel m = StickActor();
  std::mt19937 rng(21);
  const ActorPose truth = RandomPose(16, rng), other = RandomPose(16, rng, 5, 8);
  std::vector<int> ids;
  Eigen::MatrixX3d pts;
  Observe(m, truth, 0.7, 2.0, rng, &ids, &pts);
  for (Eigen::Index k = 0; k < pts.rows(); k += 7) pts(k, 0) += 40;  // gross outliers
  const Eigen::MatrixX3d v = Skin(m, other);
  for (double huber : {2.0, 5.0, 1e6}) {
    double want = 0;
    for (size_t k = 0; k < ids.size(); ++k) {
      const double s = (v.row(ids[k]) - pts.row(k)).squaredNorm();
      want += 0.5 * (s <= huber * huber ? s : 2 * huber * std::sqrt(s) - huber * huber);
    }
    const double got = PoseFitCost(m, ids, pts, other, huber);
    EXPECT_NEAR(got, want, 1e-9 * want) << "huber " << huber;
  }
}

TEST(PoseFit, UnobservedJointsKeepTheirStartRotation) {
  const ActorModel m = StickActor();
  const int hand = m.JointIndex("hand.L");
  std::mt19937 rng(12);
  const ActorPose truth = RandomPose(16, rng);
  std::vector<int> ids, keep;
  Eigen::MatrixX3d pts;
  Observe(m, truth, 0.6, 0.5, rng, &ids, &pts);
  std::vector<int> rows;
  for (size_t k = 0; k < ids.size(); ++k)
    if (m.weights().coeff(ids[k], hand) == 0) rows.push_back(static_cast<int>(k));
  Eigen::MatrixX3d sub(rows.size(), 3);
  for (size_t r = 0; r < rows.size(); ++r) {
    keep.push_back(ids[rows[r]]);
    sub.row(r) = pts.row(rows[r]);
  }
  ActorPose start = RigidStartPose(m, keep, sub);
  start.rotations[hand] = Eigen::Vector3d(0.1, 0.2, 0.3);
  const PoseFitResult fit = FitPose(m, keep, sub, start);
  EXPECT_LT((fit.pose.rotations[hand] - start.rotations[hand]).norm(), 1e-6);
}

TEST(PoseFit, BadInputsAreErrors) {
  const ActorModel m = StickActor();
  Eigen::MatrixX3d pts = Eigen::MatrixX3d::Zero(2, 3);
  EXPECT_TRUE(testing::Contains(testing::ErrorOf([&] { FitPose(m, {0}, pts, ActorPose::Identity(16)); }),
                                "2 points for 1 vertex ids"));
  pts(1, 2) = NAN;
  EXPECT_TRUE(testing::Contains(testing::ErrorOf([&] {
                                  FitPose(m, {0, 5}, pts, ActorPose::Identity(16));
                                }),
                                "vertex 5 is not finite"));
  PoseFitOptions o;
  o.huber_mm = 0;
  EXPECT_TRUE(testing::Contains(
      testing::ErrorOf([&] { FitPose(m, {}, Eigen::MatrixX3d(0, 3), ActorPose::Identity(16), o); }),
      "huber_mm"));
}

}  // namespace
}  // namespace suitcap
