// Helpers the multi-view check and the temporal propagation share (not a public interface).
#pragma once

#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "camera/camera.h"
#include "stages/types.h"

namespace suitcap::labeling_internal {

inline bool Contains(const std::vector<int>& v, int x) { return std::find(v.begin(), v.end(), x) != v.end(); }

inline std::vector<Eigen::Vector3d> CameraCentres(const Rig& rig) {
  std::vector<Eigen::Vector3d> c(rig.size());
  for (size_t k = 0; k < rig.size(); ++k) c[k] = rig[k].CenterInWorld();
  return c;
}

// At least `margin` pixels inside the outermost pixel centres (the studio's visibility margin, studio.md).
inline bool InsideMargin(double x, double y, double w, double h, double margin) {
  return x >= margin && y >= margin && x <= w - 1 - margin && y <= h - 1 - margin;
}

// Unit normal of the least-squares plane through `pts`, turned towards `towards` (a direction).
inline bool PlaneNormal(const std::vector<Eigen::Vector3d>& pts, const Eigen::Vector3d& towards,
                        Eigen::Vector3d* n) {
  if (pts.size() < 3) return false;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& p : pts) mean += p;
  mean /= static_cast<double>(pts.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const auto& p : pts) cov += (p - mean) * (p - mean).transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(cov);
  if (es.info() != Eigen::Success) return false;
  const Eigen::Vector3d ev = es.eigenvalues();
  // Collinear points (a row of corners) leave the plane undetermined.
  if (!(ev(1) > 1e-6 * std::max(ev(2), 1e-12))) return false;
  *n = es.eigenvectors().col(0).normalized();
  if (n->dot(towards) < 0) *n = -*n;
  return true;
}

// The detection nearest `at` (index -1 if there is none), its distance, and how many detections lie within
// `radius` of `at` (1: the nearest stands alone there).
struct Nearest {
  int index = -1;
  double distance = std::numeric_limits<double>::infinity();
  int within = 0;
};
inline Nearest NearestDetection(const std::vector<Corner>& det, const Eigen::Vector2d& at, double radius) {
  Nearest n;
  for (size_t j = 0; j < det.size(); ++j) {
    const double d = std::hypot(det[j].x - at.x(), det[j].y - at.y());
    if (d <= radius) ++n.within;
    if (d < n.distance) {
      n.distance = d;
      n.index = static_cast<int>(j);
    }
  }
  return n;
}

}  // namespace suitcap::labeling_internal
