// Reading a code square across the cameras of a frame (docs/cnn.md, "Reading across cameras").
//
// An image labels a square's corners only where the suit's topology confirms the read: an unsure read
// (below `labeling.solo_confidence`, with no agreeing read at a shared corner) labels nothing, and neither
// does a valid square the classifier could not read. Another camera's view of the same square is a second
// read. After the frame's first triangulation, every sighting of a code in the frame (a read that labeled
// corners in its image, or an unsure read; LabelingResult::quads and ::unsure) is tested against the
// sightings of the same code in the other cameras: two sightings are of the same square when each of their
// four corners, triangulated from the two rays, projects within `max_px` of both detections. The sightings
// linked that way form groups. A code whose sightings form two groups spanning at least two cameras each
// (two squares read as one code), or with a read that labeled corners outside its group, labels nothing.
//
// Two cameras misread a glyph style alike more often than chance would have it, and a square shifted along
// the epipolar lines can match too, so a group must also fit the frame's points (FitsThePoints): the
// square's triangulated side is 0.6-1.6 x the suit's square size; each corner's id, if it has a point, has
// it within 0.25 x the side; no point of another id lies within 0.5 x the side of a corner; the corners'
// grid neighbours that have points lie 0.5-1.6 x the side away, and at least `min_support` of them do. Then
// the group's unsure sightings label their four corners. A sighting whose labels would contradict its image's
// labels (a detection holding another id, the id held by another detection) or another sighting's in the same
// image labels nothing. A camera with two unsure sightings of one code uses neither.
//
// With `unread` as well, a code read in some camera (labeled there, or read across cameras above) labels a
// valid square that another camera could not read (empty code), when it is the only unread square of that
// camera that matches one of the code's labeled sightings, in one of its four turns, and it fits the points.
#pragma once

#include <vector>

#include "camera/camera.h"
#include "labeling/labeling.h"
#include "labeling/multiview.h"
#include "suit/suit.h"

namespace suitcap {

struct CrossReadOptions {
  double max_px = 0.5;  // a corner's largest distance from the projection of its two rays' meeting point
  bool unread = false;  // a code read in one camera labels the matching unread square of another
  int min_support = 1;  // grid neighbours of the square's corners whose points confirm it
};

// The quads of one image of the frame, for views[k] of ReadAcrossViews.
struct ViewQuads {
  std::vector<AcceptedQuad> read;    // quads that labeled corners in the image (LabelingResult::quads)
  std::vector<AcceptedQuad> unsure;  // LabelingResult::unsure
};

struct CrossReadCounts {
  int codes = 0;    // codes read across cameras (sightings of one square in >= 2 cameras)
  int labels = 0;   // labels their unsure sightings added
  int split = 0;    // codes left alone: two squares read as the code, or a labeled read outside the group
  int refused = 0;  // sightings whose labels contradicted their image's or another sighting's
  int unread = 0;   // unread squares labeled by a code read in another camera (`unread`)
  int unfit = 0;    // squares read across cameras that the frame's points contradict (or do not confirm)
};

// `quads[k]` holds the quads of `views[k]`'s image; `points`: the frame triangulated from `views`' labels;
// `neighbours`: GridNeighbours(suit). Labels are added to `views`.
CrossReadCounts ReadAcrossViews(const Rig& rig, const Suit& suit,
                                const std::vector<std::vector<CornerId>>& neighbours,
                                const std::vector<Point3>& points, const std::vector<ViewQuads>& quads,
                                const CrossReadOptions& options, std::vector<ViewLabels>* views);

// The image's topology step again, with the frame's labels (after the multi-view check) as its seeds
// (docs/cnn.md, "Reading across cameras"). In each view, an unsure read that shares a corner with a labeled
// detection, the same id at that corner and no contradiction (a detection holding another id, an id held by
// another detection), labels its corners; a valid unread square (or a read the labels contradict) whose
// labeled corners name one code square and orientation, at least `min_support` of them, takes that code.
// Quads skewed beyond `max_skew` (LabelingOptions::max_skew; 0 = no test) are left out. Rounds repeat until
// nothing changes; proposals of one round that disagree are all dropped.
struct RelabelCounts {
  int reads = 0;    // unsure reads the frame's labels confirmed
  int squares = 0;  // unread squares they named
  int labels = 0;   // labels added
};
RelabelCounts RelabelByTopology(const Suit& suit, const std::vector<ViewQuads>& quads, int min_support,
                                double max_skew, std::vector<ViewLabels>* views);

}  // namespace suitcap
