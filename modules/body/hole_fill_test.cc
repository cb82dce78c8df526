// Hole filling (eq. 8–10) on a 30 x 50 grid of 24 mm squares (1500
// vertices, the size of a suit): a smooth known displacement field over 150
// frames with 30 % of the entries hidden is recovered to a stated error, the
// observed entries come back bit for bit, windows of a 400-frame sequence
// blend without a jump, and components without (enough) observations are
// handled as documented.
#include "body/hole_fill.h"

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <numbers>
#include <random>

#include "body/mesh_ops.h"
#include "body/test_models.h"
#include "util/testing.h"

namespace suitcap {
namespace {

using body_testing::MakeGrid;
constexpr double kPi = std::numbers::pi;

// A breathing-like field (mm): smooth in space (wavelengths 700–1200 mm,
// a 200 mm Gaussian bump) and time (periods 70–110 frames).
Eigen::Vector3d Field(const Eigen::Vector3d& p, int t) {
  const double x = p.x(), y = p.y();
  return {4 * std::sin(2 * kPi * x / 696) * std::cos(kPi * y / 1176) * std::sin(2 * kPi * t / 90.0),
          3 * std::cos(2 * kPi * (x + y) / 800) * std::sin(2 * kPi * t / 70.0 + 1),
          6 * std::exp(-(std::pow(x - 350, 2) + std::pow(y - 600, 2)) / (2 * 200.0 * 200.0)) *
              (0.5 + 0.5 * std::sin(2 * kPi * t / 110.0))};
}

struct Case {
  body_testing::GridMesh grid = MakeGrid(30, 50, 24.0);
  Eigen::SparseMatrix<double> laplacian = CotangentLaplacian(grid.v, grid.triangles);
  DisplacementField truth, observed;

  // `hidden`: fraction of entries hidden at random; `hole`: also hide a
  // 150 mm disk around (350, 600) for frames [40, 100).
  Case(int frames, double hidden, bool hole, unsigned seed) {
    const int n = static_cast<int>(grid.v.rows());
    truth = DisplacementField(frames, n);
    std::mt19937 rng(seed);
    std::bernoulli_distribution hide(hidden);
    observed = DisplacementField(frames, n);
    for (int k = 0; k < frames; ++k) {
      for (int i = 0; i < n; ++i) {
        truth.at(k, i) = Field(grid.v.row(i).transpose(), k);
        const bool in_hole =
            hole && k >= 40 && k < 100 && (grid.v.row(i) - Eigen::RowVector3d(350, 600, 0)).norm() < 150;
        if (!hide(rng) && !in_hole) {
          observed.observed[observed.index(k, i)] = 1;
          observed.at(k, i) = truth.at(k, i);
        }
      }
    }
    truth.observed.assign(truth.observed.size(), 1);
  }

  // RMS and max error (mm) over the hidden entries.
  std::pair<double, double> HiddenError(const DisplacementField& filled) const {
    double s = 0, mx = 0;
    long long cnt = 0;
    for (int k = 0; k < truth.num_frames; ++k) {
      for (int i = 0; i < truth.num_vertices; ++i) {
        if (observed.is_observed(k, i)) continue;
        const double e = (filled.at(k, i) - truth.at(k, i)).norm();
        s += e * e;
        mx = std::max(mx, e);
        ++cnt;
      }
    }
    return {std::sqrt(s / std::max<long long>(cnt, 1)), mx};
  }
};

HoleFillOptions Opts(SpatialEnergy e) {
  HoleFillOptions o;
  o.spatial = e;
  return o;
}

TEST(HoleFill, RecoversASmoothFieldWith30PercentHidden) {
  const Case c(150, 0.3, false, 1);
  for (SpatialEnergy e : {SpatialEnergy::kDirichlet, SpatialEnergy::kBilaplacian}) {
    const HoleFiller filler(c.laplacian, Opts(e));
    HoleFillReport rep;
    const DisplacementField out = filler.Fill(c.observed, &rep);
    ASSERT_EQ(rep.windows.size(), 1u);
    const auto [rms, mx] = c.HiddenError(out);
    std::printf(
        "[ hole fill ] %s, 30%% hidden at random: hidden-entry error rms %.4f mm, max %.4f mm; "
        "%lld unknowns, assemble %.3f s, factor %.3f s, solve %.3f s, total %.3f s\n",
        SpatialEnergyName(e), rms, mx, rep.unknowns, rep.assemble_seconds, rep.factor_seconds,
        rep.solve_seconds, rep.total_seconds);
    // The field's amplitude is 3–6 mm; an isolated hidden entry is
    // interpolated from its neighbours in space and time.
    EXPECT_LT(rms, 0.05) << SpatialEnergyName(e);
    EXPECT_LT(mx, 0.5) << SpatialEnergyName(e);
    // Observed entries come back exactly.
    for (size_t q = 0; q < c.observed.observed.size(); ++q) {
      if (!c.observed.observed[q]) continue;
      for (int d = 0; d < 3; ++d) ASSERT_EQ(out.xyz[3 * q + d], c.observed.xyz[3 * q + d]);
    }
  }
}

TEST(HoleFill, RecoversALargeHoleOverSixtyFrames) {
  // The bump's centre is hidden for 60 frames (a region the cameras miss).
  const Case c(150, 0.3, true, 2);
  for (SpatialEnergy e : {SpatialEnergy::kDirichlet, SpatialEnergy::kBilaplacian}) {
    const HoleFiller filler(c.laplacian, Opts(e));
    HoleFillReport rep;
    const DisplacementField out = filler.Fill(c.observed, &rep);
    const auto [rms, mx] = c.HiddenError(out);
    std::printf(
        "[ hole fill ] %s, 30%% hidden + a 150 mm hole for 60 frames: rms %.4f mm, max %.4f mm, "
        "total %.3f s\n",
        SpatialEnergyName(e), rms, mx, rep.total_seconds);
    // The 6 mm bump under a 300 mm wide hole: harmonic interpolation
    // (dirichlet) flattens it more than the biharmonic one.
    EXPECT_LT(rms, 0.3) << SpatialEnergyName(e);
    EXPECT_LT(mx, e == SpatialEnergy::kDirichlet ? 2.5 : 1.0) << SpatialEnergyName(e);
  }
}

TEST(HoleFill, WindowsOfA400FrameSequenceBlendWithoutAJump) {
  const Case c(400, 0.3, false, 3);
  const HoleFiller windowed(c.laplacian, HoleFillOptions{});
  HoleFillReport rep;
  const DisplacementField out = windowed.Fill(c.observed, &rep);
  ASSERT_EQ(rep.windows.size(), 4u);
  // The whole sequence in one window: the reference without borders.
  HoleFillOptions one;
  one.window = 400;
  one.overlap = 0;
  const DisplacementField ref = HoleFiller(c.laplacian, one).Fill(c.observed);

  // Frames next to a window's first or last frame (where one window's
  // influence starts or ends) vs all others.
  std::vector<char> border(400, 0);
  for (auto [a, b] : rep.windows) {
    for (int t : {a, b - 1})
      for (int d = -2; d <= 2; ++d)
        if (t + d > 0 && t + d < 399 && t > 0 && t < 399) border[t + d] = 1;
  }
  double acc_border = 0, acc_inside = 0, diff_ref = 0;
  for (int i = 0; i < out.num_vertices; ++i) {
    for (int t = 1; t + 1 < 400; ++t) {
      const double a = (out.at(t - 1, i) - 2 * out.at(t, i) + out.at(t + 1, i)).norm();
      double& acc = border[t] ? acc_border : acc_inside;
      acc = std::max(acc, a);
      diff_ref = std::max(diff_ref, (out.at(t, i) - ref.at(t, i)).norm());
    }
  }
  std::printf(
      "[ hole fill ] 400 frames, %zu windows: max |second difference| at borders %.4f, inside %.4f mm; "
      "max difference to one 400-frame window %.4f mm\n",
      rep.windows.size(), acc_border, acc_inside, diff_ref);
  EXPECT_LE(acc_border, acc_inside);
  // Windowing changes the solution by far less than the field's amplitude.
  EXPECT_LT(diff_ref, 0.05);
  const auto [rms, mx] = c.HiddenError(out);
  EXPECT_LT(rms, 0.05);
}

TEST(HoleFill, OneWindowOf1500VerticesFillsItsHoles) {
  // Issue 6's size: one 150-frame window of ~1500 vertices. Its speed target
  // (<= 0.5 s on 2 cores) is a benchmark's (python -m suitcap.body.bench);
  // here the printed times are for a person and the errors are checked. The
  // cost grows with the free entries and with how they
  // cluster: random 30–70 % hidden, and one half of the mesh hidden in every
  // frame (the back of a body seen from the front only). The direct factor
  // takes seconds on the large cases, PCG (auto's choice for them) a
  // fraction (docs/body.md "Measured"). SUITCAP_SLOW_TESTS=1 runs every
  // scenario and the direct solver too; by default the first two with the
  // default (auto) solver.
  struct Scenario {
    const char* name;
    double hidden;
    bool half;
  };
  const bool slow = std::getenv("SUITCAP_SLOW_TESTS") != nullptr;
  int run = 0;
  for (const Scenario sc : {Scenario{"30% random", 0.3, false}, Scenario{"70% random", 0.7, false},
                            Scenario{"50% random", 0.5, false}, Scenario{"half the mesh + 30%", 0.3, true}}) {
    if (!slow && run++ == 2) break;
    Case c(150, sc.hidden, false, 5);
    if (sc.half) {
      for (int k = 0; k < 150; ++k)
        for (int i = 0; i < c.observed.num_vertices; ++i)
          if (c.grid.v(i, 0) > 350) c.observed.observed[c.observed.index(k, i)] = 0;
    }
    for (SpatialEnergy e : {SpatialEnergy::kDirichlet, SpatialEnergy::kBilaplacian}) {
      for (HoleFillSolver solver : {HoleFillSolver::kAuto, HoleFillSolver::kDirect}) {
        if (solver == HoleFillSolver::kDirect && !slow) continue;
        HoleFillOptions o = Opts(e);
        o.solver = solver;
        HoleFillReport rep;
        const DisplacementField out = HoleFiller(c.laplacian, o).Fill(c.observed, &rep);
        const auto [rms, mx] = c.HiddenError(out);
        std::printf(
            "[ hole fill ] 150 x 1500, %-20s %-11s %-6s: %6lld unknowns, %s%s, %.3f s (assemble %.3f, "
            "factor %.3f, solve %.3f); hidden rms %.3f mm, max %.3f mm\n",
            sc.name, SpatialEnergyName(e), HoleFillSolverName(solver), rep.unknowns,
            rep.pcg_windows ? "pcg " : "direct",
            rep.pcg_windows ? std::to_string(rep.pcg_max_iterations).c_str() : "", rep.total_seconds,
            rep.assemble_seconds, rep.factor_seconds, rep.solve_seconds, rms, mx);
        // Random holes, measured: hidden rms 0.004-0.026 mm, max 0.15-0.54
        // mm (the field's amplitude is 3-6 mm; 70 % hidden leaves wider
        // gaps). Half the mesh hidden in every frame is there for the cost:
        // nothing observes that half (rms 1.6 mm).
        if (!sc.half) {
          EXPECT_LT(rms, 0.1) << sc.name << " " << SpatialEnergyName(e);
          EXPECT_LT(mx, 1.5) << sc.name << " " << SpatialEnergyName(e);
        }
      }
    }
  }
}

TEST(HoleFill, PcgAgreesWithTheDirectSolve) {
  // Scattered and clustered holes (the disk hidden for 60 frames).
  const Case c(150, 0.3, true, 6);
  for (SpatialEnergy e : {SpatialEnergy::kDirichlet, SpatialEnergy::kBilaplacian}) {
    HoleFillOptions o = Opts(e);
    o.solver = HoleFillSolver::kDirect;
    HoleFillReport rd, rp;
    const DisplacementField d = HoleFiller(c.laplacian, o).Fill(c.observed, &rd);
    o.solver = HoleFillSolver::kPcg;
    o.pcg_tolerance = 1e-9;
    const DisplacementField p = HoleFiller(c.laplacian, o).Fill(c.observed, &rp);
    EXPECT_EQ(rd.direct_windows, 1);
    EXPECT_EQ(rp.pcg_windows, 1);
    double worst = 0;
    for (size_t q = 0; q < d.xyz.size(); ++q) worst = std::max(worst, std::abs(d.xyz[q] - p.xyz[q]));
    // pcg_tolerance 1e-9 on the residual; the field is O(5 mm).
    EXPECT_LT(worst, 1e-4) << SpatialEnergyName(e);
    std::printf("[ hole fill ] %s, pcg (%d iterations) vs direct: max difference %.2e mm\n",
                SpatialEnergyName(e), rp.pcg_max_iterations, worst);
  }
}

TEST(HoleFill, WindowLayout) {
  using W = std::vector<std::pair<int, int>>;
  EXPECT_EQ(HoleFiller::Windows(0, 150, 50), W{});
  EXPECT_EQ(HoleFiller::Windows(80, 150, 50), (W{{0, 80}}));
  EXPECT_EQ(HoleFiller::Windows(150, 150, 50), (W{{0, 150}}));
  EXPECT_EQ(HoleFiller::Windows(250, 150, 50), (W{{0, 150}, {100, 250}}));
  EXPECT_EQ(HoleFiller::Windows(151, 150, 50), (W{{0, 150}, {1, 151}}));
  const W w = HoleFiller::Windows(1000, 150, 50);
  ASSERT_EQ(w.size(), 10u);
  EXPECT_EQ(w.front().first, 0);
  EXPECT_EQ(w.back().second, 1000);
  for (size_t k = 1; k < w.size(); ++k) {
    EXPECT_EQ(w[k].second - w[k].first, 150);
    EXPECT_GE(w[k - 1].second - w[k].first, 50);  // overlap at least 50
  }
}

TEST(HoleFill, ComponentsWithoutEnoughObservations) {
  // Two grids: the second is observed never / in one frame only.
  const auto g = MakeGrid(6, 5, 24.0);
  const int n1 = static_cast<int>(g.v.rows());
  Eigen::MatrixX3d v(2 * n1, 3);
  v << g.v, g.v.rowwise() + Eigen::RowVector3d(500, 0, 0);
  Triangles t = g.triangles;
  for (auto tri : g.triangles) t.push_back({tri[0] + n1, tri[1] + n1, tri[2] + n1});
  const HoleFiller filler(CotangentLaplacian(v, t), HoleFillOptions{});
  for (int mode = 0; mode < 2; ++mode) {
    DisplacementField f(20, 2 * n1);
    for (int k = 0; k < 20; ++k) {
      for (int i = 0; i < 2 * n1; ++i) {
        const bool second = i >= n1;
        if ((!second && i % 3 != 0) || (second && mode == 1 && k == 5 && i % 2 == 0)) {
          f.observed[f.index(k, i)] = 1;
          f.at(k, i) = Eigen::Vector3d(1.0 + 0.1 * k, -2.0, 0.5);
        }
      }
    }
    HoleFillReport rep;
    const DisplacementField out = filler.Fill(f, &rep);
    if (mode == 0) {
      EXPECT_EQ(rep.zero_components, 1);
      EXPECT_EQ(rep.weak_components, 0);
      for (int k = 0; k < 20; ++k) EXPECT_EQ(out.at(k, n1 + 3).norm(), 0);
    } else {
      // Observed in one frame: the smallest-norm minimiser is the constant
      // (1.5, -2, 0.5) in that frame, and bounded elsewhere.
      EXPECT_EQ(rep.zero_components, 0);
      EXPECT_EQ(rep.weak_components, 1);
      EXPECT_LT((out.at(5, n1 + 1) - Eigen::Vector3d(1.5, -2, 0.5)).norm(), 1e-3);
      for (int k = 0; k < 20; ++k) EXPECT_LT(out.at(k, n1 + 1).norm(), 10);
    }
    // The first grid sees a field linear in time and constant in space:
    // filled exactly.
    EXPECT_LT((out.at(7, 1) - Eigen::Vector3d(1.7, -2, 0.5)).norm(), 1e-6);
  }
}

TEST(HoleFill, BadInputsAreErrors) {
  const auto g = MakeGrid(4, 4, 10.0);
  const Eigen::SparseMatrix<double> l = CotangentLaplacian(g.v, g.triangles);
  HoleFillOptions o;
  o.overlap = 100;
  EXPECT_TRUE(testing::Contains(testing::ErrorOf([&] { HoleFiller(l, o); }), "'overlap'"));
  const HoleFiller filler(l, HoleFillOptions{});
  EXPECT_TRUE(
      testing::Contains(testing::ErrorOf([&] { filler.Fill(DisplacementField(3, 5)); }), "5 vertices"));
  DisplacementField f(3, 16);
  f.observed[4] = 1;
  f.xyz[12] = NAN;
  EXPECT_TRUE(
      testing::Contains(testing::ErrorOf([&] { filler.Fill(f); }), "vertex 4 in frame 0 is not finite"));
}

}  // namespace
}  // namespace suitcap
