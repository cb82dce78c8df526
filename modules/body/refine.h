// Refinement of the actor model on a training sequence (paper §5.1 "Model
// refinement", eq. 5–7): the shape parameters Ṽ (rest vertices), J (joint
// rest positions) and W (skinning weights) and the per-frame poses Θ_k that
// minimise
//
//   L_A(Ṽ, J, W, Θ) = L_f(Ṽ, J, W, Θ) + λ_g L_g(W) + λ_J L_J(J)          (eq. 5)
//
//   L_f = 1/(Σ_k |P_k|) Σ_k Σ_{p_ik ∈ P_k} ρ(‖D_i(ṽ_i; J, W, θ_k) − p_ik‖²)   (eq. 6)
//   L_g = Σ_i Σ_j g_ij w_ij²                                                (eq. 7)
//   L_J = Σ_j ‖J_j − J⁰_j‖²
//
// with D_i the linear blend skinning of skinning.h, P_k the labeled points of
// training frame k, J⁰ the initial joints, and g_ij the geodesic distance (mm,
// on the initial rest mesh) from vertex i to the nearest vertex that has a
// non-zero initial weight for joint j (GeodesicMatrix below; 0 on the
// initial support of joint j).
//
// ρ(d²) = min(d², τ²), τ = outlier_mm: the paper's plain squared distance for
// every point closer than τ (30 mm; all of them on clean data, where this is
// eq. 6 exactly), a constant τ² for mislabels. Those "outliers" then drop out
// of the shape steps, which are plain least squares over the other points:
// each such step minimises an upper bound of L_A that touches it at the
// current parameters (majorise–minimise), so it cannot increase L_A.
//
// Scale (the paper, literally): L_f is a *mean* over all points (mm²), while
// L_g and L_J are *sums* over vertices and joints, with λ_g = 1000 and λ_J =
// 1 "when our spatial units are millimeters". On a training set of many
// points this makes the regularisers strong: moving a joint 20 mm costs 400
// mm² of λ_J L_J, while the whole fit error it could remove is a few mm² of
// the mean, so joints barely move at the paper's weights, and a weight on a
// joint outside the vertex's initial support costs λ_g g_ij w² (≈ 10⁴ mm² for
// w = 0.1 at 100 mm): W is in effect re-distributed within the initial
// support only. The defaults are the paper's; the figures measured on the
// synthetic tests, with these weights and with λ_g, λ_J divided by the number
// of points (equivalently L_f as a sum), are in docs/body.md "Refinement".
//
// Alternating scheme (paper: "we first calculate pose parameters θ_k for each
// frame. Then we optimize W, J, and Ṽ one by one, while keeping the other
// parameters fixed ... 50–100 iterations"). One round is:
//   1. poses: FitPose per frame (Ceres, Huber loss of `pose.huber_mm`, all
//      of the frame's points), warm-started from the previous round's pose of
//      that frame (round 1: RefineFrame::start_pose or RigidStartPose);
//      frames in parallel over `num_threads` threads. A frame keeps its old
//      pose if the new one has a larger L_f term (the Huber fit minimises a
//      different loss).
//   2. W: per vertex, the quadratic Σ_k ‖Σ_j w_j q_ijk − p_ik‖²/ΣP + λ_g Σ_j
//      g_ij w_j² (q_ijk = A_jk ṽ_i: the vertex carried by joint j in frame
//      k) over the joints allowed for the vertex — those with g_ij ≤
//      weight_radius_mm; the others stay 0 — subject to w ≥ 0 and Σ_j w_j = 1
//      exactly; normal equations accumulated over the frames where the vertex
//      is observed, solved by a primal active-set method (exact, a few
//      iterations on ≤ 16 unknowns).
//   3. J: given the rotations, the skinned vertices are affine in the joint
//      positions (o_j = o_parent + Rw_parent (J_j − J_parent)), so the step is
//      one linear least-squares problem in 3M unknowns plus λ_J L_J, solved
//      exactly from its normal equations (LDLT of 3M x 3M).
//   4. Ṽ: per vertex, Σ_k ‖M_ik ṽ + b_ik − p_ik‖² (D_i = M_ik x + b_ik):
//      3 unknowns, solved exactly from its 3 x 3 normal equations.
// Steps 2–4 are exact minimisers of convex quadratics, so Ceres (which the
// pose step uses) would only add iterations; each step's result is still
// compared with the old value and the old value kept if L_A would increase
// (it does not, up to rounding). Rounds repeat until L_A decreases by less
// than `min_relative_decrease` of its value in a round, or `max_rounds`.
//
// Vertices never observed in the training frames keep their initial Ṽ and
// W (RefineResult::unobserved_vertices counts them); joints keep a position
// constrained only by λ_J L_J and the vertices that observe them.
#pragma once

#include <Eigen/Core>
#include <array>
#include <functional>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "body/actor_model.h"
#include "body/mesh_ops.h"
#include "body/pose_fit.h"
#include "body/skinning.h"

namespace suitcap {

struct RefineOptions {
  // Paper λ_g: weight of the geodesic weight regulariser L_g (eq. 5, 7;
  // "λ_g = 1000 ... when our spatial units are millimeters"). >= 0.
  double lambda_g = 1000;
  // Paper λ_J: weight of the joint regulariser L_J (eq. 5; λ_J = 1). >= 0.
  double lambda_j = 1;
  // Rounds of the alternating scheme at most (paper: 50–100 were needed). >= 1.
  int max_rounds = 100;
  // Stop when a round decreases L_A by less than this fraction of its value
  // (the paper's "until the error decrease becomes negligible"). >= 0.
  double min_relative_decrease = 1e-4;
  // The W step lets vertex i weigh joint j only where g_ij <= this (mm); all
  // other weights stay 0 (they would cost λ_g g_ij w² anyway, and this keeps
  // each vertex's problem to a few unknowns). > 0.
  double weight_radius_mm = 200;
  // τ: a point farther than this from its skinned vertex counts τ² in L_f
  // and is left out of the shape steps (a mislabel; see above). > 0; use a
  // large value (e.g. 1e9) for the paper's untruncated L_f.
  double outlier_mm = 30;
  // How g is measured on the initial rest mesh (GeodesicMatrix).
  GeodesicMethod geodesic = GeodesicMethod::kExact;
  // Fewer labeled points than this in all frames together is an error (the
  // shape steps have 3N + 3M + N·M unknowns). >= 1.
  int min_points = 100;
  // The pose step's fit (Huber scale, prior, iterations); its own num_threads
  // is for Ceres inside one frame's fit and is best left at 1.
  PoseFitOptions pose;
  // Threads for the pose step (frames in parallel) and the shape steps
  // (vertices / frames in parallel). Results do not depend on it. >= 1.
  int num_threads = 1;

  // False with "'<field>': <what is expected>" in *error.
  bool Check(std::string* error) const;
};

// One training frame: labeled points p_ik (mm, world), one row per vertex id.
struct RefineFrame {
  std::vector<int> vertices;  // distinct vertex ids in [0, N)
  Eigen::MatrixX3d points;    // vertices.size() x 3, finite
  // Round 1's start pose for this frame (else RigidStartPose).
  std::optional<ActorPose> start_pose;
};

// L_A and its terms (as defined above) for one state.
struct RefineLoss {
  double loss = 0;      // L_A = fit + λ_g geodesic + λ_J joints
  double fit = 0;       // L_f (mm², mean over all points, outliers counted τ²)
  double geodesic = 0;  // L_g (mm, not multiplied by λ_g)
  double joints = 0;    // L_J (mm², not multiplied by λ_J)
  double rms_mm = 0;    // sqrt of the mean squared distance over the inliers
  int outliers = 0;     // points farther than outlier_mm
  int points = 0;       // all points (ΣP)
};

struct RefineRound {
  int round = 0;                                                   // 1, 2, ...
  double loss = 0, fit = 0, geodesic = 0, joints = 0, rms_mm = 0;  // after the round (RefineLoss)
  int outliers = 0;
  // L_A after each step of the round: poses, W, J, Ṽ (each <= the one before,
  // and step_loss[0] <= the previous round's loss).
  std::array<double, 4> step_loss{};
  double seconds = 0;       // wall time of the round ...
  double pose_seconds = 0;  // ... of which the pose step
};

struct RefineResult {
  explicit RefineResult(ActorModel m) : model(std::move(m)) {}
  // The refined model: Ṽ, J (positions), W refined; quads, triangles, joint
  // names and parents, suit name kept; provenance {"refined": {...}} notes the
  // rounds, the losses and the options, and keeps the initial provenance
  // under "initial".
  ActorModel model;
  std::vector<ActorPose> poses;  // Θ_k, one per training frame
  std::vector<RefineRound> rounds;
  Eigen::MatrixXd geodesic_mm;  // g (N x M, GeodesicMatrix of the initial model)
  RefineLoss initial;           // L_A of the initial model at the round-1 poses
  double initial_rms_mm = 0;    // = initial.rms_mm after round 1's pose step (the initial model)
  double final_rms_mm = 0;      // rms_mm of the last round
  int unobserved_vertices = 0;  // vertices in no training frame (kept as they were)
  int outliers = 0;             // points beyond outlier_mm at the end
  bool converged = false;       // stopped on min_relative_decrease (not max_rounds)
};

// g (N x M, mm): g_ij = the geodesic distance on the rest mesh of `initial`
// (its rest vertices and Triangles()) from vertex i to the nearest vertex
// with a non-zero weight for joint j, so 0 on joint j's support. The suit's
// seams are open (the mesh has several components): a vertex in a component
// without such a vertex, or in no triangle, gets the Euclidean rest distance
// to the nearest one instead (a lower bound of any path). A joint no vertex
// weighs gets +∞ in its whole column (never allowed in the W step).
// kExact is the default: the heat method is 10–18 % off next to open
// boundaries (mesh_ops.h), which the suit's panels are full of, and g is
// computed once per refinement (M geodesic solves).
Eigen::MatrixXd GeodesicMatrix(const ActorModel& initial, GeodesicMethod method = GeodesicMethod::kExact);

// L_A's terms for `model` and one pose per frame. `initial_joints` (M x 3)
// is J⁰ and `geodesic` (N x M) g, e.g. GeodesicMatrix(initial). L_g sums
// only the non-zero weights (so ∞ entries of g where w = 0 add nothing).
// Uses lambda_g, lambda_j, outlier_mm and num_threads of `options`. Throws
// Error for mismatched sizes or bad frames (as RefineModel).
RefineLoss EvaluateRefineLoss(const ActorModel& model, const std::vector<ActorPose>& poses,
                              const std::vector<RefineFrame>& frames, const Eigen::MatrixX3d& initial_joints,
                              const Eigen::MatrixXd& geodesic, const RefineOptions& options = {});

// Runs the alternating scheme from `initial` on the training `frames`;
// `progress` (if set) is called after every round, on the calling thread.
// Throws Error for invalid options ("refine option '<field>': ..."), no
// frames, a frame whose points and ids differ in number, an id out of range
// or repeated, a non-finite point ("refine frame 3: points[12]: ..."), a
// start pose with the wrong number of joints, or fewer than min_points
// points in all.
RefineResult RefineModel(const ActorModel& initial, const std::vector<RefineFrame>& frames,
                         const RefineOptions& options = {},
                         const std::function<void(const RefineRound&)>& progress = {});

}  // namespace suitcap
