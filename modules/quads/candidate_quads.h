// Candidate quads (paper §3.2 and appendix A.2): four-tuples of detected
// corners that could bound a white square with a code, rectified to the
// classifiers' standard image. Shared by every quad classifier and by the
// training-data generator, which must use exactly the same generator.
//
// For each corner (the seed) we take pairs of corners within max_edge_px of
// it as the seed's two edge neighbours and look for the fourth corner near
// the parallelogram they predict; only corners with larger indices than the
// seed take part, so each set of four is made once. The set is ordered
// clockwise (y down) starting at its lowest index, kept if convex, and then
// the cheap filters below run before any pixel is warped. (The paper's
// "three other corners within a bounding box" with the parallelogram test as
// an early geometric criterion: O(k^2) per seed instead of O(k^3), which
// matters with the classic detectors' many text corners.)
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "stages/types.h"
#include "util/options.h"

namespace suitcap {

struct CandidateQuadOptions {
  // The corner opposite the seed is searched within this fraction of the
  // mean edge length of the parallelogram prediction (a + b - seed).
  // Generous: perspective and suit stretch bend squares far from
  // parallelograms; it only bounds the combinations in cluttered images.
  double max_parallelogram_error = 0.5;
  // Geometric criteria (paper A.2): edge lengths, area, interior angles.
  double min_edge_px = 8;
  double max_edge_px = 60;
  double max_edge_ratio = 2.5;  // longest / shortest edge
  double min_area_px2 = 80;
  double max_area_px2 = 3600;
  double min_angle_deg = 45;
  double max_angle_deg = 135;
  // Image criteria (paper A.2), on a coarse 8x8 sampling of the quad's inner
  // 70% and on points just outside each edge (the black neighbours of a white
  // square). Intensities in [0, 255].
  double min_inner_mean = 50;
  double max_inner_std = 110;
  // Each side of a white square: just inside it is white, just outside it
  // is a black square. Require (darkest inside-side mean) - (brightest
  // outside-side mean) >= min_contrast; inside samples lie `ring_inset` of
  // the quad in from each edge.
  double min_contrast = 15;
  double ring_inset = 0.08;
  int contrast_outliers = 2;
  // Also probe outside both edges next to each corner (no outliers): rejects
  // quads whose corner is a glyph corner inside the white square.
  bool check_corners = true;
  // Of two candidates sharing three corners whose fourth corners are closer
  // than this fraction of an edge, only the better-contrast one is kept
  // (a glyph corner next to a true corner makes such twins). 0 = off.
  double nms_fraction = 0.5;
  // Rectified image: a `rectified_inner` square with `rectified_margin` on
  // each side (paper: 64 + 2 * 20 = 104).
  int rectified_inner = 64;
  int rectified_margin = 20;

  bool Check(std::string* error) const;
  static OptionBinder<CandidateQuadOptions> Binder();
};

struct CandidateQuadCounts {
  int64_t combinations = 0;  // four-tuples considered
  int64_t convex = 0;        // of those, convex
  int64_t geometric = 0;     // of those, passing the geometric criteria
  int64_t accepted = 0;      // of those, passing the image criteria and NMS
};

struct CandidateQuads {
  // Detection indices of each candidate, clockwise (y down), starting at the
  // lowest index.
  std::vector<std::array<int, 4>> corners;
  // 4 orientations per candidate, see QuadBatchView.
  std::vector<uint8_t> pixels;
  int size = 104;
  CandidateQuadCounts counts;

  QuadBatchView view() const { return QuadBatchView{static_cast<int>(corners.size()), size, pixels.data()}; }
};

CandidateQuads GenerateCandidateQuads(const cv::Mat& grey, const std::vector<Corner>& corners,
                                      const CandidateQuadOptions& options);

// Rectifies one quad (4 image points, in the order that becomes top-left,
// top-right, bottom-right, bottom-left) into a size x size image.
cv::Mat RectifyQuad(const cv::Mat& grey, const std::array<cv::Point2d, 4>& quad,
                    const CandidateQuadOptions& options);

}  // namespace suitcap
