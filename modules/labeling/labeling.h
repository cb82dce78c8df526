// From accepted quads to corner labels (paper §3.2 "Corner labeling").
//
// Each accepted quad gives its four detections the labels l(code, i_q),
// i_q = 0..3 clockwise from the code's top-left. Labels are then checked for
// consistency within the image, which is the paper's redundancy check: a
// corner between two read codes gets a label from each, and they must agree.
// Conflicts are dropped, never resolved by guessing:
//   * a code unknown to the suit: the quad is dropped;
//   * the same code read on two different quads: all of them are dropped;
//   * a detection given two different ids: the detection is left unlabeled;
//   * an id given to two different detections: the id is left unused.
//
// Beyond the paper, the same check also *adds* labels (docs/cnn.md, "Labeling by topology").
// In a checkerboard every corner between two white squares belongs to both,
// so the suit's topology predicts, for a labeled corner, which code square
// sits diagonally across it and in which orientation:
//   * a read below `seed_confidence` labels only when it is *confirmed*: a
//     corner it shares with an already labeled detection gets the same id
//     from both (a misread code or a wrong orientation cannot give the
//     neighbour's id at the shared corner), and none of its ids conflicts;
//   * a valid square whose code was not read (the classifier reports it with
//     an empty code) is *inferred*: at least `min_support` of its corners are
//     labeled and all of them name the same code square and orientation (one
//     labeled corner names both; then the classifier's orientation must agree
//     up to a half turn, and that corner's label must not itself come from a
//     square named by a single corner, so one wrong label cannot run on
//     through a chain of unread squares). An unsure read that the labels contradict (a
//     misread) or whose code another square holds goes on as an unread square.
// A seed below `solo_confidence` must itself agree with another read at a
// shared corner (two misreads never agree). Both repeat until nothing changes, so labels spread from the
// confident reads across an image. Quads accepted in the same round that disagree with each other are all
// dropped.
// Last, with `complete_tolerance`, a square of the checkerboard (white or black) whose other three
// corners are labeled labels the detection at its fourth corner (c_prev + c_next - c_opposite), when that
// detection is alone there and scores high: labels reach corners that no square could label.
#pragma once

#include <array>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "stages/types.h"
#include "suit/suit.h"
#include "util/options.h"

namespace suitcap {

struct LabelingOptions {
  // Minimum classifier confidence for a quad to be considered at all.
  double min_confidence = 0.0;
  // Reads at or above this confidence label on their own (seeds); reads below
  // it only when the topology confirms them. 0: every read is a seed (the paper).
  double seed_confidence = 0.0;
  // Seeds below this confidence must also agree with another read: one that
  // gives a shared detection the same id (1: every seed needs a partner; 0: off).
  double solo_confidence = 0.0;
  // Label valid squares the classifier could not read (empty code) from the
  // labels of their corners.
  bool infer_unread = true;
  // Labeled corners that must agree on an unread square's code and
  // orientation; with 1, the classifier's orientation must agree up to a half turn.
  int min_support = 2;
  // Keep only labels confirmed by two quads (both codes next to the corner
  // read and agreeing). Off by default: the paper keeps single-quad labels and
  // relies on the triangulator's outlier filter.
  bool require_two_quads = false;
  // A square's image is close to a parallelogram: |c0 + c2 - c1 - c3| is a
  // small part of its mean side. A quad that labeled corners with a larger
  // skew than this has a detection in the wrong place, most often a false
  // corner where the square's edge meets an occluding contour (the true
  // corner is hidden); the labels of its corners that no other quad gave are
  // dropped. 0 = off. Needs the corners' positions (LabelCorners' `corners`).
  double max_skew = 0.0;
  // Square completion: a square of the checkerboard (white or black; Suit::squares()) whose other
  // three corners are labeled predicts its fourth at c_prev + c_next - c_opposite. An unlabeled
  // detection within `complete_tolerance` x the square's side of that point takes the fourth id when
  // it is the only detection within `complete_isolation` x the side and scores at least
  // `complete_min_score`. Labels reach corners whose white squares are both cut by a silhouette or
  // were never read. One pass over the final labels (completed labels complete nothing); a detection
  // or id proposed twice is dropped. 0 = off. Needs the corners' positions.
  double complete_tolerance = 0.0;
  double complete_isolation = 0.7;
  double complete_min_score = 0.95;
  // Point symmetry (DropAsymmetricLabels, after LabelCorners): an X-junction of the checkerboard looks
  // the same turned by half a turn about it. A false corner where an occluding contour cuts a square's
  // edge does not, and the quad through it is often still close to a parallelogram (max_skew misses
  // it). Labels that one quad alone gave, and completed labels, are dropped when CornerSymmetry at
  // that quad's (the completing square's) mean side is below this. -1 = off (a correlation is never
  // below -1).
  double min_symmetry = -1.0;
  // Corner orientation (DropMisalignedLabels, after DropAsymmetricLabels): at an X-junction the image's
  // white diagonal (CornerAxis) bisects the two edges, so it runs along the bisector of the quad's sides
  // at that corner. A quad whose corner is a detection of another surface (an occluding contour cuts
  // the square and hides its corner next to a corner of the surface in front) has the other
  // surface's axis there. A label is dropped when every labeling quad containing its detection is off
  // the image's axis by more than this many degrees. 0 = off.
  double max_axis_deg = 0.0;
  // With infer_unread, a read whose code the suit does not have is a valid square the classifier misread:
  // it goes on as an unread square (labeled from its corners, reported unread in `unsure`) instead of being
  // dropped (the paper drops it).
  bool infer_unknown_codes = false;

  bool Check(std::string* error) const;
  static OptionBinder<LabelingOptions> Binder();
};

// How a quad came to label its corners.
enum class QuadSource { kRead, kConfirmed, kInferred };
const char* QuadSourceName(QuadSource s);

struct AcceptedQuad {
  std::string code;
  std::array<int, 4> corners;  // detection indices, clockwise from the code's top-left
  double confidence = 0;
  int candidate = -1;
  QuadSource source = QuadSource::kRead;
};

struct LabelingCounts {
  int unknown_code = 0;           // quads whose code is not in the suit
  int duplicate_code = 0;         // quads dropped because their code was read twice
  int conflicting_detection = 0;  // detections with disagreeing labels
  int conflicting_id = 0;         // ids claimed by several detections
  int confirmed = 0;              // labels given by two agreeing quads
  int confirmed_reads = 0;        // reads below seed_confidence the topology confirmed
  int unconfirmed_reads = 0;      // ... and those that labeled nothing
  int inferred_squares = 0;       // unread squares labeled from their corners (misread ones included)
  int misread_squares = 0;        // ... of them, squares whose unsure read the labels contradicted
  int skewed_dropped = 0;         // labels dropped by max_skew
  int completed = 0;              // labels added by square completion
  int asymmetric_dropped = 0;     // labels dropped by min_symmetry (DropAsymmetricLabels)
  int misaligned_dropped = 0;     // labels dropped by max_axis_deg (DropMisalignedLabels)
};

struct LabelingResult {
  std::vector<AcceptedQuad> quads;          // quads that labeled corners
  std::vector<std::pair<int, int>> labels;  // (detection index, corner id), sorted
  LabelingCounts counts;
  // Completed detections -> the side of the square that completed them (for DropAsymmetricLabels; not
  // written to images/*.json).
  std::map<int, double> completed_side;
  // The valid squares that labeled nothing: unsure reads the topology did not confirm (code, confidence)
  // and squares the classifier could not read (empty code), corners clockwise from the code's top-left as
  // the classifier turned them (source kRead). Another camera's view of the same square may read them
  // (docs/cnn.md "Reading across cameras").
  std::vector<AcceptedQuad> unsure;
};

// `corners` (the detections the candidates index) is needed only by max_skew and square completion.
LabelingResult LabelCorners(const Suit& suit, const std::vector<std::array<int, 4>>& candidates,
                            const std::vector<QuadResult>& accepted, const LabelingOptions& options,
                            const std::vector<Corner>& corners = {});

// |c0 + c2 - c1 - c3| / mean side of the quad `q` (detection indices into `corners`).
double QuadSkew(const std::vector<Corner>& corners, const std::array<int, 4>& q);

// How point symmetric the image is about (x, y): the correlation of three rings of 32 bilinear samples
// (radii 0.15, 0.22 and 0.3 x `side`, each ring's mean removed) with the same rings turned by half a
// turn. About 1 at an X-junction, near 0 or below where the pattern on one side of the point is not the
// other side's. Samples outside the image are clamped to its border. 0 for a flat patch.
double CornerSymmetry(const cv::Mat& grey, double x, double y, double side);

// The min_symmetry step: drops the labels of detections that exactly one of result->quads contains, or
// that square completion labeled (result->completed_side), whose CornerSymmetry at that quad's mean side
// (the completing square's side) is below options.min_symmetry (counted in asymmetric_dropped). Corners
// that two quads agree on are kept. No-op when min_symmetry <= -1. `grey`: the 8-bit image the corners
// were detected in.
void DropAsymmetricLabels(const cv::Mat& grey, const std::vector<Corner>& corners,
                          const LabelingOptions& options, LabelingResult* result);

// The direction (radians, modulo pi) of the white diagonal of the image at (x, y): the eigenvector of
// the larger eigenvalue of the Hessian of the image smoothed with a Gaussian of sigma 1.5 px (Sobel
// second derivatives). At an X-junction it bisects the two white squares. NaN where the Hessian is not
// a saddle (both eigenvalues of one sign) or the patch is flat.
double CornerAxis(const cv::Mat& grey, double x, double y);

// The angle (degrees, [0, 90]) between two lines of directions `a` and `b` (radians, either way along them).
double LineAngleDeg(double a, double b);

// The angle (degrees, [0, 90]) between CornerAxis at the quad's corner `t` (0-3) and the bisector of the
// quad's two sides there. 90 where CornerAxis is NaN.
double QuadCornerAxisDeviation(const cv::Mat& grey, const std::vector<Corner>& corners,
                               const std::array<int, 4>& q, int t);

// The max_axis_deg step: drops the labels whose detection lies in labeling quads (result->quads) that
// all deviate from the image's axis there by more than options.max_axis_deg (counted in
// misaligned_dropped). Completed labels (in no quad) are kept. No-op when max_axis_deg <= 0.
void DropMisalignedLabels(const cv::Mat& grey, const std::vector<Corner>& corners,
                          const LabelingOptions& options, LabelingResult* result);

}  // namespace suitcap
