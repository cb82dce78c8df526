// Closing the small holes of the actor's rest mesh (paper §5.1, last
// paragraph: "We manually add vertices to close the holes which come from
// areas of the suit such as the zipper and the seams ... The result is a
// quad-dominant mesh"; docs/body.md, "Rest mesh: closing seams").
//
// suitcap builds that mesh automatically in Python
// (suitcap.body.rest_mesh.complete_rest_mesh): the suit's quads plus the
// Voronoi dual of the corners and added vertices on anny's surface. The dual
// leaves a few small holes (where the discrete Voronoi cells of four seeds
// meet, or where a non-manifold dual triangle was dropped); this fills them,
// and only them: the suit's ends at the skin (neck, wrists) stay open.
//
// The input is an oriented triangle mesh (every directed edge in at most one
// triangle; the quads already split) and, per vertex, the suit opening it
// lies on (-1: none; k >= 0: opening k, e.g. the seeds whose Voronoi cell
// touches the k-th boundary loop of the covered region). Per opening k, the
// boundary loop with the most vertices marked k stays open; every other
// boundary loop of perimeter up to max_perimeter_mm is triangulated by CGAL's
// triangulate_hole (Liepa 2003: minimal-area / maximal-dihedral
// triangulation of the loop, no new vertices). A filling that would repeat a
// directed edge (possible at a pinched vertex, which CGAL's Surface_mesh
// holds duplicated) is rejected and the loop stays open (counted as failed).
#pragma once

#include <Eigen/Core>
#include <array>
#include <limits>
#include <vector>

namespace suitcap {

struct HoleFillingResult {
  // The new triangles (vertex ids, the input's orientation).
  std::vector<std::array<int, 3>> triangles;
  int holes_filled = 0;  // loops triangulated
  int holes_failed = 0;  // loops CGAL could not fill acceptably (left open)
  // The boundary loops left open (kept openings, loops longer than
  // max_perimeter_mm, failed ones), longest first: vertex ids in the
  // direction of their triangles' edges, and their lengths (mm).
  std::vector<std::vector<int>> open_loops;
  std::vector<double> open_loop_lengths_mm;
};

// Fills the holes of the oriented triangle mesh (`vertices` N x 3 finite,
// `triangles` ids in [0, N), three distinct each, every directed edge once)
// except the kept openings (see above; `opening_of_vertex` N entries).
// Throws Error for bad input.
HoleFillingResult FillHoles(const Eigen::MatrixX3d& vertices,
                            const std::vector<std::array<int, 3>>& triangles,
                            const std::vector<int>& opening_of_vertex,
                            double max_perimeter_mm = std::numeric_limits<double>::infinity());

}  // namespace suitcap
