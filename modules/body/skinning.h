// Linear blend skinning of the actor model (paper eq. 4) and its inverse.
//
// Pose Θ: a root translation t (mm) and, per joint j, a rotation vector θ_j
// (axis-angle, rad) about the joint's rest position, in world-aligned rest
// axes, carried along by the parent joints (anny's "local-ref"
// parameterisation). The world transform of joint j is
//
//   G_root = [R(θ_root), J_root + t],   G_j = G_parent(j) · [R(θ_j), J_j − J_parent(j)],
//
// and its skinning transform (rest → world) A_j = G_j · [I, −J_j], i.e.
// A_j(x) = Rw_j (x − J_j) + o_j with Rw_j the accumulated rotation and o_j
// the joint's world position. The identity pose (t = 0, θ = 0) maps every
// rest point to itself. A vertex is skinned by the blend
//
//   v_i = D_i(ṽ_i) = Σ_j w_ij A_j ṽ_i = M_i ṽ_i + b_i   (M_i 3x3, b_i 3-vector)
//
// and inverse-skinned ("unposed", paper §5.2) by D_i⁻¹(x) = M_i⁻¹ (x − b_i):
// the exact inverse as long as M_i is invertible (a blend of rotations is,
// unless they differ by about 180°; InverseSkin throws then).
// Non-articulated displacements (paper eq. 7): x = D_i(ṽ_i + Δṽ_i), so
// Δṽ_i = D_i⁻¹(x) − ṽ_i.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <vector>

#include "body/actor_model.h"

namespace suitcap {

struct ActorPose {
  Eigen::Vector3d root_translation_mm = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector3d> rotations;  // per joint (model order), rotation vectors (rad)

  // The identity pose of a model with `num_joints` joints.
  static ActorPose Identity(int num_joints);
};

// Rodrigues: rotation vector (rad) -> rotation matrix (stable near 0).
Eigen::Matrix3d RotationFromVector(const Eigen::Vector3d& rotvec);
// The inverse map (angle in [0, π]).
Eigen::Vector3d VectorFromRotation(const Eigen::Matrix3d& rotation);

// Per joint: world rotation Rw_j and world position o_j of the posed joint.
struct JointWorld {
  std::vector<Eigen::Matrix3d> rotation;
  std::vector<Eigen::Vector3d> position;
};
JointWorld PoseJoints(const ActorModel& model, const ActorPose& pose);

// Skinning transforms A_j (rest -> world), one per joint.
std::vector<Eigen::Affine3d> SkinningTransforms(const ActorModel& model, const ActorPose& pose);

// World positions of rest points `rest` (N x 3, one per model vertex, e.g.
// Ṽ or Ṽ + ΔṼ) under `pose`. Throws if rest has the wrong number of rows or
// the pose the wrong number of joints.
Eigen::MatrixX3d Skin(const ActorModel& model, const ActorPose& pose, const Eigen::MatrixX3d& rest);
// Skin(model, pose, model.rest_vertices()).
Eigen::MatrixX3d Skin(const ActorModel& model, const ActorPose& pose);

// The blended transform (M_i, b_i) of vertex i: D_i(x) = M_i x + b_i.
Eigen::Affine3d BlendedTransform(const ActorModel& model, const std::vector<Eigen::Affine3d>& transforms,
                                 int vertex);

// Rest-frame positions D_i⁻¹(x) of world points `world` (one row per id in
// `vertices`, which index model vertices). Throws Error for an id out of
// range or a blended transform that is not invertible (|det M_i| < 1e-6).
Eigen::MatrixX3d InverseSkin(const ActorModel& model, const ActorPose& pose, const std::vector<int>& vertices,
                             const Eigen::MatrixX3d& world);

}  // namespace suitcap
