// The rest-mesh operators on meshes with known answers: the cotangent
// Laplacian of a flat square grid is the 5-point stencil, it annihilates
// linear functions on any planar mesh and is symmetric PSD; geodesic
// distances on a flat grid are Euclidean distances and on a cylinder the
// distances in its unrolled strip.
#include "body/mesh_ops.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <cstdio>
#include <random>

#include "body/test_models.h"
#include "util/testing.h"

namespace suitcap {
namespace {

using body_testing::MakeCylinder;
using body_testing::MakeGrid;

TEST(CotangentLaplacian, IsTheFivePointStencilOnARegularGrid) {
  for (bool alternate : {false, true}) {
    const auto g = MakeGrid(7, 6, 24.0, alternate);
    const Eigen::MatrixXd l = CotangentLaplacian(g.v, g.triangles);
    for (int y = 1; y + 1 < g.ny; ++y) {
      for (int x = 1; x + 1 < g.nx; ++x) {
        Eigen::VectorXd expect = Eigen::VectorXd::Zero(g.v.rows());
        expect[g.id(x, y)] = 4;
        for (auto [dx, dy] : {std::pair{1, 0}, {-1, 0}, {0, 1}, {0, -1}}) expect[g.id(x + dx, y + dy)] = -1;
        // Right isosceles triangles: cot 45° = 1 on the axis edges, cot 90° = 0
        // on the diagonals, so the scale is exactly 1 (whatever h is).
        EXPECT_LT((l.row(g.id(x, y)).transpose() - expect).cwiseAbs().maxCoeff(), 1e-12)
            << "vertex " << x << "," << y << " alternate " << alternate;
      }
    }
  }
}

TEST(CotangentLaplacian, IsSymmetricPsdWithZeroRowSums) {
  const auto c = MakeCylinder(12, 8, 100.0, 30.0);
  const Eigen::SparseMatrix<double> l = CotangentLaplacian(c.v, c.triangles);
  const Eigen::MatrixXd d = l;
  EXPECT_LT((d - d.transpose()).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT(d.rowwise().sum().cwiseAbs().maxCoeff(), 1e-12);
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(d);
  EXPECT_GT(eig.eigenvalues().minCoeff(), -1e-10);
  // One connected component: exactly one zero eigenvalue.
  EXPECT_GT(eig.eigenvalues()[1], 1e-6);
}

TEST(CotangentLaplacian, AnnihilatesLinearFunctionsOnAPlanarMesh) {
  // A grid with its interior vertices jittered in the plane: irregular
  // triangles, some obtuse (negative cotangents).
  auto g = MakeGrid(9, 8, 20.0, true);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-6, 6);
  for (int y = 1; y + 1 < g.ny; ++y)
    for (int x = 1; x + 1 < g.nx; ++x) g.v.row(g.id(x, y)) += Eigen::RowVector3d(u(rng), u(rng), 0);
  // Tilt the plane out of z = 0 so all three coordinates are exercised.
  const Eigen::Matrix3d r = RotationFromVector(Eigen::Vector3d(0.3, -0.5, 0.2));
  const Eigen::MatrixX3d v = g.v * r.transpose();
  const Eigen::SparseMatrix<double> l = CotangentLaplacian(v, g.triangles);
  const Eigen::Vector3d a(0.7, -1.3, 2.1);
  const Eigen::VectorXd f = (v * a).array() + 5.0;
  const Eigen::VectorXd lf = l * f;
  double worst = 0;
  for (int y = 1; y + 1 < g.ny; ++y)
    for (int x = 1; x + 1 < g.nx; ++x) worst = std::max(worst, std::abs(lf[g.id(x, y)]));
  // f is O(100) here; the residual is rounding only.
  EXPECT_LT(worst, 1e-9);
  // At the boundary the one-sided stencil is not zero (a check that the test
  // can fail).
  EXPECT_GT(std::abs(lf[g.id(0, 3)]), 1e-3);
}

TEST(CotangentLaplacian, BadIndexIsAnError) {
  const auto g = MakeGrid(3, 3, 1.0);
  Triangles t = g.triangles;
  t[1][2] = 9;
  EXPECT_TRUE(
      testing::Contains(testing::ErrorOf([&] { CotangentLaplacian(g.v, t); }), "triangle 1: vertex 9"));
}

TEST(ConnectedComponents, CountsSeparateGridsAndIsolatedVertices) {
  const auto g = MakeGrid(4, 3, 1.0);
  Eigen::MatrixX3d v(2 * g.v.rows() + 1, 3);
  v << g.v, g.v.rowwise() + Eigen::RowVector3d(10, 0, 0), Eigen::RowVector3d(0, 0, 5);
  Triangles t = g.triangles;
  for (auto tri : g.triangles) t.push_back({tri[0] + 12, tri[1] + 12, tri[2] + 12});
  std::vector<int> comp;
  EXPECT_EQ(ConnectedComponents(static_cast<int>(v.rows()), t, &comp), 3);
  EXPECT_EQ(comp[0], 0);
  EXPECT_EQ(comp[11], 0);
  EXPECT_EQ(comp[12], 1);
  EXPECT_EQ(comp[24], 2);
}

// CGAL's exact method with an inexact-constructions kernel (EPICK) loses a
// few wavefront windows on a perfectly regular grid, where many paths pass
// exactly through vertices and along edges: there it is up to 0.25 % long
// (measured 0.26 mm at 140 mm on a 30 x 50 grid of 10 mm). An exact kernel
// with square roots fixes it but is orders of magnitude slower. A 1 mm
// jitter (which keeps the surface, so the known answer) removes the
// degeneracy; suit meshes are never that regular.
void JitterInPlane(body_testing::GridMesh* g, double amount, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-amount, amount);
  for (int y = 1; y + 1 < g->ny; ++y)
    for (int x = 1; x + 1 < g->nx; ++x) g->v.row(g->id(x, y)) += Eigen::RowVector3d(u(rng), u(rng), 0);
}

struct Errors {
  double max_abs = 0, max_rel = 0, mean_rel = 0;
};

// `truth(i)`: the known distance of vertex i. Relative errors are taken
// beyond 3 edge lengths (`far`), where the heat method's smoothing of the
// distance's kink at the source no longer dominates.
template <class Truth>
Errors Compare(const std::vector<double>& d, int n, Truth truth, double far) {
  Errors e;
  int cnt = 0;
  for (int i = 0; i < n; ++i) {
    const double t = truth(i);
    e.max_abs = std::max(e.max_abs, std::abs(d[i] - t));
    if (t > far) {
      e.max_rel = std::max(e.max_rel, std::abs(d[i] - t) / t);
      e.mean_rel += std::abs(d[i] - t) / t;
      ++cnt;
    }
  }
  e.mean_rel /= std::max(cnt, 1);
  return e;
}

TEST(Geodesic, FlatGridGivesEuclideanDistances) {
  auto g = MakeGrid(30, 50, 10.0, true);
  JitterInPlane(&g, 1.0, 3);
  const int n = static_cast<int>(g.v.rows());
  for (const int src : {g.id(13, 22), g.id(0, 7), g.id(29, 49)}) {  // interior, boundary, corner
    auto truth = [&](int i) { return (g.v.row(i) - g.v.row(src)).norm(); };
    const Errors exact =
        Compare(GeodesicDistances(g.v, g.triangles, {src}, GeodesicMethod::kExact), n, truth, 30);
    const Errors heat =
        Compare(GeodesicDistances(g.v, g.triangles, {src}, GeodesicMethod::kHeat), n, truth, 30);
    // Exact: straight lines on a flat convex mesh, to rounding.
    EXPECT_LT(exact.max_abs, 1e-9) << src;
    // The heat method (CGAL's time step, intrinsic Delaunay): measured mean
    // relative error 0.9–1.2 %, worst 5–10 % next to the boundary (it has no
    // boundary correction).
    EXPECT_LT(heat.mean_rel, 0.03) << src;
    EXPECT_LT(heat.max_rel, 0.15) << src;
    std::printf("[ geodesic ] flat grid, source %d: heat mean rel %.4f, max %.4f\n", src, heat.mean_rel,
                heat.max_rel);
  }
}

// Coincident vertices (corners a registration could not place apart) and a
// bowtie vertex (two fans) must neither hang CGAL nor spoil the distances
// elsewhere: the degenerate triangles are left out and the bowtie duplicated,
// so a sheet joined only through it is a piece of its own (unreachable unless
// it holds a source; GeodesicMatrix falls back to Euclidean distances there).
TEST(Geodesic, DegenerateTrianglesAndBowtiesAreHandled) {
  auto g = MakeGrid(12, 10, 10.0, true);
  // collapse one vertex onto its neighbour: its triangles become degenerate
  const int a = g.id(5, 5), b = g.id(6, 5);
  g.v.row(a) = g.v.row(b);
  // a second sheet touching the grid at one corner vertex only (a bowtie)
  const int c0 = g.id(11, 9);
  const int n0 = static_cast<int>(g.v.rows());
  g.v.conservativeResize(n0 + 2, 3);
  g.v.row(n0) = g.v.row(c0) + Eigen::RowVector3d(10, 0, 0);
  g.v.row(n0 + 1) = g.v.row(c0) + Eigen::RowVector3d(0, 10, 0);
  g.triangles.push_back({c0, n0, n0 + 1});
  const int src = g.id(0, 0);
  for (const GeodesicMethod m : {GeodesicMethod::kExact, GeodesicMethod::kHeat}) {
    const std::vector<double> d = GeodesicDistances(g.v, g.triangles, {src}, m);
    const double far = (g.v.row(g.id(11, 0)) - g.v.row(src)).norm();
    EXPECT_NEAR(d[g.id(11, 0)], far, m == GeodesicMethod::kExact ? 1e-6 : 0.1 * far);
    EXPECT_TRUE(std::isfinite(d[c0]));
    EXPECT_TRUE(d[n0] == kUnreachable || d[n0] > d[c0]);
  }
}

TEST(Geodesic, MultipleSourcesGiveTheNearest) {
  auto g = MakeGrid(12, 5, 10.0);
  JitterInPlane(&g, 1.0, 4);
  const std::vector<int> src = {g.id(0, 2), g.id(11, 2)};
  const std::vector<double> d = GeodesicDistances(g.v, g.triangles, src);
  for (int i = 0; i < g.v.rows(); ++i) {
    const double e = std::min((g.v.row(i) - g.v.row(src[0])).norm(), (g.v.row(i) - g.v.row(src[1])).norm());
    EXPECT_NEAR(d[i], e, 1e-9);
  }
}

TEST(Geodesic, CylinderGivesUnrolledDistances) {
  // A prism of 24 flat facets is developable: its geodesics are straight
  // lines in the unrolled strip (a chord's width per facet), going round
  // either way.
  const auto c = MakeCylinder(24, 16, 120.0, 25.0);
  const int n = static_cast<int>(c.v.rows());
  const int src = c.id(0, 5);
  auto truth = [&](int i) {
    const int a = i % c.around, da = std::min(a, c.around - a);
    return std::hypot(da * c.chord, c.v(i, 2) - c.v(src, 2));
  };
  const std::vector<double> d = GeodesicDistances(c.v, c.triangles, {src}, GeodesicMethod::kExact);
  const Errors exact = Compare(d, n, truth, 90);
  const Errors heat =
      Compare(GeodesicDistances(c.v, c.triangles, {src}, GeodesicMethod::kHeat), n, truth, 90);
  int wrong = 0;
  for (int i = 0; i < n; ++i) wrong += std::abs(d[i] - truth(i)) > 1e-9;
  // Every vertex of a prism has an angle sum of exactly 2π; with inexact
  // constructions CGAL takes a few of them for saddles and bends paths
  // around them: measured 9 of 384 vertices up to 0.08 % long (a jitter does
  // not help here, see above). Good to ~1e-3 relative, not to rounding.
  EXPECT_LT(exact.max_rel, 2e-3);
  EXPECT_LT(wrong, n / 20);
  // The heat method is worst along the two open rims (no boundary
  // correction): measured mean 2.4 %, worst 18 %.
  EXPECT_LT(heat.mean_rel, 0.05);
  EXPECT_LT(heat.max_rel, 0.25);
  RecordProperty("exact_cylinder_max_rel_err", std::to_string(exact.max_rel));
  RecordProperty("heat_cylinder_mean_rel_err", std::to_string(heat.mean_rel));
  RecordProperty("heat_cylinder_max_rel_err", std::to_string(heat.max_rel));
  std::printf(
      "[ geodesic ] cylinder: exact max rel %.5f (%d of %d vertices off), heat mean rel %.4f, max %.4f\n",
      exact.max_rel, wrong, n, heat.mean_rel, heat.max_rel);
}

TEST(Geodesic, ComponentsWithoutASourceAreUnreachable) {
  const auto g = MakeGrid(4, 3, 1.0);
  Eigen::MatrixX3d v(2 * g.v.rows(), 3);
  v << g.v, g.v.rowwise() + Eigen::RowVector3d(10, 0, 0);
  Triangles t = g.triangles;
  for (auto tri : g.triangles) t.push_back({tri[0] + 12, tri[1] + 12, tri[2] + 12});
  for (GeodesicMethod m : {GeodesicMethod::kExact, GeodesicMethod::kHeat}) {
    const std::vector<double> d = GeodesicDistances(v, t, {0}, m);
    EXPECT_EQ(d[0], 0);
    EXPECT_NEAR(d[3], 3, m == GeodesicMethod::kExact ? 1e-9 : 0.2);
    for (int i = 12; i < 24; ++i) EXPECT_EQ(d[i], kUnreachable);
  }
  EXPECT_TRUE(testing::Contains(testing::ErrorOf([&] { GeodesicDistances(v, t, {24}); }), "out of range"));
}

}  // namespace
}  // namespace suitcap
