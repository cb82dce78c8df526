// GeodesicDistances (mesh_ops.h) with CGAL 5.5 (header-only; Debian's
// libcgal-dev). A file of its own: CGAL's templates are slow to compile, and
// code that only needs the Laplacian does not pull them in.
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Heat_method_3/Surface_mesh_geodesic_distances_3.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/Surface_mesh_shortest_path.h>

#include <string>

#include "body/mesh_ops.h"
#include "util/error.h"

namespace suitcap {
namespace {

using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using Mesh = CGAL::Surface_mesh<Kernel::Point_3>;
using VertexIndex = Mesh::Vertex_index;
using ShortestPath = CGAL::Surface_mesh_shortest_path<CGAL::Surface_mesh_shortest_path_traits<Kernel, Mesh>>;
using HeatMethod =
    CGAL::Heat_method_3::Surface_mesh_geodesic_distances_3<Mesh, CGAL::Heat_method_3::Intrinsic_Delaunay>;

}  // namespace

std::vector<double> GeodesicDistances(const Eigen::MatrixX3d& v, const Triangles& triangles,
                                      const std::vector<int>& sources, GeodesicMethod method) {
  const int n = static_cast<int>(v.rows());
  std::vector<int> comp;
  const int nc = ConnectedComponents(n, triangles, &comp);  // also checks the indices
  std::vector<double> dist(n, kUnreachable);
  std::vector<bool> has_source(nc, false);
  for (int s : sources) {
    if (s < 0 || s >= n) {
      throw Error("geodesic source vertex " + std::to_string(s) + " out of range [0, " + std::to_string(n) +
                  ")");
    }
    has_source[comp[s]] = true;
    dist[s] = 0;
  }
  std::vector<std::vector<int>> comp_triangles(nc);
  for (size_t t = 0; t < triangles.size(); ++t)
    comp_triangles[comp[triangles[t][0]]].push_back(static_cast<int>(t));

  // One CGAL mesh per connected component that holds a source.
  for (int c = 0; c < nc; ++c) {
    if (!has_source[c] || comp_triangles[c].empty()) continue;
    Mesh mesh;
    std::vector<VertexIndex> local(n);
    std::vector<int> global;
    for (int i = 0; i < n; ++i) {
      if (comp[i] != c) continue;
      local[i] = mesh.add_vertex(Kernel::Point_3(v(i, 0), v(i, 1), v(i, 2)));
      global.push_back(i);
    }
    for (int t : comp_triangles[c]) {
      const auto& f = triangles[t];
      if (mesh.add_face(local[f[0]], local[f[1]], local[f[2]]) == Mesh::null_face()) {
        throw Error("geodesic distances: triangle " + std::to_string(t) + " (" + std::to_string(f[0]) + ", " +
                    std::to_string(f[1]) + ", " + std::to_string(f[2]) +
                    ") makes the mesh non-manifold or inconsistently oriented");
      }
    }
    if (method == GeodesicMethod::kExact) {
      ShortestPath sp(mesh);
      for (int s : sources)
        if (comp[s] == c) sp.add_source_point(local[s]);
      sp.build_sequence_tree();
      for (size_t k = 0; k < global.size(); ++k) {
        const double d =
            sp.shortest_distance_to_source_points(VertexIndex(static_cast<Mesh::size_type>(k))).first;
        dist[global[k]] = d >= 0 ? d : kUnreachable;  // CGAL: −1 where no path exists
      }
    } else {
      auto vdm = mesh.add_property_map<VertexIndex, double>("v:geodesic", 0).first;
      HeatMethod hm(mesh);
      for (int s : sources)
        if (comp[s] == c) hm.add_source(local[s]);
      hm.estimate_geodesic_distances(vdm);
      for (size_t k = 0; k < global.size(); ++k) {
        dist[global[k]] = vdm[VertexIndex(static_cast<Mesh::size_type>(k))];
      }
    }
  }
  return dist;
}

}  // namespace suitcap
