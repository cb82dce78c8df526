// Synthetic meshes and actor models with known answers, for the body
// module's tests (and the inpainter plugins' tests). Header-only; no library
// depends on it.
//
// * GridMesh: a flat nx x ny vertex grid of spacing h in the z = 0 plane,
//   each square cut into two right triangles (its quads are also returned).
// * CylinderMesh: a prism of `around` flat facets and `rows` vertex rings.
// * StickActor: a 16-joint humanoid (pelvis, 3 spine joints, 2 x (upper arm,
//   forearm, hand), 2 x (thigh, shin, foot)) whose vertices are rings around
//   each bone (one tube per bone, a connected component each, like the
//   suit's panels), with weights blended smoothly across every joint.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "body/actor_model.h"
#include "body/mesh_ops.h"
#include "body/skinning.h"

namespace suitcap::body_testing {

struct GridMesh {
  Eigen::MatrixX3d v;
  Triangles triangles;
  std::vector<std::array<int, 4>> quads;
  int nx = 0, ny = 0;
  int id(int x, int y) const { return y * nx + x; }
};

// Quads are clockwise seen from +z... (x right, y up: (x,y) (x,y+1)
// (x+1,y+1) (x+1,y)); `alternate` flips every other square's diagonal.
inline GridMesh MakeGrid(int nx, int ny, double h, bool alternate = false) {
  GridMesh g;
  g.nx = nx;
  g.ny = ny;
  g.v.resize(nx * ny, 3);
  for (int y = 0; y < ny; ++y)
    for (int x = 0; x < nx; ++x) g.v.row(g.id(x, y)) << x * h, y * h, 0;
  for (int y = 0; y + 1 < ny; ++y) {
    for (int x = 0; x + 1 < nx; ++x) {
      const int a = g.id(x, y), b = g.id(x + 1, y), c = g.id(x + 1, y + 1), d = g.id(x, y + 1);
      g.quads.push_back({a, d, c, b});
      if (alternate && (x + y) % 2) {
        g.triangles.push_back({a, b, d});
        g.triangles.push_back({b, c, d});
      } else {
        g.triangles.push_back({a, b, c});
        g.triangles.push_back({a, c, d});
      }
    }
  }
  return g;
}

struct CylinderMesh {
  Eigen::MatrixX3d v;
  Triangles triangles;
  int around = 0, rows = 0;
  double chord = 0, dz = 0;
  int id(int a, int r) const { return r * around + (a % around + around) % around; }
};

// Vertex (a, r) at angle 2πa/around, height r·dz, radius `radius`.
inline CylinderMesh MakeCylinder(int around, int rows, double radius, double dz) {
  CylinderMesh c;
  c.around = around;
  c.rows = rows;
  c.dz = dz;
  c.chord = 2 * radius * std::sin(std::numbers::pi / around);
  c.v.resize(around * rows, 3);
  for (int r = 0; r < rows; ++r) {
    for (int a = 0; a < around; ++a) {
      const double t = 2 * std::numbers::pi * a / around;
      c.v.row(c.id(a, r)) << radius * std::cos(t), radius * std::sin(t), r * dz;
    }
  }
  for (int r = 0; r + 1 < rows; ++r) {
    for (int a = 0; a < around; ++a) {
      const int p = c.id(a, r), q = c.id(a + 1, r), s = c.id(a + 1, r + 1), t = c.id(a, r + 1);
      c.triangles.push_back({p, q, s});
      c.triangles.push_back({p, s, t});
    }
  }
  return c;
}

inline double Smooth(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3 - 2 * x);
}

// The 16-joint stick actor. `rings` rings of `around` vertices per bone,
// radius `radius` mm. Joint i's bone runs from joint i to its first child
// (or to a tip for hands, feet and the chest).
inline ActorModel StickActor(int rings = 6, int around = 10, double radius = 55) {
  struct J {
    const char* name;
    int parent;
    int child;  // the joint at the bone's end, or -1 for a tip
    double x, y, z;
  };
  const std::vector<J> js = {
      {"pelvis", -1, 1, 0, 0, 1000},         {"spine_lower", 0, 2, 0, 10, 1120},
      {"spine_upper", 1, 3, 0, 15, 1260},    {"chest", 2, -1, 0, 10, 1400},
      {"upperarm.L", 3, 5, 190, 0, 1420},    {"lowerarm.L", 4, 6, 450, 0, 1300},
      {"hand.L", 5, -1, 680, -40, 1200},     {"upperarm.R", 3, 8, -190, 0, 1420},
      {"lowerarm.R", 7, 9, -450, 0, 1300},   {"hand.R", 8, -1, -680, -40, 1200},
      {"upperleg.L", 0, 11, 100, 0, 950},    {"lowerleg.L", 10, 12, 110, 10, 520},
      {"foot.L", 11, -1, 110, 30, 90},       {"upperleg.R", 0, 14, -100, 0, 950},
      {"lowerleg.R", 13, 15, -110, 10, 520}, {"foot.R", 14, -1, -110, 30, 90},
  };
  auto pos = [&](int j) { return Eigen::Vector3d(js[j].x, js[j].y, js[j].z); };
  auto tip = [&](int j) -> Eigen::Vector3d {
    if (js[j].child >= 0) return pos(js[j].child);
    const std::string n = js[j].name;
    if (n == "chest") return pos(j) + Eigen::Vector3d(0, 0, 180);
    if (n.rfind("foot", 0) == 0) return pos(j) + Eigen::Vector3d(0, -180, -40);
    return pos(j) + (pos(j) - pos(js[j].parent)).normalized() * 150;  // hands
  };
  std::vector<ActorJoint> joints;
  for (const J& j : js) joints.push_back({j.name, j.parent, Eigen::Vector3d(j.x, j.y, j.z)});

  std::vector<Eigen::Vector3d> verts;
  std::vector<Eigen::Triplet<double>> w;
  std::vector<std::array<int, 4>> quads;
  for (int j = 0; j < static_cast<int>(js.size()); ++j) {
    const Eigen::Vector3d a = joints[j].rest_mm, b = tip(j);
    const Eigen::Vector3d axis = (b - a).normalized();
    Eigen::Vector3d u = axis.cross(Eigen::Vector3d::UnitX());
    if (u.norm() < 0.3) u = axis.cross(Eigen::Vector3d::UnitY());
    u.normalize();
    const Eigen::Vector3d vv = axis.cross(u);
    const int child = js[j].child;
    const int base = static_cast<int>(verts.size());
    for (int r = 0; r < rings; ++r) {
      const double s = (r + 0.5) / rings;
      // Blend toward the parent near the bone's start and toward the child
      // near its end (each side reaches 50/50 at the joint).
      const double to_parent = js[j].parent >= 0 ? 0.5 * (1 - Smooth(s / 0.3)) : 0;
      const double to_child = child >= 0 ? 0.5 * Smooth((s - 0.7) / 0.3) : 0;
      for (int k = 0; k < around; ++k) {
        const double t = 2 * std::numbers::pi * k / around;
        const int id = static_cast<int>(verts.size());
        verts.push_back(a + s * (b - a) + radius * (std::cos(t) * u + std::sin(t) * vv));
        w.emplace_back(id, j, 1 - to_parent - to_child);
        if (to_parent > 0) w.emplace_back(id, js[j].parent, to_parent);
        if (to_child > 0) w.emplace_back(id, child, to_child);
      }
    }
    for (int r = 0; r + 1 < rings; ++r) {
      for (int k = 0; k < around; ++k) {
        const int k1 = (k + 1) % around;
        quads.push_back({base + r * around + k, base + (r + 1) * around + k, base + (r + 1) * around + k1,
                         base + r * around + k1});
      }
    }
  }
  Eigen::MatrixX3d rest(verts.size(), 3);
  for (size_t i = 0; i < verts.size(); ++i) rest.row(i) = verts[i].transpose();
  Eigen::SparseMatrix<double, Eigen::RowMajor> wm(static_cast<int>(verts.size()),
                                                  static_cast<int>(js.size()));
  wm.setFromTriplets(w.begin(), w.end());
  return ActorModel(std::move(rest), std::move(joints), std::move(wm), std::move(quads), {}, "stick actor");
}

// A random pose: per joint rotation vectors with N(0, sigma_deg) components,
// root rotation N(0, root_deg), root translation N(0, 150 mm).
inline ActorPose RandomPose(int num_joints, std::mt19937& rng, double sigma_deg = 15, double root_deg = 25) {
  std::normal_distribution<double> g(0, 1);
  ActorPose p = ActorPose::Identity(num_joints);
  const double d = std::numbers::pi / 180;
  for (int j = 0; j < num_joints; ++j) {
    const double s = (j == 0 ? root_deg : sigma_deg) * d;
    p.rotations[j] = Eigen::Vector3d(s * g(rng), s * g(rng), s * g(rng));
  }
  p.root_translation_mm = Eigen::Vector3d(150 * g(rng), 150 * g(rng), 50 * g(rng));
  return p;
}

}  // namespace suitcap::body_testing
