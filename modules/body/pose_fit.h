// Per-frame pose fit of the actor model: the fitting term L_f of the paper's
// eq. 5–6 for one frame with the shape (Ṽ, J, W) fixed,
//
//   min_Θ  Σ_i ρ(‖D_i(ṽ_i; Θ) − x_i‖²)  +  λ_p Σ_j ‖θ_j − θ_j⁰‖²,
//
// over the observed vertices i with world positions x_i (mm), ρ the Huber
// loss of scale `huber_mm`, Θ⁰ the start pose (the previous frame's pose when
// tracking a sequence: warm start). The small prior λ_p (`pose_prior`, mm² per
// rad²) only matters for joints that no observed vertex depends on (e.g. a
// hand whose cuff corners are all hidden): they keep their start rotation
// instead of drifting in the null space. Against the point terms it is
// negligible (one degree of a joint moves a vertex 300 mm away from it by 5 mm).
//
// Solved with Ceres (Levenberg–Marquardt, analytic Jacobians, block-sparse
// normal equations). Points that depend on the same joints share a residual
// block (up to 32 points), each point's residual robustified so that the
// block's cost is the sum of the points' Huber costs exactly. The shared
// forward kinematics is evaluated once per iteration in an evaluation
// callback.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "body/actor_model.h"
#include "body/skinning.h"

namespace suitcap {

struct PoseFitOptions {
  // Scale of the Huber loss on each point's distance to the model (mm):
  // distances beyond it count linearly, so a mislabeled point or a large
  // non-articulated displacement does not drag the pose.
  double huber_mm = 5.0;
  // λ_p: weight of the prior toward the start pose (mm² per rad²); >= 0.
  // 100: a joint turned by 0.1 rad costs 1 mm², one point 1 mm off. Weaker
  // priors leave near-null directions (a wrist's twist seen by three cuff
  // corners) that Levenberg–Marquardt crawls along: 1 mm²/rad² took ~120
  // iterations a frame where 100 takes ~11, to the same fit (docs/body.md).
  double pose_prior = 100.0;
  // Levenberg–Marquardt iterations.
  int max_iterations = 50;
  // Ceres threads for evaluating residuals.
  int num_threads = 1;

  bool Check(std::string* error) const;
};

struct PoseFitResult {
  ActorPose pose;
  double rms_mm = 0;          // sqrt(mean ‖D_i(ṽ_i) − x_i‖²) over the points, after the fit
  double initial_rms_mm = 0;  // the same for the start pose
  int num_points = 0;
  int iterations = 0;
  bool converged = false;  // Ceres stopped on a tolerance (not on max_iterations or a failure)
};

// A start pose for a frame without a previous one: the rigid (Kabsch)
// alignment of the rest vertices `vertices` to `points` (one row per id) as
// the root's rotation and translation, every other joint at rest. Fewer than
// 3 points: identity rotation, centroid translation.
ActorPose RigidStartPose(const ActorModel& model, const std::vector<int>& vertices,
                         const Eigen::MatrixX3d& points);

// Fits the pose to world points `points` (mm, one row per id in `vertices`)
// starting from `start`. Throws Error for bad ids, non-finite points or
// invalid options.
PoseFitResult FitPose(const ActorModel& model, const std::vector<int>& vertices,
                      const Eigen::MatrixX3d& points, const ActorPose& start,
                      const PoseFitOptions& options = {});

// The fit's point residuals D_i(ṽ_i; Θ) − x_i (3 per point, in `vertices`
// order) and, if `jacobian` is not null, their Jacobian (3P x (3 + 3M),
// columns [t | θ_0 | θ_1 | ...]), evaluated by FitPose's Ceres cost
// functions. With `huber_mm` > 0 the robustified residuals FitPose's solver
// sees (each point's scaled so that its squared norm is its Huber cost ρ)
// and their Jacobian. For tests and diagnostics.
Eigen::VectorXd PoseFitResiduals(const ActorModel& model, const std::vector<int>& vertices,
                                 const Eigen::MatrixX3d& points, const ActorPose& pose,
                                 Eigen::MatrixXd* jacobian = nullptr, double huber_mm = 0);

// Poses of a sequence, tracked: frames[k] = (vertex ids, points). A frame
// with fewer than `min_points` points is not fitted (`fitted[k]` false, its
// pose the identity). The frames are cut into chunks of `chunk_frames`
// consecutive frames, fitted in parallel on `num_threads` threads; within a
// chunk each frame starts from the previous fitted frame's pose, unless the
// rigid start (RigidStartPose) explains its points better (a fast turn, a
// long gap), and a chunk's first fitted frame starts rigid. The result does
// not depend on the thread count.
struct PoseTrack {
  std::vector<PoseFitResult> fits;  // one per frame (fits[k].pose: identity where not fitted)
  std::vector<char> fitted;
};
struct PoseTrackOptions {
  PoseFitOptions fit;  // fit.num_threads is ignored: frames run in parallel instead
  int min_points = 3;
  int chunk_frames = 25;
  int num_threads = 1;

  bool Check(std::string* error) const;
};
PoseTrack TrackPoses(const ActorModel& model, const std::vector<std::vector<int>>& vertices,
                     const std::vector<Eigen::MatrixX3d>& points, const PoseTrackOptions& options);

// The cost FitPose minimises without its prior, Σ_i ½ρ(‖D_i(ṽ_i; Θ) − x_i‖²)
// (ρ: Huber of scale `huber_mm`), evaluated by its Ceres problem. For tests.
double PoseFitCost(const ActorModel& model, const std::vector<int>& vertices, const Eigen::MatrixX3d& points,
                   const ActorPose& pose, double huber_mm);

// RMS distance (mm) between Skin(model, pose) at `vertices` and `points`.
double PoseRmsMm(const ActorModel& model, const ActorPose& pose, const std::vector<int>& vertices,
                 const Eigen::MatrixX3d& points);

}  // namespace suitcap
