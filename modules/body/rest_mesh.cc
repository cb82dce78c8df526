// FillHoles (rest_mesh.h): CGAL builds the half-edge mesh (Surface_mesh,
// duplicate_non_manifold_vertices), finds the boundary loops
// (extract_boundary_cycles) and triangulates them (triangulate_hole).
// Hand-written: only the choice of the loops to keep open and the check of a
// filling against the original vertex ids.
#include "body/rest_mesh.h"

#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Polygon_mesh_processing/border.h>
#include <CGAL/Polygon_mesh_processing/manifoldness.h>
#include <CGAL/Polygon_mesh_processing/triangulate_hole.h>
#include <CGAL/Surface_mesh.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <map>
#include <numeric>
#include <string>
#include <unordered_set>

#include "util/error.h"

namespace suitcap {

namespace {

using Tri = std::array<int, 3>;
using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using Mesh = CGAL::Surface_mesh<Kernel::Point_3>;
namespace PMP = CGAL::Polygon_mesh_processing;

uint64_t Key(int a, int b) {
  return (static_cast<uint64_t>(static_cast<uint32_t>(a)) << 32) | static_cast<uint32_t>(b);
}

}  // namespace

HoleFillingResult FillHoles(const Eigen::MatrixX3d& vertices, const std::vector<Tri>& triangles,
                            const std::vector<int>& opening_of_vertex, double max_perimeter_mm) {
  const int n = static_cast<int>(vertices.rows());
  if (!vertices.allFinite()) throw Error("fill holes: vertices: expected finite coordinates (mm)");
  if (static_cast<int>(opening_of_vertex.size()) != n) {
    throw Error("fill holes: opening_of_vertex has " + std::to_string(opening_of_vertex.size()) +
                " entries, expected one per vertex (" + std::to_string(n) + ")");
  }
  if (!(max_perimeter_mm >= 0)) throw Error("fill holes: max_perimeter_mm: must be >= 0");
  std::unordered_set<uint64_t> directed;
  for (size_t f = 0; f < triangles.size(); ++f) {
    const Tri& t = triangles[f];
    for (int k = 0; k < 3; ++k) {
      if (t[k] < 0 || t[k] >= n) {
        throw Error("fill holes: triangles[" + std::to_string(f) + "][" + std::to_string(k) + "]: vertex " +
                    std::to_string(t[k]) + " out of range [0, " + std::to_string(n) + ")");
      }
    }
    if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2])
      throw Error("fill holes: triangles[" + std::to_string(f) + "]: repeated vertex");
    for (int k = 0; k < 3; ++k) {
      if (!directed.insert(Key(t[k], t[(k + 1) % 3])).second) {
        throw Error("fill holes: triangles[" + std::to_string(f) +
                    "]: an edge is already in another triangle in the same direction (the mesh must be an "
                    "oriented manifold)");
      }
    }
  }

  Mesh mesh;
  for (int i = 0; i < n; ++i)
    mesh.add_vertex(Kernel::Point_3(vertices(i, 0), vertices(i, 1), vertices(i, 2)));
  auto vd = [](int i) { return Mesh::Vertex_index(static_cast<Mesh::size_type>(i)); };
  // Surface_mesh::add_face can refuse a face at a pinched vertex depending on
  // the order; retry those after the others. Faces still refused leave a
  // border there; a filling that would cover them repeats one of their edges
  // and is rejected below.
  std::vector<Tri> pending = triangles;
  for (int pass = 0; pass < 4 && !pending.empty(); ++pass) {
    std::vector<Tri> again;
    for (const Tri& t : pending)
      if (mesh.add_face(vd(t[0]), vd(t[1]), vd(t[2])) == Mesh::null_face()) again.push_back(t);
    if (again.size() == pending.size()) break;
    pending.swap(again);
  }
  std::vector<std::vector<Mesh::Vertex_index>> dups;
  PMP::duplicate_non_manifold_vertices(mesh, CGAL::parameters::output_iterator(std::back_inserter(dups)));
  std::vector<int> original(mesh.number_of_vertices(), -1);
  std::iota(original.begin(), original.begin() + n, 0);
  for (const auto& d : dups)
    for (size_t k = 1; k < d.size(); ++k) original[static_cast<int>(d[k])] = original[static_cast<int>(d[0])];

  std::vector<Mesh::Halfedge_index> cycles;
  PMP::extract_boundary_cycles(mesh, std::back_inserter(cycles));
  // Per cycle: its length and vertices (original ids, in the direction of
  // the faces' edges: a border half-edge runs against its face's edge).
  std::vector<double> length(cycles.size(), 0);
  std::vector<std::vector<int>> loop(cycles.size());
  for (size_t c = 0; c < cycles.size(); ++c) {
    for (Mesh::Halfedge_index g : CGAL::halfedges_around_face(cycles[c], mesh)) {
      length[c] += std::sqrt(CGAL::squared_distance(mesh.point(mesh.source(g)), mesh.point(mesh.target(g))));
      loop[c].push_back(original[mesh.source(g)]);
    }
    std::reverse(loop[c].begin(), loop[c].end());
  }
  // Per opening: the cycle with the most of its vertices stays open.
  std::map<int, std::pair<int, size_t>> best;  // opening → (count, cycle)
  for (size_t c = 0; c < cycles.size(); ++c) {
    std::map<int, int> count;
    for (int v : loop[c])
      if (opening_of_vertex[v] >= 0) ++count[opening_of_vertex[v]];
    for (const auto& [k, m] : count) {
      auto it = best.find(k);
      if (it == best.end() || m > it->second.first) best[k] = {m, c};
    }
  }
  std::vector<bool> keep(cycles.size(), false);
  for (const auto& [k, mc] : best) keep[mc.second] = true;

  HoleFillingResult res;
  std::vector<size_t> open;
  for (size_t c = 0; c < cycles.size(); ++c) {
    if (keep[c] || length[c] > max_perimeter_mm) {
      open.push_back(c);
      continue;
    }
    std::vector<Mesh::Face_index> faces;
    PMP::triangulate_hole(mesh, cycles[c], std::back_inserter(faces));
    std::vector<Tri> fill;
    for (Mesh::Face_index f : faces) {
      Tri t;
      int k = 0;
      for (Mesh::Vertex_index u : CGAL::vertices_around_face(mesh.halfedge(f), mesh)) t[k++] = original[u];
      fill.push_back(t);
    }
    // Accept the filling only if it keeps the mesh an oriented manifold in
    // the original ids (a duplicated pinch vertex could otherwise close an
    // edge twice).
    std::unordered_set<uint64_t> trial;
    bool ok = !fill.empty();
    for (const Tri& t : fill) {
      for (int k = 0; ok && k < 3; ++k) {
        const uint64_t e = Key(t[k], t[(k + 1) % 3]);
        ok = t[k] != t[(k + 1) % 3] && !directed.count(e) && trial.insert(e).second;
      }
    }
    if (!ok) {
      ++res.holes_failed;
      open.push_back(c);
      continue;
    }
    directed.insert(trial.begin(), trial.end());
    res.triangles.insert(res.triangles.end(), fill.begin(), fill.end());
    ++res.holes_filled;
  }
  std::sort(open.begin(), open.end(), [&](size_t a, size_t b) { return length[a] > length[b]; });
  for (size_t c : open) {
    res.open_loops.push_back(std::move(loop[c]));
    res.open_loop_lengths_mm.push_back(length[c]);
  }
  return res;
}

}  // namespace suitcap
