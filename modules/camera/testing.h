// Helpers for tests that build cameras by hand.
#pragma once

#include <Eigen/Geometry>
#include <array>

namespace suitcap::test_util {

// cam_from_world (rt) for a camera at `centre` looking at `target` (camera y down, z forward, as in
// docs/capture-format.md; world y is down).
inline std::array<double, 6> LookAt(const Eigen::Vector3d& centre, const Eigen::Vector3d& target) {
  const Eigen::Vector3d z = (target - centre).normalized();
  const Eigen::Vector3d x = Eigen::Vector3d(0, 1, 0).cross(z).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d R;
  R.row(0) = x;
  R.row(1) = y;
  R.row(2) = z;
  const Eigen::AngleAxisd aa(R);
  const Eigen::Vector3d r = aa.angle() * aa.axis();
  const Eigen::Vector3d t = -R * centre;
  return {r.x(), r.y(), r.z(), t.x(), t.y(), t.z()};
}

}  // namespace suitcap::test_util
