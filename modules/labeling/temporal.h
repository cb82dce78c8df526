// Labels carried between the frames of a sequence (docs/cnn.md, "Temporal label propagation").
//
// After the multi-view check, a frame lacks the points of corners no two of its cameras labeled, while the
// frames around it may have them: a code read one frame earlier names the same corners now. For each id with
// a point in a source frame (the frames within `window`, nearest first) but none in this frame:
//   * its motion is the rigid motion (Umeyama, no scale) of the points within `radius_mm` of it in the
//     source frame that have points in both frames: at least `min_support` of them, fitted with an RMS
//     residual of at most `max_fit_mm`; the prediction is the source point moved by it;
//   * in each camera whose view of the surface (the plane through the moved support points, turned towards
//     the source point's cameras) has a cosine of at least the multi-view check's `min_cos`, and where the
//     prediction projects at least its `border_px` inside the image, the one detection within `search_px`
//     of the projection (and alone within `isolation_px`), unlabeled there, is a candidate when at least
//     `min_neighbours` of the corner's grid neighbours (this frame's points, or the source's moved) project
//     within `neighbour_px` of other detections at the offset of the candidate, and no point of this frame
//     `occluder_mm` nearer the camera projects within `drop_px` of it. A label the camera already gave the
//     id (only that camera named it, so it has no point) is a candidate too;
//   * candidates from at least two cameras are triangulated by the configured triangulator; a point from at
//     least two cameras with a mean reprojection error of at most `max_px` within `max_error_mm` of the
//     prediction labels its cameras' detections (AcceptProposedPoints).
// The frame then goes through the multi-view check again with its new points. Last, with `same_camera_px` >
// 0, a camera that labeled an id in a source frame but not in this one labels the detection nearest the
// projection of the id's point here, within `same_camera_px`, alone within `isolation_px`, unlabeled,
// `border_px` inside the image and not behind a nearer point (LabelSeenBefore): the corner was this camera's
// a moment ago, so the multi-view check's grid-neighbour test is not asked for. The frame is triangulated
// again. Each frame uses its neighbours' results of the frame task, never their propagated ones, so the
// frames can be propagated in any order, in parallel and again with the same result.
#pragma once

#include <set>
#include <string>
#include <vector>

#include "camera/camera.h"
#include "labeling/multiview.h"
#include "stages/types.h"
#include "util/options.h"

namespace suitcap {

struct TemporalOptions {
  bool enabled = false;
  int window = 2;
  double radius_mm = 60;
  int min_support = 4;
  double max_fit_mm = 3;
  double search_px = 1;
  double isolation_px = 5;
  int min_neighbours = 1;
  double max_px = 0.5;
  double max_error_mm = 8;
  double same_camera_px = 0;

  bool Check(std::string* error) const;
  static OptionBinder<TemporalOptions> Binder();
};

struct TemporalCounts {
  int predicted = 0;           // ids predicted from a source frame
  int few_support = 0;         // ... not: fewer than min_support points around them in both frames
  int bad_fit = 0;             // ... not: their support moved too far from rigidly
  int proposed = 0;            // predicted ids with candidates in at least two cameras
  int points_added = 0;        // triangulated and accepted
  int labels_added = 0;        // labels those points gave
  int check_added = 0;         // labels the multi-view check then added from the new points
  int seen_added = 0;          // labels of ids the camera labeled in a source frame (LabelSeenBefore)
  int misaligned_dropped = 0;  // labels then dropped by multiview.max_axis_deg (DropMisalignedViewLabels)

  TemporalCounts& operator+=(const TemporalCounts& o);
};

// Proposals for the corners with a point in one of `sources` (other frames' points, nearest frame first) but
// none in `points` (this frame's): observations to triangulate, as for square completion.
CompletionProposals ProposeFromOtherFrames(const Rig& rig,
                                           const std::vector<std::vector<CornerId>>& neighbours,
                                           const std::vector<const std::vector<Point3>*>& sources,
                                           const std::vector<Point3>& points,
                                           const std::vector<ViewLabels>& views,
                                           const TemporalOptions& options, const MultiviewOptions& multiview,
                                           TemporalCounts* counts);

// The last step above: `seen[v]` holds the ids `views[v]`'s camera labeled in the source frames. Returns the
// labels added.
int LabelSeenBefore(const Rig& rig, const std::vector<Point3>& points, const std::vector<std::set<int>>& seen,
                    const TemporalOptions& options, const MultiviewOptions& multiview,
                    std::vector<ViewLabels>* views);

}  // namespace suitcap
