// A small suit for the labeling tests, and a rig looking at it (the multi-view and temporal tests).
#pragma once

#include <string>
#include <vector>

#include "camera/camera.h"
#include "camera/testing.h"
#include "stages/types.h"
#include "suit/suit.h"

namespace suitcap::test_util {

//   0 ---- 1      2 ---- 3          codes: (0,0) AB  (0,2) CD
//   |  AB  |      |  CD  |                 (1,1) EF
//   4 ---- 5 ---- 6 ---- 7                 (2,0) BA  (2,2) DC
//          |  EF  |
//   8 ---- 9 ----10 ----11
//   |  BA  |      |  DC  |
//  12 ----13     14 ----15
inline Suit GridSuit() {
  return Suit::FromJson(R"({
    "format": "suitcap.suit", "version": 1, "name": "grid",
    "alphabet": "ABCDEF", "num_corners": 16,
    "codes": [ {"code": "AB", "corners": [0, 1, 5, 4]},
               {"code": "CD", "corners": [2, 3, 7, 6]},
               {"code": "EF", "corners": [5, 6, 10, 9]},
               {"code": "BA", "corners": [8, 9, 13, 12]},
               {"code": "DC", "corners": [10, 11, 15, 14]} ] })",
                        "grid-suit");
}

// Cameras 0-2 in front of the grid (z < 0), camera 3 behind it; 1280 x 960, f = 2000 px.
inline Rig GridRig() {
  std::vector<Camera> cams;
  const Eigen::Vector3d centres[4] = {{-400, 0, -1200}, {400, 50, -1200}, {0, -300, -1100}, {0, 0, 1200}};
  for (int i = 0; i < 4; ++i)
    cams.push_back(Camera::FromParameters("cam" + std::to_string(i), "LENSMODEL_PINHOLE",
                                          {2000, 2000, 639.5, 479.5}, LookAt(centres[i], {0, 0, 0}), 1280,
                                          960));
  return Rig(std::move(cams));
}

// GridSuit's corners on the plane z = 0, 24 mm squares, triangulated from cameras 0 and 1.
inline std::vector<Point3> GridPoints() {
  std::vector<Point3> pts;
  for (int id = 0; id < 16; ++id) {
    Point3 p;
    p.corner_id = id;
    p.xyz_mm = Eigen::Vector3d(24.0 * (id % 4) - 36, 24.0 * (id / 4) - 36, 0);
    p.cameras = {0, 1};
    p.residuals_px = {0.1, 0.1};
    pts.push_back(p);
  }
  return pts;
}

// Detections at every point's projection into `camera`, 0.1 px off, plus a stray one at (20, 20); a point
// that does not project gives a detection at (-1, -1).
inline std::vector<Corner> GridDetections(const Rig& rig, int camera, const std::vector<Point3>& pts) {
  std::vector<Corner> det;
  for (const Point3& p : pts) {
    Eigen::Vector2d q(-1.1, -0.95);
    rig[camera].Project(p.xyz_mm, &q);
    det.push_back({q.x() + 0.1, q.y() - 0.05, 0.9});
  }
  det.push_back({20, 20, 0.9});
  return det;
}

}  // namespace suitcap::test_util
