// Unit tests of corner labeling (paper §3.2 "Corner labeling") on a tiny
// suit of two diagonal white squares sharing one corner: labels per
// orientation, the redundancy check, and each way a conflict is dropped.
#include "labeling/labeling.h"

#include <gtest/gtest.h>

#include <string>
#include <utility>
#include <vector>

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

TEST(LabelingOptions, CheckAndBinder) {
  std::string error;
  EXPECT_TRUE(LabelingOptions().Check(&error));
  LabelingOptions bad;
  bad.min_confidence = 1.5;
  EXPECT_FALSE(bad.Check(&error));
  EXPECT_NE(error.find("'min_confidence'"), std::string::npos) << error;
  bad.min_confidence = -0.1;
  EXPECT_FALSE(bad.Check(&error));
  // The binder exposes both options with their defaults (parsing through it
  // is tested with the config, modules/pipeline/config_test.cc).
  const std::vector<OptionDesc> d = LabelingOptions::Binder().Describe();
  ASSERT_EQ(d.size(), 2u);
  EXPECT_EQ(d[0].name, "min_confidence");
  EXPECT_EQ(d[0].type, OptionType::kDouble);
  EXPECT_EQ(d[0].default_value, "0");
  EXPECT_EQ(d[1].name, "require_two_quads");
  EXPECT_EQ(d[1].type, OptionType::kBool);
  EXPECT_EQ(d[1].default_value, "false");
}

}  // namespace
}  // namespace suitcap
