// Hole filling of non-articulated displacements in the rest pose (paper §5.2,
// eq. 8–10).
//
// X = ΔṼ stacked over K frames (K x N x 3; N = the rest mesh's vertices) is
// observed at some entries (inverse-skinned labeled points). The missing
// entries minimise, per window of frames and per coordinate,
//
//   L_spat(X) + w_T · L_temp(X)   subject to   X = D at the observed entries,
//
//   L_spat = Σ_k X_kᵀ S X_k          S = L (kDirichlet, the paper's eq. 9:
//                                      the Dirichlet energy XᵀLX) or S = LᵀL
//                                      (kBilaplacian: Σ_k ‖L X_k‖²)
//   L_temp = Σ_i Σ_k ‖X_{k−1,i} − 2 X_{k,i} + X_{k+1,i}‖²   (eq. 10)
//
// with L the rest mesh's cotangent Laplacian (mesh_ops.h) and w_T = 100. The
// observed entries are eliminated (only the free entries are unknowns: the
// constraints hold exactly), leaving one sparse SPD system per window,
//   H_ff X_f = −H_fc D,   H = I_K ⊗ S + w_T (ΔᵀΔ ⊗ I_N),
// factored once with CHOLMOD (supernodal Cholesky, METIS/AMD ordering) and
// solved for the three coordinates at once (or by PCG, below).
//
// Windows (paper: 150 frames overlapping by 50): a sequence of K ≤ window
// frames is one window; longer ones get n = ⌈(K − window)/(window − overlap)⌉
// + 1 windows of `window` frames, spaced evenly (so the overlaps are at
// least `overlap`). Each window's solution is weighted by a cosine ramp
// 0 → 1 over its first `overlap` frames and 1 → 0 over its last (not at the
// sequence's ends), and the weighted solutions are normalised: with overlaps
// of exactly `overlap` frames the two ramps sum to one, so this is the
// paper's blend of the overlapping frames, and it is C¹-smooth in time.
//
// Solvers. The factor of H_ff fills in like a 3-D problem (the free entries
// of a surface x time window form a 3-D-like graph): 0.1 s for 30 % of a
// 150 x 1500 window hidden at random, 5 s for 70 %, 9 s for half the mesh
// hidden (6e10 flops). The per-vertex temporal blocks of H_ff (w_T ΔᵀΔ
// restricted to the vertex's free frames, plus S_ii) dominate it (w_T =
// 100), so conjugate gradients preconditioned by their banded, fill-free
// CHOLMOD factor converge in 7–30 iterations for scattered holes (0.07–0.5
// s) and ~140 for half the mesh (1.4 s; dirichlet). kAuto (the default)
// solves windows of at most direct_max_unknowns directly, larger ones by
// PCG; PCG that does not converge falls back to the direct solve.
//
// When the system is singular. H's null space on a connected mesh component
// is X_{k,i} = a + b·k (constant in space, linear in time), so a component
// needs observations in two different frames of the window (or, for a window
// of ≤ 2 frames, where there is no temporal term, in every frame):
// * a component with no observation in the window gets zero displacement
//   (the articulated model alone; HoleFillReport::zero_components counts it);
// * a component observed in too few frames gets a tiny Tikhonov term
//   ε‖X‖² on its free entries (ε = 1e-8 × the largest diagonal entry of H),
//   which picks the smallest-norm solution among the minimisers
//   (HoleFillReport::weak_components).
#pragma once

#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace suitcap {

// How a window's system is solved (see "Solvers" above).
enum class HoleFillSolver {
  kAuto,    // direct for small windows (direct_max_unknowns), else PCG
  kDirect,  // CHOLMOD supernodal Cholesky of H_ff
  kPcg,     // conjugate gradients, preconditioned by H_ff's per-vertex temporal blocks
};
const char* HoleFillSolverName(HoleFillSolver s);  // "auto", "direct", "pcg"
bool HoleFillSolverFromName(const std::string& name, HoleFillSolver* s);

enum class SpatialEnergy {
  kDirichlet,    // X_kᵀ L X_k (paper eq. 9)
  kBilaplacian,  // ‖L X_k‖²
};
const char* SpatialEnergyName(SpatialEnergy e);  // "dirichlet", "bilaplacian"
bool SpatialEnergyFromName(const std::string& name, SpatialEnergy* e);

struct HoleFillOptions {
  // Paper w_T: weight of the temporal term (eq. 8).
  double w_temporal = 100;
  // Paper: windows of 150 frames ...
  int window = 150;
  // ... overlapping by 50 frames (at most window / 2).
  int overlap = 50;
  // The spatial energy (see above).
  SpatialEnergy spatial = SpatialEnergy::kDirichlet;
  // Windows solved in parallel.
  int num_threads = 1;
  // The solver, and for kAuto the most unknowns (free entries per
  // coordinate) of a window solved directly.
  HoleFillSolver solver = HoleFillSolver::kAuto;
  int direct_max_unknowns = 30000;
  // PCG stops at this residual ‖r‖/‖b‖ per coordinate, or after
  // pcg_max_iterations (then: a direct solve). 1e-6: within 0.02 mm (p99
  // 0.008 mm) of the 1e-9 solution on a 2821-vertex studio window, in 48
  // iterations instead of 122; 1e-9: ~1e-5 mm.
  double pcg_tolerance = 1e-6;
  int pcg_max_iterations = 2000;

  bool Check(std::string* error) const;
};

// K frames x N vertices of 3-vectors, frame-major: entry (k, i) is
// xyz[3 (k N + i) + c]; observed[k N + i] != 0 where it holds data.
struct DisplacementField {
  int num_frames = 0;
  int num_vertices = 0;
  std::vector<double> xyz;
  std::vector<uint8_t> observed;

  DisplacementField() = default;
  DisplacementField(int frames, int vertices)
      : num_frames(frames),
        num_vertices(vertices),
        xyz(3 * static_cast<size_t>(frames) * vertices, 0.0),
        observed(static_cast<size_t>(frames) * vertices, 0) {}
  size_t index(int k, int i) const { return static_cast<size_t>(k) * num_vertices + i; }
  Eigen::Map<Eigen::Vector3d> at(int k, int i) { return Eigen::Map<Eigen::Vector3d>(&xyz[3 * index(k, i)]); }
  Eigen::Map<const Eigen::Vector3d> at(int k, int i) const {
    return Eigen::Map<const Eigen::Vector3d>(&xyz[3 * index(k, i)]);
  }
  bool is_observed(int k, int i) const { return observed[index(k, i)] != 0; }
};

struct HoleFillReport {
  std::vector<std::pair<int, int>> windows;  // [first, last + 1) frames of each window
  long long unknowns = 0;                    // free entries (per coordinate), all windows
  int zero_components = 0;                   // (component, window) pairs left at zero displacement
  int weak_components = 0;                   // (component, window) pairs regularised (see above)
  int direct_windows = 0;                    // windows solved by CHOLMOD's Cholesky of H_ff ...
  int pcg_windows = 0;                       // ... and by PCG
  int pcg_max_iterations = 0;                // the most PCG iterations of a window
  double assemble_seconds = 0;               // summed over windows (CPU time of the worker threads)
  double factor_seconds = 0;
  double solve_seconds = 0;
  double total_seconds = 0;  // wall time of Fill
};

class HoleFiller {
 public:
  // `laplacian`: N x N cotangent Laplacian of the rest mesh (CotangentLaplacian);
  // its sparsity defines the mesh's connected components.
  HoleFiller(const Eigen::SparseMatrix<double>& laplacian, const HoleFillOptions& options);

  // The filled field: observed entries are returned bit for bit, every other
  // entry is the blended window solution. Throws Error for a field whose
  // size does not match the Laplacian, non-finite observed data, or a
  // factorisation failure.
  DisplacementField Fill(const DisplacementField& field, HoleFillReport* report = nullptr) const;

  // The windows of a K-frame sequence, as [first, last + 1).
  static std::vector<std::pair<int, int>> Windows(int num_frames, int window, int overlap);

  int num_vertices() const { return static_cast<int>(spatial_.rows()); }

 private:
  struct WindowSolution;
  WindowSolution SolveWindow(const DisplacementField& field, int first, int last, int threads) const;

  HoleFillOptions options_;
  Eigen::SparseMatrix<double> spatial_;  // S (column-major, symmetric)
  std::vector<int> component_;
  int num_components_ = 0;
};

}  // namespace suitcap
