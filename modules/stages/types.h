// Data that flows between the pipeline's stages (docs/architecture.md):
// images -> corners -> quads -> labels -> 3D points -> complete vertices.
//
// Conventions: pixels have (0,0) at the centre of the top-left pixel, x right,
// y down; 3D is in millimetres in the rig's world frame; quad corners are
// clockwise (y down) and, once a code is read, start at the code's top-left.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace suitcap {

// The four stages that are plugins, with their config/manifest names.
enum class Stage { kCornerDetector, kQuadClassifier, kTriangulator, kInpainter };
const char* StageName(Stage stage);  // "corner_detector", ...
bool StageFromName(const std::string& name, Stage* stage);

// A detected corner: sub-pixel position and a detector-specific score
// (higher = more corner-like; only comparable within one detector).
struct Corner {
  double x = 0;
  double y = 0;
  double score = 0;
};

// Rectified candidate quads, all orientations: candidate i, orientation o
// (0..3) is a size x size 8-bit image at pixels + (4*i + o) * size * size.
// Orientation o places candidate corner (o + k) % 4 at rectified corner k
// (k = 0 top-left, 1 top-right, 2 bottom-right, 3 bottom-left), i.e. it
// assumes candidate corner o is the code's top-left.
// The view does not own its pixels.
struct QuadBatchView {
  int count = 0;
  int size = 104;
  const uint8_t* pixels = nullptr;

  cv::Mat Image(int candidate, int orientation) const {
    return cv::Mat(
        size, size, CV_8UC1,
        const_cast<uint8_t*>(pixels) + static_cast<size_t>(4 * candidate + orientation) * size * size);
  }
};

// A candidate accepted by a quad classifier.
struct QuadResult {
  int candidate = -1;     // index into the batch
  int orientation = 0;    // which orientation is upright (see QuadBatchView)
  std::string code;       // the two characters read
  double confidence = 0;  // in [0, 1]
};

// One labeled 2D corner in one camera of a frame.
struct Observation {
  int corner_id = -1;
  int camera = -1;  // index into the Rig
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();
};

// A triangulated labeled point.
struct Point3 {
  int corner_id = -1;
  Eigen::Vector3d xyz_mm = Eigen::Vector3d::Zero();
  double mean_reproj_px = 0;          // over `cameras`
  std::vector<int> cameras;           // cameras used (Rig indices)
  std::vector<double> residuals_px;   // reprojection error per used camera
  std::vector<int> rejected_cameras;  // cameras whose observation was an outlier
};

// What an inpainter gets: per frame of a sequence, the labeled points.
struct InpaintInput {
  int num_vertices = 0;                     // = the suit's corner count
  std::vector<int> frame_numbers;           // K frames, in order
  std::vector<std::vector<Point3>> points;  // K lists
  std::vector<std::array<int, 4>> quads;    // suit squares (corner ids), for topology
};

enum class VertexState : uint8_t { kMissing = 0, kObserved = 1, kFilled = 2 };

// K x N vertex positions (mm; NaN where missing) and states, frame-major.
struct InpaintResult {
  int num_frames = 0;
  int num_vertices = 0;
  std::vector<double> xyz;         // 3 * K * N
  std::vector<VertexState> state;  // K * N
};

}  // namespace suitcap
