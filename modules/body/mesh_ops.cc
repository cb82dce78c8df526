#include "body/mesh_ops.h"

#include <Eigen/Geometry>
#include <numeric>
#include <string>

#include "util/error.h"

namespace suitcap {
namespace {

void CheckTriangles(int n, const Triangles& triangles) {
  for (size_t t = 0; t < triangles.size(); ++t) {
    for (int k = 0; k < 3; ++k) {
      if (triangles[t][k] < 0 || triangles[t][k] >= n) {
        throw Error("triangle " + std::to_string(t) + ": vertex " + std::to_string(triangles[t][k]) +
                    " out of range [0, " + std::to_string(n) + ")");
      }
    }
  }
}

int Find(std::vector<int>& parent, int i) {
  while (parent[i] != i) i = parent[i] = parent[parent[i]];
  return i;
}

}  // namespace

Eigen::SparseMatrix<double> CotangentLaplacian(const Eigen::MatrixX3d& v, const Triangles& triangles) {
  const int n = static_cast<int>(v.rows());
  CheckTriangles(n, triangles);
  std::vector<Eigen::Triplet<double>> trip;
  trip.reserve(12 * triangles.size());
  for (const auto& t : triangles) {
    const Eigen::Vector3d p[3] = {v.row(t[0]), v.row(t[1]), v.row(t[2])};
    const double area2 = (p[1] - p[0]).cross(p[2] - p[0]).norm();
    if (!(area2 > 0)) continue;
    for (int k = 0; k < 3; ++k) {
      // The angle at corner k is opposite edge (k+1, k+2): cot = (a·b)/|a×b|.
      const int i = t[(k + 1) % 3], j = t[(k + 2) % 3];
      const Eigen::Vector3d a = p[(k + 1) % 3] - p[k], b = p[(k + 2) % 3] - p[k];
      const double w = 0.5 * a.dot(b) / area2;
      trip.emplace_back(i, j, -w);
      trip.emplace_back(j, i, -w);
      trip.emplace_back(i, i, w);
      trip.emplace_back(j, j, w);
    }
  }
  Eigen::SparseMatrix<double> l(n, n);
  l.setFromTriplets(trip.begin(), trip.end());
  return l;
}

Eigen::VectorXd LumpedVertexAreas(const Eigen::MatrixX3d& v, const Triangles& triangles) {
  CheckTriangles(static_cast<int>(v.rows()), triangles);
  Eigen::VectorXd a = Eigen::VectorXd::Zero(v.rows());
  for (const auto& t : triangles) {
    const double area = 0.5 * (v.row(t[1]) - v.row(t[0])).cross(v.row(t[2]) - v.row(t[0])).norm();
    for (int k = 0; k < 3; ++k) a[t[k]] += area / 3;
  }
  return a;
}

int ConnectedComponents(int n, const Triangles& triangles, std::vector<int>* component) {
  CheckTriangles(n, triangles);
  std::vector<int> parent(n);
  std::iota(parent.begin(), parent.end(), 0);
  for (const auto& t : triangles) {
    for (int k = 1; k < 3; ++k) {
      const int a = Find(parent, t[0]), b = Find(parent, t[k]);
      if (a != b) parent[std::max(a, b)] = std::min(a, b);
    }
  }
  component->assign(n, -1);
  std::vector<int> label(n, -1);
  int count = 0;
  for (int i = 0; i < n; ++i) {
    const int r = Find(parent, i);
    if (label[r] < 0) label[r] = count++;
    (*component)[i] = label[r];
  }
  return count;
}

}  // namespace suitcap
