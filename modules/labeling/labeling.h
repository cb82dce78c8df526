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
#pragma once

#include <array>
#include <string>
#include <utility>
#include <vector>

#include "stages/types.h"
#include "suit/suit.h"
#include "util/options.h"

namespace suitcap {

struct LabelingOptions {
  // Minimum classifier confidence for a quad to label its corners.
  double min_confidence = 0.0;
  // Keep only labels confirmed by two quads (both codes next to the corner
  // read and agreeing). Off by default: the paper keeps single-quad labels and
  // relies on the triangulator's outlier filter.
  bool require_two_quads = false;

  bool Check(std::string* error) const;
  static OptionBinder<LabelingOptions> Binder();
};

struct AcceptedQuad {
  std::string code;
  std::array<int, 4> corners;  // detection indices, clockwise from the code's top-left
  double confidence = 0;
  int candidate = -1;
};

struct LabelingCounts {
  int unknown_code = 0;           // quads whose code is not in the suit
  int duplicate_code = 0;         // quads dropped because their code was read twice
  int conflicting_detection = 0;  // detections with disagreeing labels
  int conflicting_id = 0;         // ids claimed by several detections
  int confirmed = 0;              // labels given by two agreeing quads
};

struct LabelingResult {
  std::vector<AcceptedQuad> quads;          // quads that labeled corners
  std::vector<std::pair<int, int>> labels;  // (detection index, corner id), sorted
  LabelingCounts counts;
};

LabelingResult LabelCorners(const Suit& suit, const std::vector<std::array<int, 4>>& candidates,
                            const std::vector<QuadResult>& accepted, const LabelingOptions& options);

}  // namespace suitcap
