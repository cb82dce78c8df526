#include "body/skinning.h"

#include <cmath>
#include <string>

#include "util/error.h"

namespace suitcap {

ActorPose ActorPose::Identity(int num_joints) {
  ActorPose p;
  p.rotations.assign(num_joints, Eigen::Vector3d::Zero());
  return p;
}

Eigen::Matrix3d RotationFromVector(const Eigen::Vector3d& r) {
  const double theta2 = r.squaredNorm();
  Eigen::Matrix3d k;
  k << 0, -r.z(), r.y(), r.z(), 0, -r.x(), -r.y(), r.x(), 0;
  double a, b;  // sin(θ)/θ, (1 − cos θ)/θ²
  if (theta2 < 1e-12) {
    a = 1 - theta2 / 6;
    b = 0.5 - theta2 / 24;
  } else {
    const double theta = std::sqrt(theta2);
    a = std::sin(theta) / theta;
    b = (1 - std::cos(theta)) / theta2;
  }
  return Eigen::Matrix3d::Identity() + a * k + b * k * k;
}

Eigen::Vector3d VectorFromRotation(const Eigen::Matrix3d& rotation) {
  const Eigen::AngleAxisd aa(rotation);
  return aa.angle() * aa.axis();
}

namespace {
void CheckPose(const ActorModel& model, const ActorPose& pose) {
  if (static_cast<int>(pose.rotations.size()) != model.num_joints()) {
    throw Error("actor pose has " + std::to_string(pose.rotations.size()) +
                " joint rotations, the model has " + std::to_string(model.num_joints()) + " joints");
  }
}
}  // namespace

JointWorld PoseJoints(const ActorModel& model, const ActorPose& pose) {
  CheckPose(model, pose);
  const int m = model.num_joints();
  JointWorld w;
  w.rotation.resize(m);
  w.position.resize(m);
  for (int j : model.topological_order()) {
    const ActorJoint& jt = model.joints()[j];
    const Eigen::Matrix3d r = RotationFromVector(pose.rotations[j]);
    if (jt.parent < 0) {
      w.rotation[j] = r;
      w.position[j] = jt.rest_mm + pose.root_translation_mm;
    } else {
      const int p = jt.parent;
      w.rotation[j] = w.rotation[p] * r;
      w.position[j] = w.rotation[p] * (jt.rest_mm - model.joints()[p].rest_mm) + w.position[p];
    }
  }
  return w;
}

std::vector<Eigen::Affine3d> SkinningTransforms(const ActorModel& model, const ActorPose& pose) {
  const JointWorld w = PoseJoints(model, pose);
  std::vector<Eigen::Affine3d> a(model.num_joints());
  for (int j = 0; j < model.num_joints(); ++j) {
    a[j].linear() = w.rotation[j];
    a[j].translation() = w.position[j] - w.rotation[j] * model.joints()[j].rest_mm;
  }
  return a;
}

Eigen::Affine3d BlendedTransform(const ActorModel& model, const std::vector<Eigen::Affine3d>& transforms,
                                 int vertex) {
  Eigen::Affine3d t;
  t.matrix().setZero();
  for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(model.weights(), vertex); it; ++it) {
    t.matrix().topRows<3>() += it.value() * transforms[it.col()].matrix().topRows<3>();
  }
  t.matrix().row(3) << 0, 0, 0, 1;
  return t;
}

Eigen::MatrixX3d Skin(const ActorModel& model, const ActorPose& pose, const Eigen::MatrixX3d& rest) {
  if (rest.rows() != model.num_vertices()) {
    throw Error("Skin: " + std::to_string(rest.rows()) + " rest points for a model of " +
                std::to_string(model.num_vertices()) + " vertices");
  }
  const std::vector<Eigen::Affine3d> a = SkinningTransforms(model, pose);
  Eigen::MatrixX3d out(rest.rows(), 3);
  for (int i = 0; i < model.num_vertices(); ++i) {
    out.row(i) = (BlendedTransform(model, a, i) * rest.row(i).transpose()).transpose();
  }
  return out;
}

Eigen::MatrixX3d Skin(const ActorModel& model, const ActorPose& pose) {
  return Skin(model, pose, model.rest_vertices());
}

Eigen::MatrixX3d InverseSkin(const ActorModel& model, const ActorPose& pose, const std::vector<int>& vertices,
                             const Eigen::MatrixX3d& world) {
  if (world.rows() != static_cast<Eigen::Index>(vertices.size())) {
    throw Error("InverseSkin: " + std::to_string(world.rows()) + " points for " +
                std::to_string(vertices.size()) + " vertex ids");
  }
  const std::vector<Eigen::Affine3d> a = SkinningTransforms(model, pose);
  Eigen::MatrixX3d out(world.rows(), 3);
  for (size_t k = 0; k < vertices.size(); ++k) {
    const int i = vertices[k];
    if (i < 0 || i >= model.num_vertices()) {
      throw Error("InverseSkin: vertex id " + std::to_string(i) + " out of range [0, " +
                  std::to_string(model.num_vertices()) + ")");
    }
    const Eigen::Affine3d t = BlendedTransform(model, a, i);
    const Eigen::Matrix3d mi = t.linear();
    if (!(std::abs(mi.determinant()) >= 1e-6)) {
      throw Error("InverseSkin: the blended transform of vertex " + std::to_string(i) +
                  " is not invertible (its joints' rotations differ by about 180 degrees)");
    }
    out.row(k) = mi.partialPivLu().solve(world.row(k).transpose() - t.translation()).transpose();
  }
  return out;
}

}  // namespace suitcap
