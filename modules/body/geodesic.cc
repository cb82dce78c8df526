// GeodesicDistances (mesh_ops.h) with CGAL 5.5 (header-only; Debian's
// libcgal-dev). A file of its own: CGAL's templates are slow to compile, and
// code that only needs the Laplacian does not pull them in.
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Heat_method_3/Surface_mesh_geodesic_distances_3.h>
#include <CGAL/Polygon_mesh_processing/orient_polygon_soup.h>
#include <CGAL/Polygon_mesh_processing/polygon_soup_to_polygon_mesh.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/Surface_mesh_shortest_path.h>

#include <algorithm>
#include <array>
#include <map>
#include <string>
#include <tuple>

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
    // Through CGAL's polygon soup: orient_polygon_soup makes the soup an
    // oriented manifold, duplicating a vertex where its faces form more than
    // one fan (a "bowtie" a completed rest mesh can have) and flipping faces
    // where needed. The copies are exact coordinate copies, so each is mapped
    // back to its vertex; a vertex's distance is the least over its copies.
    // Degenerate triangles (a zero-length edge or no area: coincident
    // vertices, e.g. corners a registration could not place apart) are left
    // out: CGAL's intrinsic Delaunay flips and MMP do not terminate on them.
    // Distances then run around them; a vertex only they use is unreachable.
    std::vector<std::array<int, 3>> kept;
    for (int t : comp_triangles[c]) {
      const auto& f = triangles[t];
      const Eigen::Vector3d a = v.row(f[0]), b = v.row(f[1]), d = v.row(f[2]);
      const double longest = std::max({(b - a).norm(), (d - b).norm(), (a - d).norm()});
      const double shortest = std::min({(b - a).norm(), (d - b).norm(), (a - d).norm()});
      if (shortest < 1e-6 * std::max(longest, 1.0) || (b - a).cross(d - a).norm() < 1e-6 * longest * longest)
        continue;
      kept.push_back(f);
    }
    std::vector<Kernel::Point_3> points;
    std::vector<int> global;  // vertex of each soup point
    std::vector<long> local(n, -1);
    std::vector<std::vector<std::size_t>> polygons;
    for (const auto& f : kept) {
      std::vector<std::size_t> poly;
      for (int i : f) {
        if (local[i] < 0) {
          local[i] = static_cast<long>(points.size());
          points.emplace_back(v(i, 0), v(i, 1), v(i, 2));
          global.push_back(i);
        }
        poly.push_back(static_cast<std::size_t>(local[i]));
      }
      polygons.push_back(std::move(poly));
    }
    if (polygons.empty()) continue;
    const size_t originals = points.size();
    CGAL::Polygon_mesh_processing::orient_polygon_soup(points, polygons);
    if (points.size() > originals) {
      std::map<std::tuple<double, double, double>, int> by_point;  // the first vertex at each position
      for (size_t k = 0; k < originals; ++k)
        by_point.emplace(std::make_tuple(points[k].x(), points[k].y(), points[k].z()), global[k]);
      for (size_t k = originals; k < points.size(); ++k) {
        const auto it = by_point.find({points[k].x(), points[k].y(), points[k].z()});
        if (it == by_point.end())
          throw Error("geodesic distances: CGAL added a vertex that is no copy of one");
        global.push_back(it->second);
      }
    }
    Mesh mesh;
    CGAL::Polygon_mesh_processing::polygon_soup_to_polygon_mesh(points, polygons, mesh);
    if (mesh.number_of_vertices() != points.size()) {
      throw Error("geodesic distances: the rest mesh of component " + std::to_string(c) +
                  " could not be made a polygon mesh");
    }
    std::vector<std::vector<VertexIndex>> copies(n);
    for (size_t k = 0; k < global.size(); ++k)
      copies[global[k]].push_back(VertexIndex(static_cast<Mesh::size_type>(k)));
    bool any_source = false;
    for (int s : sources) any_source |= comp[s] == c && !copies[s].empty();
    if (!any_source) continue;  // the component's sources are only in left-out triangles
    if (method == GeodesicMethod::kExact) {
      ShortestPath sp(mesh);
      for (int s : sources)
        if (comp[s] == c)
          for (VertexIndex x : copies[s]) sp.add_source_point(x);
      sp.build_sequence_tree();
      for (size_t k = 0; k < global.size(); ++k) {
        if (dist[global[k]] == 0) continue;  // a source
        const double d =
            sp.shortest_distance_to_source_points(VertexIndex(static_cast<Mesh::size_type>(k))).first;
        if (d >= 0 && (k < originals || d < dist[global[k]])) dist[global[k]] = d;  // CGAL: −1 where no path
      }
    } else {
      auto vdm = mesh.add_property_map<VertexIndex, double>("v:geodesic", 0).first;
      HeatMethod hm(mesh);
      for (int s : sources)
        if (comp[s] == c)
          for (VertexIndex x : copies[s]) hm.add_source(x);
      hm.estimate_geodesic_distances(vdm);
      for (size_t k = 0; k < global.size(); ++k) {
        if (dist[global[k]] == 0) continue;
        const double d = vdm[VertexIndex(static_cast<Mesh::size_type>(k))];
        if (k < originals || d < dist[global[k]]) dist[global[k]] = d;
      }
    }
  }
  return dist;
}

}  // namespace suitcap
