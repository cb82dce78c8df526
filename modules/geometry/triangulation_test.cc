// Unit tests of multi-view triangulation on a synthetic 4-camera rig (two
// pinhole, two OPENCV8 with distortion) around a point cloud at ~1.5 m, in
// millimetres as everywhere in suitcap.
#include "geometry/triangulation.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>
#include <vector>

#include "camera/testing.h"

namespace suitcap {
namespace {

using test_util::LookAt;

std::vector<Camera> MakeRig() {
  std::vector<Camera> cams;
  // Distances 1.0-2.2 m (mean ~1.5 m): unequal depths make the Linear-LS
  // weighting (residual ~ depth x angle) differ from the reprojection error.
  const double radius_mm[4] = {1000, 2200, 1300, 1600};
  const double angles_deg[4] = {-50, -15, 20, 55};
  for (int i = 0; i < 4; ++i) {
    const double a = angles_deg[i] * M_PI / 180, radius = radius_mm[i];
    const Eigen::Vector3d centre(radius * std::sin(a), -200.0 + 130 * i, -radius * std::cos(a));
    const auto rt = LookAt(centre, Eigen::Vector3d(0, 0, 0));
    if (i % 2 == 0) {
      cams.push_back(Camera::FromParameters("cam0" + std::to_string(i), "LENSMODEL_PINHOLE",
                                            {1150 + 20.0 * i, 1150 + 20.0 * i, 639.5, 479.5}, rt, 1280, 960));
    } else {
      cams.push_back(Camera::FromParameters(
          "cam0" + std::to_string(i), "LENSMODEL_OPENCV8",
          {1210, 1205, 645.0, 470.0, -0.25, 0.09, 0.001, -0.0007, -0.01, 0.02, 0.005, -0.002}, rt, 1280,
          960));
    }
  }
  return cams;
}

std::vector<Eigen::Vector3d> PointCloud(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-250, 250);  // a body-sized box around the origin
  std::vector<Eigen::Vector3d> pts;
  for (int i = 0; i < n; ++i) pts.emplace_back(u(rng), u(rng), u(rng));
  return pts;
}

std::vector<RayObservation> Observe(const std::vector<Camera>& cams, const Eigen::Vector3d& p) {
  std::vector<RayObservation> obs;
  for (const Camera& c : cams) {
    RayObservation o;
    o.camera = &c;
    EXPECT_TRUE(c.Project(p, &o.pixel));
    EXPECT_TRUE(o.pixel.x() > 0 && o.pixel.x() < c.width() && o.pixel.y() > 0 && o.pixel.y() < c.height())
        << "synthetic point outside camera " << c.name() << ": " << o.pixel.transpose();
    obs.push_back(o);
  }
  return obs;
}

TEST(Triangulation, LinearIsExactWithoutNoise) {
  const std::vector<Camera> cams = MakeRig();
  for (const Eigen::Vector3d& p : PointCloud(100, 1)) {
    const auto obs = Observe(cams, p);
    Eigen::Vector3d x;
    ASSERT_TRUE(LinearTriangulate(obs, &x));
    // 1e-6 mm: only rounding and mrcal's iterative unprojection (~1e-12 rad,
    // i.e. ~1e-9 mm at 1.5 m) separate the result from the truth.
    EXPECT_LT((x - p).norm(), 1e-6) << p.transpose();
    for (double e : ReprojectionErrors(obs, p)) EXPECT_LT(e, 1e-9);  // px: rounding only
    // Two cameras suffice.
    ASSERT_TRUE(LinearTriangulate({obs[0], obs[3]}, &x));
    EXPECT_LT((x - p).norm(), 1e-6);
  }
}

TEST(Triangulation, RefineBeatsLinearWithPixelNoise) {
  const std::vector<Camera> cams = MakeRig();
  std::mt19937 rng(2024);
  std::normal_distribution<double> noise(0.0, 0.3);  // px
  double sum_linear = 0, sum_refined = 0, sum_rms_linear = 0, sum_rms_refined = 0;
  int better = 0;
  const auto pts = PointCloud(200, 2);
  for (const Eigen::Vector3d& p : pts) {
    auto obs = Observe(cams, p);
    for (auto& o : obs) o.pixel += Eigen::Vector2d(noise(rng), noise(rng));
    Eigen::Vector3d lin;
    ASSERT_TRUE(LinearTriangulate(obs, &lin));
    Eigen::Vector3d ref = lin;
    ASSERT_TRUE(RefineTriangulation(obs, &ref));
    sum_linear += (lin - p).norm();
    sum_refined += (ref - p).norm();
    better += (ref - p).norm() < (lin - p).norm();
    auto rms = [&](const Eigen::Vector3d& x) {
      double s = 0;
      for (double e : ReprojectionErrors(obs, x)) s += e * e;
      return std::sqrt(s / obs.size());
    };
    // The refinement minimises exactly this, so it can never end higher
    // (1e-9 px: solver termination tolerance).
    EXPECT_LE(rms(ref), rms(lin) + 1e-9);
    sum_rms_linear += rms(lin);
    sum_rms_refined += rms(ref);
  }
  const double mean_linear = sum_linear / pts.size(), mean_refined = sum_refined / pts.size();
  std::printf(
      "mean 3D error: linear %.4f mm, refined %.4f mm (better in %d/%zu); rms reproj %.4f -> %.4f px\n",
      mean_linear, mean_refined, better, pts.size(), sum_rms_linear / pts.size(),
      sum_rms_refined / pts.size());
  EXPECT_LT(mean_refined, mean_linear);
  // 0.3 px at f ~ 1200 px and 1.5 m is ~0.4 mm across a ray; four rays at
  // 35-105 degrees apart give ~0.3 mm. 1 mm is a regression bound, not
  // tight: a wrong Jacobian or frame convention gives errors of centimetres.
  EXPECT_LT(mean_refined, 1.0);
  // At the minimum, the 8 residuals (4 cameras x 2) with 3 dof fitted have
  // sum of squares sigma^2 chi^2(5); our rms is over the 4 cameras, so its
  // mean is sigma E[chi(5)] / 2 = 0.3 * 2.128 / 2 = 0.319 px, with a standard
  // error over 200 points of 0.007 px. 0.025 px is > 3 standard errors.
  EXPECT_NEAR(sum_rms_refined / pts.size(), 0.319, 0.025);
}

TEST(Triangulation, RefineFromAPerturbedStartConverges) {
  const std::vector<Camera> cams = MakeRig();
  const Eigen::Vector3d p(40, -75, 120);
  const auto obs = Observe(cams, p);
  Eigen::Vector3d x = p + Eigen::Vector3d(15, -10, 25);  // mm off
  ASSERT_TRUE(RefineTriangulation(obs, &x));
  // Noise-free: the minimum is the point itself; Ceres' default function
  // tolerance (1e-6 relative) stops within ~1e-5 mm of it here.
  EXPECT_LT((x - p).norm(), 1e-3);
}

TEST(Triangulation, DegenerateInputsFail) {
  const std::vector<Camera> cams = MakeRig();
  const Eigen::Vector3d p(10, 20, 30);
  const auto obs = Observe(cams, p);
  Eigen::Vector3d x(7, 7, 7);
  // The same camera twice: one ray, the depth along it is unknown.
  EXPECT_FALSE(LinearTriangulate({obs[1], obs[1]}, &x));
  EXPECT_FALSE(LinearTriangulate({obs[2]}, &x));
  EXPECT_FALSE(LinearTriangulate({}, &x));
  EXPECT_EQ(x, Eigen::Vector3d(7, 7, 7)) << "a failed triangulation must not write the point";
}

TEST(Triangulation, ReprojectionErrorsAreInfiniteBehindTheCamera) {
  const std::vector<Camera> cams = MakeRig();
  const Eigen::Vector3d p(0, 0, 0);
  auto obs = Observe(cams, p);
  obs[2].pixel += Eigen::Vector2d(3, 4);
  const auto err = ReprojectionErrors(obs, p);
  ASSERT_EQ(err.size(), 4u);
  EXPECT_NEAR(err[2], 5.0, 1e-9);  // a 3-4-5 offset; 1e-9 px is rounding
  EXPECT_LT(err[0], 1e-9);
  // A point behind camera 0 (on the far side of its centre from the target).
  const Eigen::Vector3d behind = cams[0].CenterInWorld() * 1.5;
  EXPECT_TRUE(std::isinf(ReprojectionErrors({obs[0]}, behind)[0]));
}

TEST(IqrUpperFence, KnownValues) {
  // Linear-interpolation quartiles: positions 0.25 * (n - 1) and 0.75 * (n - 1).
  EXPECT_DOUBLE_EQ(IqrUpperFence({1, 2, 3, 4, 100}), 7.0);  // Q1 2, Q3 4
  EXPECT_DOUBLE_EQ(IqrUpperFence({100, 3, 1, 4, 2}), 7.0);  // order does not matter
  EXPECT_DOUBLE_EQ(IqrUpperFence({1, 2, 3, 4}), 5.5);       // Q1 1.75, Q3 3.25
  EXPECT_DOUBLE_EQ(IqrUpperFence({1, 2, 3, 4, 100}, 3.0), 10.0);
  EXPECT_DOUBLE_EQ(IqrUpperFence({1, 2, 3, 4, 100}, 0.0), 4.0);
  EXPECT_DOUBLE_EQ(IqrUpperFence({0.5}), 0.5);
  EXPECT_TRUE(std::isinf(IqrUpperFence({})));
}

}  // namespace
}  // namespace suitcap
