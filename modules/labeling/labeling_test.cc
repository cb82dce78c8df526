// Unit tests of corner labeling (paper §3.2 "Corner labeling") on a tiny
// suit of two diagonal white squares sharing one corner: labels per
// orientation, the redundancy check, and each way a conflict is dropped.
#include "labeling/labeling.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <string>
#include <utility>
#include <vector>

#include "labeling/testing.h"
#include "util/error.h"

namespace suitcap {
namespace {

using Labels = std::vector<std::pair<int, int>>;  // (detection, corner id)

// Grid (corner ids):      Detections in the image are numbered differently:
//   0 --- 1                 id:  0  1  2  3  4  5  6
//   |  AB |                 det: 5  2  6  0  3  1  4
//   2 --- 3 --- 4
//         |  CD |           AB = [0, 1, 3, 2], CD = [3, 4, 6, 5] (upright,
//         5 --- 6           clockwise from the code's top-left); they share 3.
Suit TinySuit() {
  return Suit::FromJson(R"({
    "format": "suitcap.suit", "version": 1, "name": "two-squares",
    "alphabet": "ABCDEF", "num_corners": 7,
    "codes": [ {"code": "AB", "corners": [0, 1, 3, 2]},
               {"code": "CD", "corners": [3, 4, 6, 5]} ],
    "adjacent": [[0, 1]] })",
                        "tiny-suit");
}

// Candidates as the quad generator makes them: clockwise (y down) from the
// lowest detection index.
//   AB: geometric TL, TR, BR, BL = det 5, 2, 0, 6 -> starts at det 0: [0, 6, 5, 2]
//   CD: geometric TL, TR, BR, BL = det 0, 3, 4, 1 -> already from det 0
const std::vector<std::array<int, 4>> kCandidates = {{0, 6, 5, 2}, {0, 3, 4, 1}};
// Upright orientations: AB's top-left (det 5) is candidate corner 2, CD's
// (det 0) is candidate corner 0.
constexpr int kAbUpright = 2, kCdUpright = 0;

QuadResult Read(int candidate, int orientation, const std::string& code, double confidence = 0.9) {
  QuadResult r;
  r.candidate = candidate;
  r.orientation = orientation;
  r.code = code;
  r.confidence = confidence;
  return r;
}

TEST(Labeling, EachOrientationGivesTheRotatedLabels) {
  const Suit suit = TinySuit();
  // Candidate corner (o + i) % 4 gets l(AB, i); AB = [0, 1, 3, 2]. Written
  // out by hand per orientation, sorted by detection.
  const Labels expected[4] = {
      {{0, 0}, {2, 2}, {5, 3}, {6, 1}},  // o = 0: det 0 is the code's top-left
      {{0, 2}, {2, 3}, {5, 1}, {6, 0}},  // o = 1
      {{0, 3}, {2, 1}, {5, 0}, {6, 2}},  // o = 2: the true orientation
      {{0, 1}, {2, 0}, {5, 2}, {6, 3}},  // o = 3
  };
  for (int o = 0; o < 4; ++o) {
    const LabelingResult r = LabelCorners(suit, kCandidates, {Read(0, o, "AB")}, LabelingOptions());
    EXPECT_EQ(r.labels, expected[o]) << "orientation " << o;
    ASSERT_EQ(r.quads.size(), 1u);
    EXPECT_EQ(r.quads[0].code, "AB");
    EXPECT_EQ(r.quads[0].candidate, 0);
    EXPECT_EQ(r.quads[0].confidence, 0.9);
    // The accepted quad lists detections from the code's top-left.
    for (int i = 0; i < 4; ++i) EXPECT_EQ(r.quads[0].corners[i], kCandidates[0][(o + i) % 4]);
    EXPECT_EQ(r.counts.confirmed, 0);
  }
  const LabelingResult up = LabelCorners(suit, kCandidates, {Read(0, kAbUpright, "AB")}, {});
  EXPECT_EQ(up.quads[0].corners, (std::array<int, 4>{5, 2, 0, 6}));  // geometric TL, TR, BR, BL
}

TEST(Labeling, AgreeingSharedCornerIsConfirmed) {
  const Suit suit = TinySuit();
  const LabelingResult r = LabelCorners(
      suit, kCandidates, {Read(1, kCdUpright, "CD"), Read(0, kAbUpright, "AB")}, LabelingOptions());
  // Every detection labelled with its true id (det -> id table above).
  EXPECT_EQ(r.labels, (Labels{{0, 3}, {1, 5}, {2, 1}, {3, 4}, {4, 6}, {5, 0}, {6, 2}}));
  EXPECT_EQ(r.counts.confirmed, 1);  // det 0 = id 3 from both codes
  EXPECT_EQ(r.counts.conflicting_detection, 0);
  EXPECT_EQ(r.counts.conflicting_id, 0);
  ASSERT_EQ(r.quads.size(), 2u);
  EXPECT_EQ(r.quads[0].candidate, 0);  // sorted by candidate
  EXPECT_EQ(r.quads[1].candidate, 1);

  // require_two_quads keeps only the confirmed label.
  LabelingOptions two;
  two.require_two_quads = true;
  const LabelingResult c =
      LabelCorners(suit, kCandidates, {Read(0, kAbUpright, "AB"), Read(1, kCdUpright, "CD")}, two);
  EXPECT_EQ(c.labels, (Labels{{0, 3}}));
  EXPECT_EQ(c.counts.confirmed, 1);
  // ... and nothing at all from a single quad.
  EXPECT_TRUE(LabelCorners(suit, kCandidates, {Read(0, kAbUpright, "AB")}, two).labels.empty());
}

TEST(Labeling, DisagreeingSharedCornerIsDropped) {
  const Suit suit = TinySuit();
  // CD misread one step rotated (o = 1): it labels candidate corners
  // [3, 4, 1, 0] = ids [3, 4, 6, 5], so det 0 gets id 5 from CD but id 3 from
  // AB, and id 3 is also claimed by det 3.
  const LabelingResult r =
      LabelCorners(suit, kCandidates, {Read(0, kAbUpright, "AB"), Read(1, 1, "CD")}, LabelingOptions());
  EXPECT_EQ(r.counts.conflicting_detection, 1);  // det 0
  EXPECT_EQ(r.counts.conflicting_id, 1);         // id 3 (det 0 and det 3)
  EXPECT_EQ(r.counts.confirmed, 0);
  // det 0 unlabeled (two ids); det 3 unlabeled (its id 3 is contested);
  // everything else as each quad said.
  EXPECT_EQ(r.labels, (Labels{{1, 6}, {2, 1}, {4, 4}, {5, 0}, {6, 2}}));
  for (const auto& [det, id] : r.labels) EXPECT_NE(det, 0);
}

TEST(Labeling, SameCodeOnTwoCandidatesDropsBoth) {
  const Suit suit = TinySuit();
  const LabelingResult r = LabelCorners(
      suit, kCandidates, {Read(0, kAbUpright, "AB"), Read(1, kCdUpright, "AB")}, LabelingOptions());
  EXPECT_EQ(r.counts.duplicate_code, 2);
  EXPECT_TRUE(r.labels.empty());
  EXPECT_TRUE(r.quads.empty());
  // A third, distinct code is unaffected.
  const std::vector<std::array<int, 4>> three = {kCandidates[0], kCandidates[1], {0, 6, 5, 2}};
  const LabelingResult s = LabelCorners(
      suit, three, {Read(0, kAbUpright, "CD"), Read(1, kCdUpright, "CD"), Read(2, kAbUpright, "AB")}, {});
  EXPECT_EQ(s.counts.duplicate_code, 2);
  EXPECT_EQ(s.labels, (Labels{{0, 3}, {2, 1}, {5, 0}, {6, 2}}));
  ASSERT_EQ(s.quads.size(), 1u);
  EXPECT_EQ(s.quads[0].candidate, 2);
}

TEST(Labeling, UnknownCodeIsCountedAndIgnored) {
  const Suit suit = TinySuit();
  const LabelingResult r = LabelCorners(
      suit, kCandidates, {Read(0, kAbUpright, "BA"), Read(1, kCdUpright, "CD")}, LabelingOptions());
  EXPECT_EQ(r.counts.unknown_code, 1);
  EXPECT_EQ(r.labels, (Labels{{0, 3}, {1, 5}, {3, 4}, {4, 6}}));
  ASSERT_EQ(r.quads.size(), 1u);
  EXPECT_EQ(r.quads[0].code, "CD");
}

TEST(Labeling, MinConfidenceFiltersQuadsBeforeAnythingElse) {
  const Suit suit = TinySuit();
  LabelingOptions opts;
  opts.min_confidence = 0.5;
  const LabelingResult r = LabelCorners(
      suit, kCandidates,
      {Read(0, kAbUpright, "AB", 0.9), Read(1, kCdUpright, "CD", 0.49), Read(1, 3, "BA", 0.1)}, opts);
  EXPECT_EQ(r.labels, (Labels{{0, 3}, {2, 1}, {5, 0}, {6, 2}}));
  EXPECT_EQ(r.counts.confirmed, 0);
  EXPECT_EQ(r.counts.unknown_code, 0) << "a low-confidence quad is not read at all";
  // A confidence equal to the threshold passes.
  opts.min_confidence = 0.49;
  EXPECT_EQ(
      LabelCorners(suit, kCandidates, {Read(0, kAbUpright, "AB", 0.9), Read(1, kCdUpright, "CD", 0.49)}, opts)
          .labels.size(),
      7u);
  // A low-confidence duplicate does not spoil the confident read.
  opts.min_confidence = 0.5;
  const LabelingResult d =
      LabelCorners(suit, kCandidates, {Read(0, kAbUpright, "AB", 0.9), Read(1, kCdUpright, "AB", 0.2)}, opts);
  EXPECT_EQ(d.counts.duplicate_code, 0);
  EXPECT_EQ(d.labels.size(), 4u);
}

TEST(Labeling, BadCandidateIndexIsAnError) {
  const Suit suit = TinySuit();
  EXPECT_THROW(LabelCorners(suit, kCandidates, {Read(2, 0, "AB")}, {}), Error);
  EXPECT_THROW(LabelCorners(suit, kCandidates, {Read(-1, 0, "AB")}, {}), Error);
  EXPECT_TRUE(LabelCorners(suit, kCandidates, {}, {}).labels.empty());
}

// A 3×3 checkerboard of white squares with codes, as on a suit: white
// square (r, c) for r + c even, corners on a 4×4 grid, id = 4 y + x. Each
// inner corner is shared by two diagonal white squares. The image shows the
// grid with detection index = corner id + 100 (so a detection is never
// mistaken for an id).
//
//   0 ---- 1      2 ---- 3          codes: (0,0) AB  (0,2) CD
//   |  AB  |      |  CD  |                 (1,1) EF
//   4 ---- 5 ---- 6 ---- 7                 (2,0) BA  (2,2) DC
//          |  EF  |
//   8 ---- 9 ----10 ----11
//   |  BA  |      |  DC  |
//  12 ----13     14 ----15
using test_util::GridSuit;

// Candidate k of the image is square k of the suit, its corners starting at
// the code's corner kGridStart[k] (the generator does not know the upright).
constexpr int kGridStart[5] = {1, 3, 2, 0, 1};
std::vector<std::array<int, 4>> GridCandidates() {
  const int sq[5][4] = {{0, 1, 5, 4}, {2, 3, 7, 6}, {5, 6, 10, 9}, {8, 9, 13, 12}, {10, 11, 15, 14}};
  std::vector<std::array<int, 4>> c(5);
  for (int k = 0; k < 5; ++k)
    for (int i = 0; i < 4; ++i) c[k][i] = 100 + sq[k][(kGridStart[k] + i) % 4];
  return c;
}
// The upright orientation of candidate k: candidate corner o is the code's top-left.
int GridUpright(int k) { return (4 - kGridStart[k]) % 4; }
Labels GridTruth(std::initializer_list<int> ids) {
  Labels l;
  for (int id : ids) l.emplace_back(100 + id, id);
  return l;
}

TEST(LabelingTopology, DefaultsKeepThePapersRule) {
  // seed_confidence 0: every read labels on its own, however unsure.
  const Suit suit = GridSuit();
  const LabelingResult r =
      LabelCorners(suit, GridCandidates(), {Read(0, GridUpright(0), "AB", 0.01)}, LabelingOptions());
  EXPECT_EQ(r.labels, GridTruth({0, 1, 4, 5}));
  ASSERT_EQ(r.quads.size(), 1u);
  EXPECT_EQ(r.quads[0].source, QuadSource::kRead);
}

TEST(LabelingTopology, WeakReadsNeedANeighbourThatAgrees) {
  const Suit suit = GridSuit();
  LabelingOptions o;
  o.seed_confidence = 0.9;
  // A weak read alone labels nothing.
  LabelingResult r = LabelCorners(suit, GridCandidates(), {Read(2, GridUpright(2), "EF", 0.5)}, o);
  EXPECT_TRUE(r.labels.empty());
  EXPECT_EQ(r.counts.unconfirmed_reads, 1);
  // With the seed AB next to it (shared corner 5) it is confirmed, and the
  // confirmed EF confirms DC (corner 10) in turn: labels spread.
  r = LabelCorners(suit, GridCandidates(),
                   {Read(4, GridUpright(4), "DC", 0.4), Read(2, GridUpright(2), "EF", 0.5),
                    Read(0, GridUpright(0), "AB", 0.95)},
                   o);
  EXPECT_EQ(r.labels, GridTruth({0, 1, 4, 5, 6, 9, 10, 11, 14, 15}));
  EXPECT_EQ(r.counts.confirmed_reads, 2);
  EXPECT_EQ(r.counts.unconfirmed_reads, 0);
  EXPECT_EQ(r.counts.confirmed, 2);  // corners 5 and 10
  ASSERT_EQ(r.quads.size(), 3u);
  EXPECT_EQ(r.quads[0].source, QuadSource::kRead);
  EXPECT_EQ(r.quads[1].source, QuadSource::kConfirmed);
  EXPECT_EQ(r.quads[2].source, QuadSource::kConfirmed);
}

TEST(LabelingTopology, MisreadOrTurnedWeakReadsAreDropped) {
  const Suit suit = GridSuit();
  LabelingOptions o;
  o.seed_confidence = 0.9;
  const QuadResult seed = Read(0, GridUpright(0), "AB", 0.95);
  // EF read as CD (a code of the suit, but not the square across corner 5).
  LabelingResult r = LabelCorners(suit, GridCandidates(), {seed, Read(2, GridUpright(2), "CD", 0.5)}, o);
  EXPECT_EQ(r.labels, GridTruth({0, 1, 4, 5}));
  EXPECT_EQ(r.counts.unconfirmed_reads, 1);
  // EF right but turned by each of 90°, 180°, 270°: the shared corner gets
  // another id from it.
  for (int t = 1; t < 4; ++t) {
    r = LabelCorners(suit, GridCandidates(), {seed, Read(2, (GridUpright(2) + t) % 4, "EF", 0.5)}, o);
    EXPECT_EQ(r.labels, GridTruth({0, 1, 4, 5})) << "turn " << t;
    EXPECT_EQ(r.counts.confirmed_reads, 0);
  }
  // A weak read of a code a seed already holds is dropped, not a duplicate.
  r = LabelCorners(suit, GridCandidates(), {seed, Read(2, GridUpright(2), "AB", 0.5)}, o);
  EXPECT_EQ(r.labels, GridTruth({0, 1, 4, 5}));
  EXPECT_EQ(r.counts.duplicate_code, 0);
}

TEST(LabelingTopology, UnreadSquaresAreInferredFromTwoLabeledCorners) {
  const Suit suit = GridSuit();
  LabelingOptions o;
  o.seed_confidence = 0.9;
  // EF unread (empty code, any orientation): AB gives corner 5 and CD corner
  // 6, both name EF in the same orientation.
  const std::vector<QuadResult> reads = {Read(0, GridUpright(0), "AB", 0.95),
                                         Read(1, GridUpright(1), "CD", 0.95), Read(2, 3, "", 0.7)};
  LabelingResult r = LabelCorners(suit, GridCandidates(), reads, o);
  EXPECT_EQ(r.labels, GridTruth({0, 1, 2, 3, 4, 5, 6, 7, 9, 10}));
  EXPECT_EQ(r.counts.inferred_squares, 1);
  ASSERT_EQ(r.quads.size(), 3u);
  EXPECT_EQ(r.quads[2].code, "EF");
  EXPECT_EQ(r.quads[2].source, QuadSource::kInferred);
  EXPECT_EQ(r.quads[2].confidence, 0.7);
  for (int i = 0; i < 4; ++i) EXPECT_EQ(r.quads[2].corners[i], 100 + suit.Label("EF", i));
  // One labeled corner is not enough (it cannot tell the orientation's
  // support), nor is it with min_support 3.
  r = LabelCorners(suit, GridCandidates(), {reads[0], reads[2]}, o);
  EXPECT_EQ(r.labels, GridTruth({0, 1, 4, 5}));
  o.min_support = 3;
  EXPECT_EQ(LabelCorners(suit, GridCandidates(), reads, o).counts.inferred_squares, 0);
  // infer_unread off: unread squares are ignored.
  o.min_support = 2;
  o.infer_unread = false;
  EXPECT_EQ(LabelCorners(suit, GridCandidates(), reads, o).counts.inferred_squares, 0);
}

TEST(LabelingTopology, UnknownCodesAreInferredAsUnreadSquaresWhenAsked) {
  const Suit suit = GridSuit();
  LabelingOptions o;
  o.seed_confidence = 0.9;
  // EF misread as "FE", a code the suit does not have, confidently: dropped by default (the paper), labeled
  // from the corners AB and CD give with infer_unknown_codes, as the unread square of the test above.
  const std::vector<QuadResult> reads = {Read(0, GridUpright(0), "AB", 0.95),
                                         Read(1, GridUpright(1), "CD", 0.95), Read(2, 3, "FE", 0.99)};
  LabelingResult r = LabelCorners(suit, GridCandidates(), reads, o);
  EXPECT_EQ(r.counts.unknown_code, 1);
  EXPECT_EQ(r.counts.inferred_squares, 0);
  EXPECT_EQ(r.labels, GridTruth({0, 1, 2, 3, 4, 5, 6, 7}));
  EXPECT_TRUE(r.unsure.empty()) << "a dropped read is not reported";
  o.infer_unknown_codes = true;
  r = LabelCorners(suit, GridCandidates(), reads, o);
  EXPECT_EQ(r.counts.unknown_code, 1);
  EXPECT_EQ(r.counts.inferred_squares, 1);
  EXPECT_EQ(r.counts.misread_squares, 0);
  EXPECT_EQ(r.labels, GridTruth({0, 1, 2, 3, 4, 5, 6, 7, 9, 10}));
  ASSERT_EQ(r.quads.size(), 3u);
  EXPECT_EQ(r.quads[2].code, "EF");
  EXPECT_EQ(r.quads[2].source, QuadSource::kInferred);
  for (int i = 0; i < 4; ++i) EXPECT_EQ(r.quads[2].corners[i], 100 + suit.Label("EF", i));
  // Alone (no labeled corner names it) it labels nothing and is reported as an unread square, without its
  // code.
  r = LabelCorners(suit, GridCandidates(), {reads[2]}, o);
  EXPECT_TRUE(r.labels.empty());
  ASSERT_EQ(r.unsure.size(), 1u);
  EXPECT_EQ(r.unsure[0].code, "");
  // It needs infer_unread.
  o.infer_unread = false;
  EXPECT_EQ(LabelCorners(suit, GridCandidates(), reads, o).counts.inferred_squares, 0);
}

TEST(LabelingTopology, InferenceChainsAndStopsAtConflicts) {
  const Suit suit = GridSuit();
  LabelingOptions o;
  o.seed_confidence = 0.9;
  // AB and CD read; EF unread -> inferred; then BA and DC unread, each with
  // two corners labeled only once EF is: they are inferred in the next round.
  LabelingResult r = LabelCorners(suit, GridCandidates(),
                                  {Read(0, GridUpright(0), "AB", 0.95), Read(1, GridUpright(1), "CD", 0.95),
                                   Read(2, 0, "", 0.7), Read(3, 0, "", 0.7), Read(4, 0, "", 0.7)},
                                  o);
  EXPECT_EQ(r.counts.inferred_squares, 1) << "BA and DC share only corner 9 / 10 with EF";
  EXPECT_EQ(r.labels, GridTruth({0, 1, 2, 3, 4, 5, 6, 7, 9, 10}));
  // An unread square whose two labeled corners agree but whose third corner
  // is a detection already labeled otherwise (EF's corner 9 detected where
  // BA's corner 8 is) is dropped.
  std::vector<std::array<int, 4>> cands = GridCandidates();
  std::replace(cands[2].begin(), cands[2].end(), 109, 108);
  r = LabelCorners(suit, cands,
                   {Read(0, GridUpright(0), "AB", 0.95), Read(1, GridUpright(1), "CD", 0.95),
                    Read(3, GridUpright(3), "BA", 0.95), Read(2, 0, "", 0.7)},
                   o);
  EXPECT_EQ(r.counts.inferred_squares, 0);
  EXPECT_EQ(r.labels, GridTruth({0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 12, 13}));
}

TEST(LabelingTopology, ProposalsThatDisagreeWithEachOtherAreAllDropped) {
  const Suit suit = GridSuit();
  LabelingOptions o;
  o.seed_confidence = 0.9;
  // Two weak reads of EF on two candidates (the real one and a copy), both
  // confirmed by AB in the same round: neither labels.
  std::vector<std::array<int, 4>> cands = GridCandidates();
  cands.push_back(cands[2]);
  const LabelingResult r =
      LabelCorners(suit, cands,
                   {Read(0, GridUpright(0), "AB", 0.95), Read(2, GridUpright(2), "EF", 0.5),
                    Read(5, GridUpright(2), "EF", 0.5)},
                   o);
  EXPECT_EQ(r.labels, GridTruth({0, 1, 4, 5}));
  EXPECT_EQ(r.counts.confirmed_reads, 0);
  EXPECT_EQ(r.counts.unconfirmed_reads, 2);
}

TEST(LabelingTopology, SeedConflictsBlockPropagation) {
  const Suit suit = GridSuit();
  LabelingOptions o;
  o.seed_confidence = 0.9;
  // AB right and EF read turned by 180° with high confidence (a seed's
  // mistake): EF gives corner 5's detection id 10 and corner 10's detection
  // id 5, so detection 105 and id 5 are contested and left out. The weak DC,
  // right, would share corner 10 with EF: nothing confirms it.
  const LabelingResult r =
      LabelCorners(suit, GridCandidates(),
                   {Read(0, GridUpright(0), "AB", 0.95), Read(2, (GridUpright(2) + 2) % 4, "EF", 0.95),
                    Read(4, GridUpright(4), "DC", 0.5)},
                   o);
  EXPECT_EQ(r.counts.conflicting_detection, 1);
  EXPECT_EQ(r.counts.conflicting_id, 1);
  for (const auto& [det, id] : r.labels) {
    EXPECT_NE(det, 105);
    EXPECT_NE(det, 110);
  }
  EXPECT_EQ(r.counts.confirmed_reads, 0);
  EXPECT_EQ(r.counts.unconfirmed_reads, 1);
}

TEST(LabelingTopology, OneCornerAndTheClassifiersOrientationInferASquare) {
  const Suit suit = GridSuit();
  LabelingOptions o;
  o.seed_confidence = 0.9;
  o.min_support = 1;
  const QuadResult seed = Read(0, GridUpright(0), "AB", 0.95);
  // EF unread, the classifier's orientation right or half a turn off: corner
  // 5 alone names EF and its orientation.
  for (int t : {0, 2}) {
    const LabelingResult r =
        LabelCorners(suit, GridCandidates(), {seed, Read(2, (GridUpright(2) + t) % 4, "", 0.7)}, o);
    EXPECT_EQ(r.labels, GridTruth({0, 1, 4, 5, 6, 9, 10})) << "turn " << t;
    EXPECT_EQ(r.counts.inferred_squares, 1);
  }
  // A quarter turn off: the classifier disagrees, nothing is inferred.
  for (int t : {1, 3}) {
    const LabelingResult r =
        LabelCorners(suit, GridCandidates(), {seed, Read(2, (GridUpright(2) + t) % 4, "", 0.7)}, o);
    EXPECT_EQ(r.labels, GridTruth({0, 1, 4, 5})) << "turn " << t;
  }
  // A misread (EF read as CD, contradicted at corner 5) goes on as unread and
  // is labeled as EF; so is a weak read of a code a seed holds.
  for (const char* code : {"CD", "AB"}) {
    const LabelingResult r =
        LabelCorners(suit, GridCandidates(), {seed, Read(2, GridUpright(2), code, 0.5)}, o);
    EXPECT_EQ(r.labels, GridTruth({0, 1, 4, 5, 6, 9, 10})) << code;
    EXPECT_EQ(r.counts.inferred_squares, 1) << code;
    EXPECT_EQ(r.counts.misread_squares, 1) << code;
    EXPECT_EQ(r.counts.unconfirmed_reads, 0) << code;
    ASSERT_EQ(r.quads.size(), 2u);
    EXPECT_EQ(r.quads[1].code, "EF");
    EXPECT_EQ(r.quads[1].source, QuadSource::kInferred);
  }
}

TEST(LabelingTopology, SingleCornerInferenceDoesNotChain) {
  const Suit suit = GridSuit();
  LabelingOptions o;
  o.seed_confidence = 0.9;
  o.min_support = 1;
  // AB read; EF unread is named by corner 5 alone. DC and BA, unread, touch
  // EF only (corners 10 and 9): those labels came from a single corner, so
  // they do not name further squares on their own.
  const std::vector<QuadResult> reads = {Read(0, GridUpright(0), "AB", 0.95),
                                         Read(2, GridUpright(2), "", 0.7), Read(3, GridUpright(3), "", 0.7),
                                         Read(4, GridUpright(4), "", 0.7)};
  LabelingResult r = LabelCorners(suit, GridCandidates(), reads, o);
  EXPECT_EQ(r.counts.inferred_squares, 1);
  EXPECT_EQ(r.labels, GridTruth({0, 1, 4, 5, 6, 9, 10}));
  // With CD read too, EF is named by two corners (5 and 6): its labels are
  // firm and DC and BA follow.
  std::vector<QuadResult> more = reads;
  more.push_back(Read(1, GridUpright(1), "CD", 0.95));
  r = LabelCorners(suit, GridCandidates(), more, o);
  EXPECT_EQ(r.counts.inferred_squares, 3);
  EXPECT_EQ(r.labels.size(), 16u);
}

TEST(LabelingTopology, UnsureSeedsNeedAnAgreeingRead) {
  const Suit suit = GridSuit();
  LabelingOptions o;
  o.seed_confidence = 0.3;
  o.solo_confidence = 0.95;
  // A lone read below solo_confidence labels nothing...
  LabelingResult r = LabelCorners(suit, GridCandidates(), {Read(0, GridUpright(0), "AB", 0.6)}, o);
  EXPECT_TRUE(r.labels.empty());
  EXPECT_EQ(r.counts.unconfirmed_reads, 1);
  // ... nor do two that disagree (EF misread as CD next to AB) ...
  r = LabelCorners(suit, GridCandidates(),
                   {Read(0, GridUpright(0), "AB", 0.6), Read(2, GridUpright(2), "CD", 0.6)}, o);
  EXPECT_TRUE(r.labels.empty());
  // ... but two that agree at their shared corner both label, and then
  // confirm their neighbours' unsure reads.
  r = LabelCorners(suit, GridCandidates(),
                   {Read(0, GridUpright(0), "AB", 0.6), Read(2, GridUpright(2), "EF", 0.4),
                    Read(4, GridUpright(4), "DC", 0.1)},
                   o);
  EXPECT_EQ(r.labels, GridTruth({0, 1, 4, 5, 6, 9, 10, 11, 14, 15}));
  ASSERT_EQ(r.quads.size(), 3u);
  EXPECT_EQ(r.quads[0].source, QuadSource::kRead);
  EXPECT_EQ(r.quads[1].source, QuadSource::kRead);
  EXPECT_EQ(r.quads[2].source, QuadSource::kConfirmed);
  // A sure read labels alone.
  r = LabelCorners(suit, GridCandidates(), {Read(0, GridUpright(0), "AB", 0.96)}, o);
  EXPECT_EQ(r.labels, GridTruth({0, 1, 4, 5}));
}

TEST(LabelingOptions, CheckAndBinder) {
  std::string error;
  EXPECT_TRUE(LabelingOptions().Check(&error));
  LabelingOptions bad;
  bad.min_confidence = 1.5;
  EXPECT_FALSE(bad.Check(&error));
  EXPECT_NE(error.find("'min_confidence'"), std::string::npos) << error;
  bad.min_confidence = -0.1;
  EXPECT_FALSE(bad.Check(&error));
  bad = LabelingOptions();
  bad.seed_confidence = 2;
  EXPECT_FALSE(bad.Check(&error));
  EXPECT_NE(error.find("'seed_confidence'"), std::string::npos) << error;
  bad = LabelingOptions();
  bad.solo_confidence = -1;
  EXPECT_FALSE(bad.Check(&error));
  EXPECT_NE(error.find("'solo_confidence'"), std::string::npos) << error;
  bad = LabelingOptions();
  bad.min_support = 0;
  EXPECT_FALSE(bad.Check(&error));
  EXPECT_NE(error.find("'min_support'"), std::string::npos) << error;
  // The binder exposes the options with their defaults (parsing through it
  // is tested with the config, modules/pipeline/config_test.cc).
  const std::vector<OptionDesc> d = LabelingOptions::Binder().Describe();
  ASSERT_EQ(d.size(), 13u);
  EXPECT_EQ(d[0].name, "min_confidence");
  EXPECT_EQ(d[0].type, OptionType::kDouble);
  EXPECT_EQ(d[0].default_value, "0");
  EXPECT_EQ(d[1].name, "seed_confidence");
  EXPECT_EQ(d[1].default_value, "0");
  EXPECT_EQ(d[2].name, "solo_confidence");
  EXPECT_EQ(d[2].default_value, "0");
  EXPECT_EQ(d[3].name, "infer_unread");
  EXPECT_EQ(d[3].default_value, "true");
  EXPECT_EQ(d[4].name, "min_support");
  EXPECT_EQ(d[4].default_value, "2");
  EXPECT_EQ(d[5].name, "require_two_quads");
  EXPECT_EQ(d[5].type, OptionType::kBool);
  EXPECT_EQ(d[5].default_value, "false");
  EXPECT_EQ(d[6].name, "max_skew");
  EXPECT_EQ(d[6].default_value, "0");
  EXPECT_EQ(d[7].name, "complete_tolerance");
  EXPECT_EQ(d[7].default_value, "0");
  EXPECT_EQ(d[8].name, "complete_isolation");
  EXPECT_EQ(d[8].default_value, "0.7");
  EXPECT_EQ(d[9].name, "complete_min_score");
  EXPECT_EQ(d[9].default_value, "0.95");
  EXPECT_EQ(d[10].name, "min_symmetry");
  EXPECT_EQ(d[10].default_value, "-1");
  EXPECT_EQ(d[11].name, "max_axis_deg");
  EXPECT_EQ(d[11].default_value, "0");
  EXPECT_EQ(d[12].name, "infer_unknown_codes");
  EXPECT_EQ(d[12].type, OptionType::kBool);
  EXPECT_EQ(d[12].default_value, "false");
  bad = LabelingOptions();
  bad.min_symmetry = 1.5;
  EXPECT_FALSE(bad.Check(&error));
  EXPECT_NE(error.find("'min_symmetry'"), std::string::npos) << error;
  bad.min_symmetry = -1.01;
  EXPECT_FALSE(bad.Check(&error));
  for (double v : {-1.0, 91.0}) {
    bad = LabelingOptions();
    bad.max_axis_deg = v;
    EXPECT_FALSE(bad.Check(&error)) << v;
    EXPECT_NE(error.find("'max_axis_deg'"), std::string::npos) << error;
  }
}

// Detections at their grid positions (20 px squares), numbered as above.
std::vector<Corner> GridCorners() {
  //                    det 0     1         2        3         4         5       6
  const double xy[7][2] = {{20, 20}, {20, 40}, {20, 0}, {40, 20}, {40, 40}, {0, 0}, {0, 20}};
  std::vector<Corner> c;
  for (const auto& p : xy) c.push_back({p[0], p[1], 1.0});
  return c;
}

TEST(Labeling, MaxSkewDropsTheLabelsOnlyASkewedQuadGave) {
  const Suit suit = TinySuit();
  const std::vector<QuadResult> reads = {Read(0, kAbUpright, "AB"), Read(1, kCdUpright, "CD")};
  std::vector<Corner> corners = GridCorners();
  EXPECT_DOUBLE_EQ(QuadSkew(corners, kCandidates[0]), 0.0);
  LabelingOptions o;
  o.max_skew = 0.25;
  const LabelingResult clean = LabelCorners(suit, kCandidates, reads, o, corners);
  EXPECT_EQ(clean.labels.size(), 7u);
  EXPECT_EQ(clean.counts.skewed_dropped, 0);
  // AB's top-left (id 0, det 5) is a false corner 7 px along the square's top edge, as where an
  // occluding contour cuts the edge: skew 7 / 18.4 = 0.38.
  corners[5].x += 7;
  EXPECT_NEAR(QuadSkew(corners, kCandidates[0]), 7.0 / ((13 + 20 + 20 + std::hypot(7.0, 20.0)) / 4), 1e-12);
  const LabelingResult r = LabelCorners(suit, kCandidates, reads, o, corners);
  // AB's corners that CD does not share (dets 5, 2, 6) lose their labels; det 0 (id 3) keeps its
  // label, CD gave it too.
  EXPECT_EQ(r.labels, (Labels{{0, 3}, {1, 5}, {3, 4}, {4, 6}}));
  EXPECT_EQ(r.counts.skewed_dropped, 3);
  // Off (0) or a looser bound: every label stays.
  o.max_skew = 0.0;
  EXPECT_EQ(LabelCorners(suit, kCandidates, reads, o, corners).labels.size(), 7u);
  o.max_skew = 0.5;
  EXPECT_EQ(LabelCorners(suit, kCandidates, reads, o, corners).labels.size(), 7u);
  // Without positions the check cannot run and labels nothing differently.
  o.max_skew = 0.25;
  EXPECT_EQ(LabelCorners(suit, kCandidates, reads, o).labels.size(), 7u);
  std::string err;
  o.max_skew = -1;
  EXPECT_FALSE(o.Check(&err));
  EXPECT_NE(err.find("max_skew"), std::string::npos);
}

// A 3 x 3 checkerboard of 4 x 4 corners (id 4 r + c), the white squares around a black centre:
//    0 -- 1 -- 2 -- 3
//    |    | AB |    |
//    4 -- 5 -- 6 -- 7
//    | CD |  . | EF |       the black centre [5, 6, 10, 9] has an edge of each white square
//    8 -- 9 --10 --11
//    |    | GH |    |
//   12 --13 --14 --15
// Detection k is corner k at (20 c, 20 r) (20 px squares); candidate = the white square, upright.
Suit CrossSuit() {
  return Suit::FromJson(R"({
    "format": "suitcap.suit", "version": 1, "name": "cross", "alphabet": "ABCDEFGH", "num_corners": 16,
    "codes": [ {"code": "AB", "corners": [1, 2, 6, 5]}, {"code": "CD", "corners": [4, 5, 9, 8]},
               {"code": "EF", "corners": [6, 7, 11, 10]}, {"code": "GH", "corners": [9, 10, 14, 13]} ] })",
                        "cross-suit");
}
const std::vector<std::array<int, 4>> kCross = {{1, 2, 6, 5}, {4, 5, 9, 8}, {6, 7, 11, 10}, {9, 10, 14, 13}};
std::vector<Corner> CrossCorners() {
  std::vector<Corner> c;
  for (int k = 0; k < 16; ++k) c.push_back({20.0 * (k % 4), 20.0 * (k / 4), 1.0});
  return c;
}

TEST(Labeling, SquareCompletionLabelsTheFourthCornerOfABlackSquare) {
  const Suit suit = CrossSuit();
  ASSERT_EQ(suit.squares().size(), 5u);
  EXPECT_EQ(suit.squares()[4], (std::array<CornerId, 4>{5, 6, 10, 9}));
  // AB and EF read: the black centre has corners 5, 6 and 10 labeled; 9 (det 9) is not.
  const std::vector<QuadResult> reads = {Read(0, 0, "AB"), Read(2, 0, "EF")};
  std::vector<Corner> corners = CrossCorners();
  const Labels read_only = {{1, 1}, {2, 2}, {5, 5}, {6, 6}, {7, 7}, {10, 10}, {11, 11}};
  EXPECT_EQ(LabelCorners(suit, kCross, reads, {}, corners).labels, read_only);
  LabelingOptions o;
  o.complete_tolerance = 0.25;
  LabelingResult r = LabelCorners(suit, kCross, reads, o, corners);
  Labels expected = read_only;
  expected.insert(expected.begin() + 5, {9, 9});
  EXPECT_EQ(r.labels, expected);
  EXPECT_EQ(r.counts.completed, 1);
  // The completing square's side (20 px squares here) goes along for DropAsymmetricLabels.
  ASSERT_EQ(r.completed_side.size(), 1u);
  EXPECT_NEAR(r.completed_side.at(9), 20.0, 1.5);
  // One pass: det 9's new label completes nothing (CD and GH still have one labeled corner each),
  // and the quads list only the reads.
  EXPECT_EQ(r.quads.size(), 2u);
  // 4 px from the prediction (0.2 of the side): still taken; 6 px (0.3): not.
  corners[9].x += 4;
  EXPECT_EQ(LabelCorners(suit, kCross, reads, o, corners).counts.completed, 1);
  corners[9].x += 2;
  EXPECT_EQ(LabelCorners(suit, kCross, reads, o, corners).labels, read_only);
  corners = CrossCorners();
  // A second detection within the isolation radius (0.7 x 20 = 14 px): neither is labeled.
  corners.push_back({corners[9].x + 10, corners[9].y, 1.0});
  r = LabelCorners(suit, kCross, reads, o, corners);
  EXPECT_EQ(r.labels, read_only);
  corners.back().x += 5;  // 15 px: outside it
  EXPECT_EQ(LabelCorners(suit, kCross, reads, o, corners).counts.completed, 1);
  corners = CrossCorners();
  // A weak detection is not labeled.
  corners[9].score = 0.5;
  EXPECT_EQ(LabelCorners(suit, kCross, reads, o, corners).labels, read_only);
  o.complete_min_score = 0.4;
  EXPECT_EQ(LabelCorners(suit, kCross, reads, o, corners).counts.completed, 1);
  // Without positions, or off: nothing added.
  EXPECT_EQ(LabelCorners(suit, kCross, reads, o).labels, read_only);
  o.complete_tolerance = 0;
  EXPECT_EQ(LabelCorners(suit, kCross, reads, o, corners).labels, read_only);
  // Bad values name the option.
  std::string err;
  o.complete_tolerance = 0.5;
  EXPECT_FALSE(o.Check(&err));
  EXPECT_NE(err.find("complete_tolerance"), std::string::npos);
  o.complete_tolerance = 0.25;
  o.complete_isolation = 0.2;
  EXPECT_FALSE(o.Check(&err));
  EXPECT_NE(err.find("complete_isolation"), std::string::npos);
  o.complete_isolation = 0.7;
  o.complete_min_score = NAN;
  EXPECT_FALSE(o.Check(&err));
  EXPECT_NE(err.find("complete_min_score"), std::string::npos);
}

TEST(Labeling, SquareCompletionSkipsFullSquaresAndSkewedQuadsCorners) {
  const Suit suit = CrossSuit();
  LabelingOptions o;
  o.complete_tolerance = 0.25;
  const std::vector<Corner> corners = CrossCorners();
  // AB, CD and EF read: corners 5, 6, 9, 10 all labeled, nothing to complete.
  LabelingResult r =
      LabelCorners(suit, kCross, {Read(0, 0, "AB"), Read(1, 0, "CD"), Read(2, 0, "EF")}, o, corners);
  EXPECT_EQ(r.counts.completed, 0);
  EXPECT_EQ(r.labels.size(), 10u);
  // A detection that labeled a skewed quad's corner alone is not completed: det 9 moved 5 px up
  // (0.25 of the side) makes CD skewed; CD then loses its own corners 4, 8, 9 and det 9 takes no id.
  // Without the skew check the same detection is completed (5 px = 0.25 of the side).
  std::vector<Corner> moved = CrossCorners();
  moved[9].y -= 5;
  EXPECT_EQ(LabelCorners(suit, kCross, {Read(0, 0, "AB"), Read(2, 0, "EF")}, o, moved).counts.completed, 1);
  o.max_skew = 0.2;
  r = LabelCorners(suit, kCross, {Read(0, 0, "AB"), Read(1, 0, "CD"), Read(2, 0, "EF")}, o, moved);
  EXPECT_EQ(r.counts.skewed_dropped, 3);
  EXPECT_EQ(r.counts.completed, 0);
  for (const auto& [det, id] : r.labels) EXPECT_NE(det, 9);
}

// A checkerboard of 20 px squares whose grid point (i, j) sits at (9.5 + 20 i, 9.5 + 20 j) (pixel
// centres are integers); square (i, j) is white when i + j is even. Anti-aliased by rendering at 4x and
// averaging, then blurred a little as a lens does.
cv::Mat BoardImage(int cols, int rows) {
  constexpr int kSs = 4, kSq = 20, kOff = 10;
  cv::Mat big((2 * kOff + rows * kSq) * kSs, (2 * kOff + cols * kSq) * kSs, CV_8UC1, cv::Scalar(128));
  for (int j = 0; j < rows; ++j) {
    for (int i = 0; i < cols; ++i) {
      big(cv::Rect((kOff + i * kSq) * kSs, (kOff + j * kSq) * kSs, kSq * kSs, kSq * kSs))
          .setTo((i + j) % 2 == 0 ? 230 : 25);
    }
  }
  cv::Mat out;
  cv::resize(big, out, cv::Size(big.cols / kSs, big.rows / kSs), 0, 0, cv::INTER_AREA);
  cv::GaussianBlur(out, out, cv::Size(0, 0), 0.8);
  return out;
}

// An occluder (a flat grey surface) in front of the left half of the neighbourhood of (x, y): the
// detection there is a junction of the occluding contour with the board's edges, not an X-junction.
void Occlude(cv::Mat* img, double x, double y) {
  const cv::Point2d tl(x - 12, y - 9);
  (*img)(cv::Rect(cv::Point(cvRound(tl.x), cvRound(tl.y)), cv::Size(12, 18))).setTo(60);
}

TEST(CornerSymmetry, XJunctionsAreSymmetricOccludedOnesAndFlatPatchesAreNot) {
  cv::Mat img = BoardImage(4, 4);
  for (int i = 1; i < 4; ++i) {
    for (int j = 1; j < 4; ++j) {
      EXPECT_GT(CornerSymmetry(img, 9.5 + 20 * i, 9.5 + 20 * j, 20), 0.99) << i << "," << j;
      // A detection 0.36 px off (the samples are bilinear) is still far above 0.
      EXPECT_GT(CornerSymmetry(img, 9.5 + 20 * i + 0.3, 9.5 + 20 * j - 0.2, 20), 0.9) << i << "," << j;
    }
  }
  Occlude(&img, 49.5, 49.5);
  EXPECT_LT(CornerSymmetry(img, 49.5, 49.5, 20), 0.0);
  const cv::Mat flat(40, 40, CV_8UC1, cv::Scalar(100));
  EXPECT_EQ(CornerSymmetry(flat, 20, 20, 20), 0.0);
  // Rings leaving the image are clamped, not read out of bounds.
  EXPECT_TRUE(std::isfinite(CornerSymmetry(img, 0.5, 0.5, 40)));
}

TEST(Labeling, MinSymmetryDropsOnlyAsymmetricCornersOneQuadGave) {
  cv::Mat img = BoardImage(6, 5);
  const auto g = [](int i, int j) { return Corner{9.5 + 20 * i, 9.5 + 20 * j, 1.0}; };
  // Detections: white square (1, 1) = 0 1 2 3, white square (2, 2) = 2 4 5 6 sharing detection 2, and
  // detection 7 labeled by no quad (as square completion labels; a result read back from a file has no
  // completed sides).
  const std::vector<Corner> corners = {g(1, 1), g(2, 1), g(2, 2), g(1, 2),
                                       g(3, 2), g(3, 3), g(2, 3), g(4, 4)};
  Occlude(&img, corners[5].x, corners[5].y);  // one quad's corner
  Occlude(&img, corners[2].x, corners[2].y);  // the shared corner
  Occlude(&img, corners[7].x, corners[7].y);  // the completed one
  LabelingResult r;
  r.quads.resize(2);
  r.quads[0].corners = {0, 1, 2, 3};
  r.quads[1].corners = {2, 4, 5, 6};
  for (int d = 0; d < 8; ++d) r.labels.emplace_back(d, 100 + d);
  const LabelingResult before = r;  // detection 7 without a completed side: not checked

  LabelingOptions off;  // min_symmetry -1
  DropAsymmetricLabels(img, corners, off, &r);
  EXPECT_EQ(r.labels, before.labels);
  EXPECT_EQ(r.counts.asymmetric_dropped, 0);

  LabelingOptions on;
  on.min_symmetry = 0.0;
  DropAsymmetricLabels(img, corners, on, &r);
  std::vector<std::pair<int, int>> want = before.labels;
  want.erase(want.begin() + 5);
  EXPECT_EQ(r.labels, want);
  EXPECT_EQ(r.counts.asymmetric_dropped, 1);

  // Square completion records the side of the square that completed a detection: it is checked there.
  LabelingResult completed = before;
  completed.completed_side[7] = 20;
  DropAsymmetricLabels(img, corners, on, &completed);
  want.pop_back();
  EXPECT_EQ(completed.labels, want);
  EXPECT_EQ(completed.counts.asymmetric_dropped, 2);
}

// An X-junction turned by `deg` painted over a disc of radius 9 px about (x, y): white where both
// coordinates along the turned axes have one sign (4 x 4 samples a pixel), so its white diagonal runs at
// deg + 45 degrees.
void PaintJunction(cv::Mat* img, double x, double y, double deg) {
  const double a = deg * 3.14159265358979323846 / 180, ca = std::cos(a), sa = std::sin(a);
  for (int py = cvFloor(y) - 9; py <= cvCeil(y) + 9; ++py) {
    for (int px = cvFloor(x) - 9; px <= cvCeil(x) + 9; ++px) {
      if (std::hypot(px - x, py - y) > 9) continue;
      double white = 0;
      for (int sy = 0; sy < 4; ++sy) {
        for (int sx = 0; sx < 4; ++sx) {
          const double dx = px - 0.375 + 0.25 * sx - x, dy = py - 0.375 + 0.25 * sy - y;
          const double u = ca * dx + sa * dy, v = -sa * dx + ca * dy;
          white += ((u > 0) == (v > 0)) / 16.0;
        }
      }
      img->at<uint8_t>(py, px) = static_cast<uint8_t>(std::lround(25 + 205 * white));
    }
  }
}

double AngleDiffDeg(double a_rad, double b_deg) {
  double d = std::fmod(std::abs(a_rad * 180 / 3.14159265358979323846 - b_deg), 180.0);
  return std::min(d, 180 - d);
}

TEST(CornerAxis, IsTheWhiteDiagonalOfAnXJunction) {
  for (double deg : {0.0, 17.0, 33.0, 60.0, 100.0}) {
    cv::Mat img(40, 40, CV_8UC1, cv::Scalar(128));
    PaintJunction(&img, 20.3, 19.6, deg);
    EXPECT_LT(AngleDiffDeg(CornerAxis(img, 20.3, 19.6), deg + 45), 2.0) << deg;
    // 0.4 px off the junction it still points the same way.
    EXPECT_LT(AngleDiffDeg(CornerAxis(img, 20.6, 19.3), deg + 45), 5.0) << deg;
  }
  const cv::Mat board =
      BoardImage(4, 4);  // white squares (i + j even) meet at 45 degrees at (2, 2), at 135 at (2, 1)
  EXPECT_LT(AngleDiffDeg(CornerAxis(board, 49.5, 49.5), 45), 2.0);
  EXPECT_LT(AngleDiffDeg(CornerAxis(board, 49.5, 29.5), 135), 2.0);
  const cv::Mat flat(40, 40, CV_8UC1, cv::Scalar(100));
  EXPECT_TRUE(std::isnan(CornerAxis(flat, 20, 20)));
  CornerAxis(board, 0.5, 0.5);  // at the border: replicated, read in bounds (ASan)
}

TEST(Labeling, MaxAxisDegDropsLabelsWhoseQuadsAllMissTheImagesAxis) {
  cv::Mat img = BoardImage(6, 5);
  const auto g = [](int i, int j) { return Corner{9.5 + 20 * i, 9.5 + 20 * j, 1.0}; };
  // White squares (1, 1) = detections 0 1 2 3 and (2, 2) = 2 4 5 6 share detection 2. At detections 2 and 5
  // the image is another surface's junction, turned by 40 degrees (an occluding contour hides the board's
  // corner right behind it). Quad 2 is that surface's square at detection 2 (its other corners, 7-9, carry no
  // label). Detection 10 is in no quad (as square completion labels).
  std::vector<Corner> corners = {g(1, 1), g(2, 1), g(2, 2), g(1, 2), g(3, 2), g(3, 3), g(2, 3)};
  const double a = 40 * 3.14159265358979323846 / 180;
  const auto turned = [&](double u, double v) {
    return Corner{corners[2].x + u * std::cos(a) - v * std::sin(a),
                  corners[2].y + u * std::sin(a) + v * std::cos(a), 1.0};
  };
  corners.push_back(turned(20, 0));
  corners.push_back(turned(20, 20));
  corners.push_back(turned(0, 20));
  corners.push_back(g(4, 4));
  PaintJunction(&img, corners[2].x, corners[2].y, 40);
  PaintJunction(&img, corners[5].x, corners[5].y, 40);
  for (int t : {0, 1, 3}) EXPECT_LT(QuadCornerAxisDeviation(img, corners, {0, 1, 2, 3}, t), 3.0) << t;
  EXPECT_NEAR(QuadCornerAxisDeviation(img, corners, {0, 1, 2, 3}, 2), 40, 3);
  EXPECT_NEAR(QuadCornerAxisDeviation(img, corners, {2, 4, 5, 6}, 2), 40, 3);
  EXPECT_LT(QuadCornerAxisDeviation(img, corners, {2, 7, 8, 9}, 0), 3.0);

  LabelingResult r;
  r.quads.resize(3);
  r.quads[0].corners = {0, 1, 2, 3};
  r.quads[1].corners = {2, 4, 5, 6};
  r.quads[2].corners = {2, 7, 8, 9};
  for (int d : {0, 1, 2, 3, 4, 5, 6, 10}) r.labels.emplace_back(d, 100 + d);
  const LabelingResult before = r;

  LabelingOptions off;  // max_axis_deg 0
  DropMisalignedLabels(img, corners, off, &r);
  EXPECT_EQ(r.labels, before.labels);

  LabelingOptions on;
  on.max_axis_deg = 20;
  DropMisalignedLabels(img, corners, on, &r);  // 2 is kept: quad 2 fits it
  std::vector<std::pair<int, int>> want = before.labels;
  want.erase(want.begin() + 5);
  EXPECT_EQ(r.labels, want);
  EXPECT_EQ(r.counts.misaligned_dropped, 1);

  LabelingResult two = before;
  two.quads.pop_back();  // without quad 2, no quad fits detection 2
  DropMisalignedLabels(img, corners, on, &two);
  want.erase(want.begin() + 2);
  EXPECT_EQ(two.labels, want);
  EXPECT_EQ(two.counts.misaligned_dropped, 2);

  on.max_axis_deg = 45;  // looser than the turn: nothing dropped
  LabelingResult loose = before;
  DropMisalignedLabels(img, corners, on, &loose);
  EXPECT_EQ(loose.labels, before.labels);
}

}  // namespace
}  // namespace suitcap
