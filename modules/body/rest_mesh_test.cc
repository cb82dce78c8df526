// FillHoles on an open tube (a triangulated cylinder, radius 150 mm, like a
// torso) with holes punched into it: the punched holes are filled, the two
// ends (marked as openings) stay open, and the result is an oriented
// 2-manifold with the tube's Euler characteristic.
#include "body/rest_mesh.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <map>
#include <numbers>
#include <set>

#include "util/testing.h"

namespace suitcap {
namespace {

constexpr double kRadius = 150;
constexpr int kAround = 40, kRows = 16;  // 23.6 mm around, 25 mm up
constexpr double kStep = 25;
const double kCircumference = 2 * std::numbers::pi * kRadius;

struct Tube {
  Eigen::MatrixX3d v;
  std::vector<std::array<int, 3>> tris;
  std::vector<int> opening;  // 0 bottom ring, 1 top ring, -1 else
};

int Id(int i, int j) { return j * kAround + (i % kAround + kAround) % kAround; }

// Triangles clockwise seen from outside (as the actor model's quads).
Tube MakeTube() {
  Tube t;
  t.v.resize(kAround * (kRows + 1), 3);
  t.opening.assign(t.v.rows(), -1);
  for (int j = 0; j <= kRows; ++j) {
    for (int i = 0; i < kAround; ++i) {
      const double a = 2 * std::numbers::pi * i / kAround;
      t.v.row(Id(i, j)) = Eigen::RowVector3d(kRadius * std::cos(a), kRadius * std::sin(a), kStep * j);
      if (j == 0) t.opening[Id(i, j)] = 0;
      if (j == kRows) t.opening[Id(i, j)] = 1;
    }
  }
  for (int j = 0; j < kRows; ++j) {
    for (int i = 0; i < kAround; ++i) {
      t.tris.push_back({Id(i, j), Id(i, j + 1), Id(i + 1, j + 1)});
      t.tris.push_back({Id(i, j), Id(i + 1, j + 1), Id(i + 1, j)});
    }
  }
  return t;
}

// Removes the triangles of the cells (i, j) .. (i + w − 1, j + h − 1): a
// hole of perimeter 2 (w + h) cells.
void Punch(Tube* t, int i0, int j0, int w, int h) {
  std::vector<std::array<int, 3>> kept;
  for (size_t f = 0; f < t->tris.size(); ++f) {
    const int cell = static_cast<int>(f / 2), i = cell % kAround, j = cell / kAround;
    if (!(i >= i0 && i < i0 + w && j >= j0 && j < j0 + h)) kept.push_back(t->tris[f]);
  }
  t->tris.swap(kept);
}

// Every directed edge once; returns V − E + F.
long CheckOrientedManifold(const std::vector<std::array<int, 3>>& all) {
  std::map<std::pair<int, int>, int> directed;
  std::set<std::pair<int, int>> undirected;
  std::set<int> used;
  for (const auto& t : all) {
    for (int k = 0; k < 3; ++k) {
      const int a = t[k], b = t[(k + 1) % 3];
      EXPECT_EQ(++directed[std::pair(a, b)], 1) << "directed edge " << a << "->" << b << " twice";
      undirected.insert({std::min(a, b), std::max(a, b)});
      used.insert(a);
    }
  }
  return static_cast<long>(used.size()) - static_cast<long>(undirected.size()) +
         static_cast<long>(all.size());
}

TEST(FillHoles, FillsThePunchedHolesAndKeepsTheOpenings) {
  Tube t = MakeTube();
  Punch(&t, 3, 4, 1, 1);  // one cell: a 4-gon
  Punch(&t, 15, 8, 2, 1);
  Punch(&t, 30, 11, 2, 2);  // 8-gon with an inner vertex removed
  const HoleFillingResult r = FillHoles(t.v, t.tris, t.opening);
  EXPECT_EQ(r.holes_filled, 3);
  EXPECT_EQ(r.holes_failed, 0);
  // a k-gon takes k − 2 triangles: 2 + 4 + 6
  EXPECT_EQ(r.triangles.size(), 12u);
  ASSERT_EQ(r.open_loops.size(), 2u);
  for (size_t l = 0; l < 2; ++l) {
    EXPECT_EQ(r.open_loops[l].size(), static_cast<size_t>(kAround));
    EXPECT_NEAR(r.open_loop_lengths_mm[l], kCircumference, 0.01 * kCircumference);
    const int ring = t.opening[r.open_loops[l][0]];
    for (int v : r.open_loops[l]) EXPECT_EQ(t.opening[v], ring);
  }
  std::vector<std::array<int, 3>> all = t.tris;
  all.insert(all.end(), r.triangles.begin(), r.triangles.end());
  // (The 2 x 2 hole's inner vertex is left unused; χ counts used vertices.)
  EXPECT_EQ(CheckOrientedManifold(all), 0) << "Euler characteristic of an open tube";
  // The fillings face the way the tube does (inwards), no fold-over.
  for (const auto& f : r.triangles) {
    const Eigen::Vector3d a = t.v.row(f[0]), b = t.v.row(f[1]), c = t.v.row(f[2]);
    const Eigen::Vector3d centre = (a + b + c) / 3, radial(centre.x(), centre.y(), 0);
    EXPECT_LT((b - a).cross(c - a).normalized().dot(radial.normalized()), -0.9);
  }
}

TEST(FillHoles, LoopsLongerThanTheLimitStayOpen) {
  Tube t = MakeTube();
  Punch(&t, 3, 4, 1, 1);   // ~97 mm
  Punch(&t, 20, 6, 4, 3);  // ~340 mm
  const HoleFillingResult r = FillHoles(t.v, t.tris, t.opening, 200);
  EXPECT_EQ(r.holes_filled, 1);
  EXPECT_EQ(r.triangles.size(), 2u);
  ASSERT_EQ(r.open_loops.size(), 3u);  // the two ends, then the big hole
  EXPECT_NEAR(r.open_loop_lengths_mm[2], 8 * 23.54 + 6 * kStep, 1);
}

TEST(FillHoles, UnmarkedEndsAreFilledToo) {
  Tube t = MakeTube();
  std::vector<int> none(t.opening.size(), -1);
  const HoleFillingResult r = FillHoles(t.v, t.tris, none);
  EXPECT_EQ(r.holes_filled, 2);
  EXPECT_TRUE(r.open_loops.empty());
  std::vector<std::array<int, 3>> all = t.tris;
  all.insert(all.end(), r.triangles.begin(), r.triangles.end());
  EXPECT_EQ(CheckOrientedManifold(all), 2) << "a closed sphere";
  // Only the bottom ring marked: the top is filled, the bottom stays open.
  std::vector<int> bottom = t.opening;
  for (int& o : bottom)
    if (o == 1) o = -1;
  const HoleFillingResult b = FillHoles(t.v, t.tris, bottom);
  EXPECT_EQ(b.holes_filled, 1);
  ASSERT_EQ(b.open_loops.size(), 1u);
  EXPECT_EQ(t.opening[b.open_loops[0][0]], 0);
}

TEST(FillHoles, RejectsBadInput) {
  const Tube t = MakeTube();
  auto tris = t.tris;
  tris[3][2] = static_cast<int>(t.v.rows());
  EXPECT_TRUE(testing::Contains(testing::ErrorOf([&] { FillHoles(t.v, tris, t.opening); }),
                                "triangles[3][2]: vertex"));
  std::vector<int> short_opening(t.opening.begin(), t.opening.end() - 1);
  EXPECT_TRUE(testing::Contains(testing::ErrorOf([&] { FillHoles(t.v, t.tris, short_opening); }),
                                "opening_of_vertex has"));
  Eigen::MatrixX3d nan = t.v;
  nan(5, 1) = std::nan("");
  EXPECT_TRUE(testing::Contains(testing::ErrorOf([&] { FillHoles(nan, t.tris, t.opening); }), "finite"));
  tris = t.tris;
  tris.push_back(tris[0]);
  EXPECT_TRUE(
      testing::Contains(testing::ErrorOf([&] { FillHoles(t.v, tris, t.opening); }), "oriented manifold"));
  tris = t.tris;
  tris[0] = {1, 1, 2};
  EXPECT_TRUE(
      testing::Contains(testing::ErrorOf([&] { FillHoles(t.v, tris, t.opening); }), "repeated vertex"));
}

}  // namespace
}  // namespace suitcap
