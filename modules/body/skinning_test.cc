// Linear blend skinning of the 16-joint stick actor: the identity pose is the
// rest shape, inverse skinning inverts forward skinning (also of displaced
// rest points: the non-articulated displacements of eq. 7), a joint moves
// only the vertices it influences, and joint positions follow the chain.
#include "body/skinning.h"

#include <gtest/gtest.h>

#include <numbers>
#include <numeric>
#include <random>

#include "body/test_models.h"
#include "util/testing.h"

namespace suitcap {
namespace {

using body_testing::RandomPose;
using body_testing::StickActor;

TEST(Skinning, IdentityPoseIsTheRestShape) {
  const ActorModel m = StickActor();
  ASSERT_EQ(m.num_joints(), 16);
  const Eigen::MatrixX3d v = Skin(m, ActorPose::Identity(16));
  EXPECT_LT((v - m.rest_vertices()).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(Skinning, InverseSkinningInvertsForwardSkinning) {
  const ActorModel m = StickActor();
  std::mt19937 rng(11);
  std::normal_distribution<double> g(0, 8);
  for (int trial = 0; trial < 5; ++trial) {
    const ActorPose pose = RandomPose(16, rng, 30, 60);
    Eigen::MatrixX3d rest = m.rest_vertices();
    for (int i = 0; i < rest.rows(); ++i) rest.row(i) += Eigen::RowVector3d(g(rng), g(rng), g(rng));
    const Eigen::MatrixX3d world = Skin(m, pose, rest);
    std::vector<int> ids(m.num_vertices());
    std::iota(ids.begin(), ids.end(), 0);
    const Eigen::MatrixX3d back = InverseSkin(m, pose, ids, world);
    // Coordinates are O(1000 mm): 1e-9 mm is ~1e-12 relative.
    EXPECT_LT((back - rest).cwiseAbs().maxCoeff(), 1e-9) << "trial " << trial;
  }
}

TEST(Skinning, AJointMovesOnlyTheVerticesItInfluences) {
  const ActorModel m = StickActor();
  const int hand = m.JointIndex("hand.L");
  ASSERT_GE(hand, 0);
  ActorPose pose = ActorPose::Identity(16);
  pose.rotations[hand] = Eigen::Vector3d(0.4, -0.2, 0.3);
  const Eigen::MatrixX3d v = Skin(m, pose);
  for (int i = 0; i < m.num_vertices(); ++i) {
    const bool influenced = m.weights().coeff(i, hand) > 0;
    const double moved = (v.row(i) - m.rest_vertices().row(i)).norm();
    if (influenced) {
      EXPECT_GT(moved, 1e-3) << i;
    } else {
      EXPECT_EQ(moved, 0) << i;
    }
  }
}

TEST(Skinning, JointPositionsFollowTheChain) {
  const ActorModel m = StickActor();
  const int shoulder = m.JointIndex("upperarm.L"), elbow = m.JointIndex("lowerarm.L"),
            wrist = m.JointIndex("hand.L");
  ActorPose pose = ActorPose::Identity(16);
  pose.root_translation_mm = Eigen::Vector3d(10, 20, 30);
  pose.rotations[shoulder] = Eigen::Vector3d(0, 0, std::numbers::pi / 2);  // 90° about z
  const JointWorld w = PoseJoints(m, pose);
  const Eigen::Vector3d s = m.joints()[shoulder].rest_mm, e = m.joints()[elbow].rest_mm;
  const Eigen::Vector3d d = e - s;
  const Eigen::Vector3d expect = s + Eigen::Vector3d(-d.y(), d.x(), d.z()) + pose.root_translation_mm;
  EXPECT_LT((w.position[elbow] - expect).norm(), 1e-9);
  EXPECT_LT((w.rotation[wrist] - RotationFromVector(pose.rotations[shoulder])).norm(), 1e-12);
  EXPECT_LT((w.position[0] - m.joints()[0].rest_mm - pose.root_translation_mm).norm(), 1e-12);
}

TEST(Skinning, RotationVectorRoundTrip) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int k = 0; k < 100; ++k) {
    Eigen::Vector3d r(u(rng), u(rng), u(rng));
    r *= (k % 10 == 0 ? 1e-9 : 2.5) / std::max(r.norm(), 1e-12);  // includes near-zero angles
    const Eigen::Matrix3d rot = RotationFromVector(r);
    EXPECT_LT((rot * rot.transpose() - Eigen::Matrix3d::Identity()).norm(), 1e-14);
    EXPECT_LT((VectorFromRotation(rot) - r).norm(), 1e-9);
    EXPECT_LT((rot - Eigen::Matrix3d(Eigen::AngleAxisd(r.norm(), r.normalized()))).norm(), 1e-12);
  }
}

TEST(Skinning, BadInputsAreErrors) {
  const ActorModel m = StickActor();
  EXPECT_TRUE(
      testing::Contains(testing::ErrorOf([&] { Skin(m, ActorPose::Identity(3)); }), "3 joint rotations"));
  EXPECT_TRUE(testing::Contains(testing::ErrorOf([&] {
                                  InverseSkin(m, ActorPose::Identity(16), {100000},
                                              Eigen::MatrixX3d::Zero(1, 3));
                                }),
                                "out of range"));
}

}  // namespace
}  // namespace suitcap
