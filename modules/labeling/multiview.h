// Labels checked and completed across the cameras of a frame (docs/cnn.md, "The multi-view label check").
//
// The per-image labeling names a corner only where the codes around it are read in that image. Once a frame
// is triangulated, every 3D point says where its corner must be in each camera:
//   * a 2D label whose camera the triangulator rejected as an outlier for that id is dropped; so is one
//     more than `drop_px` from its point's projection, and one whose id other cameras also claimed but
//     that no 3D point came from (their views disagree);
//   * so is one at a detection onto which another point projects (within `drop_px`) that is `occluder_mm`
//     nearer the camera: the labeled corner is behind that surface;
//   * with `overrule`, so is one whose id no other camera labeled at a detection where a point of another id
//     is seen, by the test below that adds labels (its projection within `max_px`, the grid neighbours'
//     projections on detections, the surface facing the camera): the camera misread that square;
//   * with `drop_unverified`, so is every one whose id no other camera labeled (nothing can confirm it);
//   * an unlabeled detection within `max_px` of a point's projection into a camera that did not label it
//     takes the point's id when the 2D neighbourhood agrees with the 3D one: at least `min_neighbours` of
//     the corner's neighbours in the suit's grid project within `neighbour_px` of other detections, at the
//     offsets their projections have, and the surface (a plane through the corner and its triangulated
//     neighbours, turned towards the cameras that labeled it) faces the camera with cos >= `min_cos`;
//     a detection or an id proposed twice in one image, or one a nearer point hides, is left out.
// Projections less than `border_px` inside the outermost pixel centres add nothing (the studio calls those
// corners hidden).
//
// Corners no two cameras labeled get no point, so nothing above can label them. Square completion in 3D
// (`complete_rounds`): a square of the checkerboard (white or black) whose other three corners are
// triangulated predicts its fourth at p_prev + p_next - p_opposite (the mean over the squares that predict
// it). In each camera where that surface faces the camera, the one detection within `complete_tolerance` x
// the projected side of the prediction's projection (and alone within `complete_isolation` x the side),
// unlabeled there, is a candidate (a label the camera already gave that id is one too). The candidates are
// triangulated like any labels; a point from at least two cameras with a mean reprojection error of at most
// `complete_max_px`, within `complete_max_error` x the square's side of the prediction, labels its cameras'
// detections. Each round's new points then label other cameras through the check above, and the next round
// completes from them.
#pragma once

#include <array>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "camera/camera.h"
#include "stages/types.h"
#include "suit/suit.h"
#include "util/options.h"

namespace suitcap {

struct MultiviewOptions {
  bool enabled = false;
  double max_px = 0.8;
  int min_neighbours = 2;
  double neighbour_px = 1.5;
  double min_cos = 0.2;
  double drop_px = 2.0;
  double occluder_mm = 15.0;
  double border_px = 3.0;
  bool drop_unverified = false;
  bool overrule = true;
  int complete_rounds = 0;
  double complete_tolerance = 0.15;
  double complete_isolation = 0.5;
  double complete_max_px = 0.5;
  double complete_max_error = 0.25;
  // Reading across cameras (labeling/crossread.h), after the first triangulation: unsure reads of one
  // square in two cameras, each corner within `read_max_px` of the two rays' meeting point, label it when
  // the frame's points agree (at least `read_min_support` grid neighbours a side away); with
  // `read_unread`, a code read in one camera also labels the matching unread square of another.
  bool read_across = false;
  double read_max_px = 0.5;
  bool read_unread = false;
  int read_min_support = 1;
  // After the check, each image's topology step again with the frame's labels as seeds
  // (RelabelByTopology, labeling/crossread.h): unsure reads next to labeled corners, and unread squares
  // named by `relabel_min_support` labeled corners; then the frame is triangulated and checked again.
  bool relabel = false;
  int relabel_min_support = 2;
  // Corner orientation in 3D (DropMisalignedViewLabels), before the frame's last triangulation and after
  // the temporal stage's additions: a label whose point's white squares have their two side neighbours
  // triangulated must have, at its detection, the image's white diagonal (ImageResult::corner_axes) within
  // this many degrees of the bisector of one square's projected sides. 0 = off.
  double max_axis_deg = 0;

  bool Check(std::string* error) const;
  static OptionBinder<MultiviewOptions> Binder();
};

// One image of the frame: its camera (a Rig index), detections and labels ([detection, corner id]).
struct ViewLabels {
  int camera = -1;
  const std::vector<Corner>* corners = nullptr;
  std::vector<std::pair<int, int>> labels;
  // CornerAxis of each detection (radians, NaN: none; ImageResult::corner_axes), or null: not known.
  const std::vector<float>* axes = nullptr;
};

struct MultiviewCounts {
  int added = 0;
  int dropped_rejected = 0;      // the triangulator rejected this camera for the id
  int dropped_far = 0;           // more than drop_px from the point's projection
  int dropped_occluded = 0;      // a nearer point projects onto the same detection
  int dropped_contradicted = 0;  // other cameras claimed the id too, and no point came of it
  int dropped_unverified = 0;    // no other camera labeled the id (drop_unverified)
  int dropped_overruled = 0;     // ... and a point of another id is seen at its detection (overrule)
  int dropped_misaligned = 0;    // the detection's axis misses its point's white squares (max_axis_deg)
  int completed_points = 0;      // points that square completion in 3D added
  int completed_labels = 0;      // ... and the labels they gave
  int read_codes = 0;            // codes read across cameras (read_across)
  int read_labels = 0;           // ... the labels they added
  int read_split = 0;            // codes left alone: two squares read as one code
  int read_refused = 0;          // sightings whose labels contradicted their image's labels
  int read_unread = 0;           // unread squares labeled by another camera's read (read_unread)
  int read_unfit = 0;            // squares read across cameras that the frame's points do not confirm
  int relabel_reads = 0;         // unsure reads the frame's labels confirmed (relabel)
  int relabel_squares = 0;       // unread squares they named
  int relabel_labels = 0;        // ... the labels added

  MultiviewCounts& operator+=(const MultiviewCounts& o);
};

// The corners that share an edge of a square of the checkerboard with each corner.
std::vector<std::vector<CornerId>> GridNeighbours(const Suit& suit);

// For each corner, its white squares' two side neighbours there: {next, previous} along each code square
// that contains it.
std::vector<std::vector<std::array<CornerId, 2>>> WhiteSquareSides(const Suit& suit);

// The multiview.max_axis_deg step: drops each label of `views` (those with axes) whose id has a point in
// `points` and at least one white square whose two side neighbours have points, when the detection's axis
// is more than `max_axis_deg` from the bisector of every such square's projected sides at the point's
// projection (a NaN axis fits none). Returns the labels dropped.
int DropMisalignedViewLabels(const Rig& rig, const std::vector<std::vector<std::array<CornerId, 2>>>& sides,
                             const std::vector<Point3>& points, double max_axis_deg,
                             std::vector<ViewLabels>* views);

// Checks and completes `views`' labels against `points` (the frame's triangulation from those labels).
MultiviewCounts CheckLabelsAcrossViews(const Rig& rig, const std::vector<std::vector<CornerId>>& neighbours,
                                       const std::vector<Point3>& points, const MultiviewOptions& options,
                                       std::vector<ViewLabels>* views);

// Square completion in 3D, step 1: the predicted positions of corners without a point and their candidate
// detections, as observations to triangulate (`view_det[k]`: the view and detection of `observations[k]`).
struct CompletionProposals {
  std::vector<Observation> observations;
  std::vector<std::pair<int, int>> view_det;
  std::map<int, Eigen::Vector3d> predicted;  // id -> predicted position
  std::map<int, double> side_mm;             // id -> the predicting squares' mean side
  std::map<int, double> max_error_mm;        // id -> the farthest its point may lie from the prediction
};
CompletionProposals ProposeCompletedCorners(const Rig& rig, const Suit& suit,
                                            const std::vector<Point3>& points,
                                            const std::vector<ViewLabels>& views,
                                            const MultiviewOptions& options);

// Step 2: keeps the triangulated proposals that pass (appends them to `points`) and labels their detections
// in `views`; returns the labels added (counts.completed_points / completed_labels updated).
int AcceptCompletedCorners(const CompletionProposals& proposals, const std::vector<Point3>& triangulated,
                           const MultiviewOptions& options, std::vector<Point3>* points,
                           std::vector<ViewLabels>* views, MultiviewCounts* counts);

// Keeps the triangulated proposals (`triangulated`: the triangulator's points of `proposals.observations`)
// from at least two cameras with a mean reprojection error of at most `max_px`, within `max_error_mm` of
// their prediction: appends them to `points` and labels their cameras' detections in `views` (a detection two
// kept points claim in one view labels neither). Returns the labels added; `*points_added` gets the points
// kept.
int AcceptProposedPoints(const CompletionProposals& proposals, const std::vector<Point3>& triangulated,
                         double max_px, std::vector<Point3>* points, std::vector<ViewLabels>* views,
                         int* points_added);

// Drops the labels of the cameras each point rejected (after a second triangulation); returns how many.
int DropRejectedLabels(const std::vector<Point3>& points, std::vector<ViewLabels>* views);

}  // namespace suitcap
