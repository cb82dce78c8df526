// Operators on the actor's rest mesh (a triangle mesh; ActorModel::Triangles()).
//
// * The cotangent Laplacian L (paper eq. 9, the spatial term of hole filling):
//   positive semi-definite convention,
//     L_ij = −½ (cot α_ij + cot β_ij)   for an edge ij (α, β: the angles
//                                       opposite the edge; one at a boundary),
//     L_ii = −Σ_j L_ij,
//   so that xᵀ L x = ½ Σ_edges (cot α + cot β) |x_i − x_j|² is the Dirichlet
//   energy of a piecewise-linear field x. L is symmetric, its rows sum to 0
//   and (L f)_i = 0 for a linear f at every interior vertex of a planar mesh.
//   On a regular square grid cut into right triangles it is the 5-point
//   stencil (4, −1, −1, −1, −1) at interior vertices.
// * Geodesic distances on the mesh from a set of source vertices (for the
//   paper's L_g: the distance from corner i to the nearest vertex carrying
//   initial weight for joint j), with CGAL (geodesic.cc): exact polyhedral
//   distances (Surface_mesh_shortest_path, Mitchell–Mount–Papadimitriou) or the
//   heat method (Heat_method_3 with intrinsic Delaunay refinement: faster,
//   approximate, a few per cent on coarse meshes).
#pragma once

#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <array>
#include <limits>
#include <vector>

namespace suitcap {

using Triangles = std::vector<std::array<int, 3>>;

// N x N cotangent Laplacian of the triangle mesh (vertices `v`, N x 3).
// Vertices in no triangle have empty rows. Degenerate triangles (zero area)
// contribute nothing. Throws Error for an index out of range.
Eigen::SparseMatrix<double> CotangentLaplacian(const Eigen::MatrixX3d& v, const Triangles& triangles);

// Barycentric lumped mass (a third of the area of each incident triangle), N.
Eigen::VectorXd LumpedVertexAreas(const Eigen::MatrixX3d& v, const Triangles& triangles);

// Connected component of every vertex through the triangles' edges, numbered
// 0.. in order of first vertex; a vertex in no triangle is a component of its
// own. Returns the number of components.
int ConnectedComponents(int num_vertices, const Triangles& triangles, std::vector<int>* component);

enum class GeodesicMethod {
  kExact,  // CGAL Surface_mesh_shortest_path: exact on the polyhedral surface
  kHeat,   // CGAL Heat_method_3 (intrinsic Delaunay): approximate
};

constexpr double kUnreachable = std::numeric_limits<double>::infinity();

// Geodesic distance (mm, along the surface) from every vertex to the nearest
// of `sources` (vertex ids). Vertices in a connected component without a
// source, and vertices in no triangle (unless a source), get kUnreachable.
// Degenerate triangles (a zero-length edge or no area) are left out, and a
// vertex whose triangles form several fans is split into one copy per fan
// (CGAL orient_polygon_soup; its distance is the least over its copies), so
// any triangle soup works; a piece joined to the rest only through such a
// vertex is then a component of its own. Throws Error for a source out of
// range.
std::vector<double> GeodesicDistances(const Eigen::MatrixX3d& v, const Triangles& triangles,
                                      const std::vector<int>& sources,
                                      GeodesicMethod method = GeodesicMethod::kExact);

}  // namespace suitcap
