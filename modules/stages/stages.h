// The four stage interfaces. Each is implemented by plugins (plugins/) and
// used by the pipeline through the loader (modules/plugin), never directly.
//
// Threading contract: one instance is used by one thread at a time; the
// pipeline creates one instance per worker thread. Instances are created from
// validated options (each plugin's Options::Check()).
//
// Failures throw suitcap::Error; across the plugin boundary the SDK turns it
// into an error code + message and the host re-throws it.
#pragma once

#include <vector>

#include "camera/camera.h"
#include "stages/types.h"

namespace suitcap {

// Grey image -> checkerboard corners with sub-pixel positions.
class CornerDetector {
 public:
  virtual ~CornerDetector() = default;
  // `image` is 8-bit single-channel, continuous or not. Returns corners in
  // any order; no two closer than the detector's clustering distance.
  virtual std::vector<Corner> Detect(const cv::Mat& image) = 0;
};

// Rectified candidate quads -> the accepted ones, with upright orientation
// and code. Conservative by design: rejecting a valid quad costs one missing
// observation, accepting a wrong one costs a wrong label.
class QuadClassifier {
 public:
  virtual ~QuadClassifier() = default;
  virtual std::vector<QuadResult> Classify(const QuadBatchView& batch) = 0;
};

// Labeled 2D observations of one frame + rig -> labeled 3D points.
class Triangulator {
 public:
  virtual ~Triangulator() = default;
  // Observations may come in any order; at most one per (corner, camera).
  virtual std::vector<Point3> Triangulate(const Rig& rig, const std::vector<Observation>& observations) = 0;
};

// Sequence of labeled 3D points -> complete vertex positions per frame.
class Inpainter {
 public:
  virtual ~Inpainter() = default;
  virtual InpaintResult Inpaint(const InpaintInput& input) = 0;
};

}  // namespace suitcap
