#include "labeling/crossread.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <utility>
#include <vector>

#include "labeling/testing.h"

namespace suitcap {
namespace {

using test_util::GridSuit;  // a 4 x 4 grid of corners, five code squares; EF is corners 5, 6, 10, 9

// The grid seen by all four cameras of GridRig (camera 3 from behind); detection i is corner i, 0.1 px off.
struct Frame {
  Rig rig = test_util::GridRig();
  Suit suit = GridSuit();
  std::vector<std::vector<Corner>> det;
  std::vector<ViewLabels> views;
  std::vector<ViewQuads> quads;
  std::vector<Point3> points;  // the frame's points: every corner but EF's (no camera labeled those)
  Frame() {
    const auto pts = test_util::GridPoints();
    for (const Point3& p : pts)
      if (p.corner_id != 5 && p.corner_id != 6 && p.corner_id != 9 && p.corner_id != 10) points.push_back(p);
    det.resize(4);
    for (int k = 0; k < 4; ++k) det[k] = test_util::GridDetections(rig, k, pts);
    for (int k = 0; k < 4; ++k) views.push_back({k, &det[k], {}});
    quads.resize(4);
  }
  void Unsure(int view, const std::string& code, std::array<int, 4> corners) {
    AcceptedQuad q;
    q.code = code;
    q.corners = corners;
    q.confidence = 0.5;
    quads[view].unsure.push_back(q);
  }
  // A read that labeled the code's corners in its image.
  void Read(int view, const std::string& code, std::array<int, 4> corners) {
    AcceptedQuad q;
    q.code = code;
    q.corners = corners;
    q.confidence = 0.99;
    quads[view].read.push_back(q);
    for (int i = 0; i < 4; ++i) views[view].labels.emplace_back(corners[i], suit.Label(code, i));
    std::sort(views[view].labels.begin(), views[view].labels.end());
  }
  CrossReadCounts Run(bool unread = false, double max_px = 0.5, int min_support = 1) {
    CrossReadOptions o;
    o.max_px = max_px;
    o.unread = unread;
    o.min_support = min_support;
    return ReadAcrossViews(rig, suit, GridNeighbours(suit), points, quads, o, &views);
  }
};

const std::array<int, 4> kEF = {5, 6, 10, 9};
const std::array<int, 4> kAB = {0, 1, 5, 4};

std::vector<std::pair<int, int>> EFLabels() { return {{5, 5}, {6, 6}, {9, 9}, {10, 10}}; }

TEST(CrossRead, TwoUnsureReadsOfOneSquareLabelIt) {
  Frame f;
  f.Unsure(0, "EF", kEF);
  f.Unsure(2, "EF", kEF);
  const CrossReadCounts c = f.Run();
  EXPECT_EQ(c.codes, 1);
  EXPECT_EQ(c.labels, 8);
  EXPECT_EQ(f.views[0].labels, EFLabels());
  EXPECT_EQ(f.views[2].labels, EFLabels());
  EXPECT_TRUE(f.views[1].labels.empty());
}

TEST(CrossRead, AnUnsureReadConfirmedByALabeledReadElsewhere) {
  Frame f;
  f.Read(0, "EF", kEF);
  f.Unsure(1, "EF", kEF);
  const CrossReadCounts c = f.Run();
  EXPECT_EQ(c.codes, 1);
  EXPECT_EQ(c.labels, 4);  // camera 0 had them already
  EXPECT_EQ(f.views[1].labels, EFLabels());
}

TEST(CrossRead, ReadsOfTwoDifferentSquaresLabelNothing) {
  Frame f;
  f.Unsure(0, "EF", kEF);
  f.Unsure(1, "EF", kAB);  // a misread of AB's square
  const CrossReadCounts c = f.Run();
  EXPECT_EQ(c.codes, 0);
  EXPECT_EQ(c.labels, 0);
  for (const ViewLabels& v : f.views) EXPECT_TRUE(v.labels.empty());
}

TEST(CrossRead, OneMisreadInTwoCamerasIsRefusedByThePoints) {
  // Both cameras read AB's square as EF (a glyph style misread alike from every side): the reads agree, but
  // AB's corners have points of their own there, and EF's grid neighbours are not a side away.
  Frame f;
  f.Unsure(0, "EF", kAB);
  f.Unsure(1, "EF", kAB);
  const CrossReadCounts c = f.Run();
  EXPECT_EQ(c.codes, 0);
  EXPECT_EQ(c.unfit, 1);
  for (const ViewLabels& v : f.views) EXPECT_TRUE(v.labels.empty());
}

TEST(CrossRead, ASquareWithoutPointsAroundItNeedsMinSupportZero) {
  Frame f;
  f.points.clear();
  f.Unsure(0, "EF", kEF);
  f.Unsure(1, "EF", kEF);
  EXPECT_EQ(f.Run().unfit, 1);
  for (const ViewLabels& v : f.views) EXPECT_TRUE(v.labels.empty());
  EXPECT_EQ(f.Run(false, 0.5, 0).codes, 1);
  EXPECT_EQ(f.views[0].labels, EFLabels());
}

TEST(CrossRead, TheIdsPointsElsewhereRefuseTheRead) {
  Frame f;
  Point3 p = test_util::GridPoints()[5];
  p.xyz_mm.x() += 30;  // corner 5 already triangulated 30 mm away from where the reads put it
  f.points.push_back(p);
  f.Unsure(0, "EF", kEF);
  f.Unsure(1, "EF", kEF);
  EXPECT_EQ(f.Run().unfit, 1);
  for (const ViewLabels& v : f.views) EXPECT_TRUE(v.labels.empty());
}

TEST(CrossRead, TheSameSquareTurnedIsNotTheSameRead) {
  Frame f;
  f.Unsure(0, "EF", kEF);
  f.Unsure(1, "EF", {6, 10, 9, 5});  // read a quarter turn off
  EXPECT_EQ(f.Run().codes, 0);
  for (const ViewLabels& v : f.views) EXPECT_TRUE(v.labels.empty());
}

TEST(CrossRead, TwoSquaresConfirmedAsOneCodeLabelNothing) {
  Frame f;
  f.Unsure(0, "EF", kEF);
  f.Unsure(1, "EF", kEF);
  f.Unsure(2, "EF", kAB);
  f.Unsure(3, "EF", kAB);
  const CrossReadCounts c = f.Run();
  EXPECT_EQ(c.split, 1);
  EXPECT_EQ(c.labels, 0);
  for (const ViewLabels& v : f.views) EXPECT_TRUE(v.labels.empty());
}

TEST(CrossRead, ALabeledReadOutsideTheGroupLabelsNothing) {
  Frame f;
  f.Read(0, "EF", kAB);  // camera 0 labeled AB's square as EF
  f.Unsure(1, "EF", kEF);
  f.Unsure(2, "EF", kEF);
  const CrossReadCounts c = f.Run();
  EXPECT_EQ(c.split, 1);
  EXPECT_EQ(c.labels, 0);
  EXPECT_TRUE(f.views[1].labels.empty());
}

TEST(CrossRead, ACornerOffByMoreThanMaxPxBreaksTheMatch) {
  Frame f;
  f.det[1][10].y += 2.0;  // across the epipolar lines (cameras 0 and 1 stand side by side)
  f.Unsure(0, "EF", kEF);
  f.Unsure(1, "EF", kEF);
  EXPECT_EQ(f.Run().codes, 0);
  Frame g;
  g.det[1][10].y += 2.0;
  g.Unsure(0, "EF", kEF);
  g.Unsure(1, "EF", kEF);
  EXPECT_EQ(g.Run(false, 3.0).codes, 1);  // a looser bound takes it
}

TEST(CrossRead, LabelsThatContradictTheImageAreRefused) {
  Frame f;
  f.views[1].labels = {{5, 4}};  // camera 1 gave detection 5 another id
  f.Unsure(0, "EF", kEF);
  f.Unsure(1, "EF", kEF);
  const CrossReadCounts c = f.Run();
  EXPECT_EQ(c.codes, 1);
  EXPECT_EQ(c.refused, 1);
  EXPECT_EQ(f.views[0].labels, EFLabels());
  EXPECT_EQ(f.views[1].labels, (std::vector<std::pair<int, int>>{{5, 4}}));
}

TEST(CrossRead, TwoUnsureReadsOfACodeInOneImageAreLeftOut) {
  Frame f;
  f.Unsure(0, "EF", kEF);
  f.Unsure(1, "EF", kEF);
  f.Unsure(1, "EF", kAB);
  EXPECT_EQ(f.Run().codes, 0);
  for (const ViewLabels& v : f.views) EXPECT_TRUE(v.labels.empty());
}

TEST(CrossRead, AnUnreadSquareTakesTheCodeAnotherCameraReadInItsTurn) {
  Frame f;
  f.Read(0, "EF", kEF);
  f.Unsure(1, "", {10, 9, 5, 6});     // the rejector's turn: a half turn off the code's
  f.Unsure(1, "", kAB);               // another unread square
  EXPECT_EQ(f.Run(false).labels, 0);  // off by default
  const CrossReadCounts c = f.Run(true);
  EXPECT_EQ(c.unread, 1);
  EXPECT_EQ(c.labels, 4);
  EXPECT_EQ(f.views[1].labels, EFLabels());
  EXPECT_TRUE(f.views[2].labels.empty());
}

TEST(CrossRead, AnUnreadSquareMatchedTwiceIsLeftOut) {
  Frame f;
  f.Read(0, "EF", kEF);
  f.Unsure(1, "", kEF);
  f.Unsure(1, "", {6, 10, 9, 5});  // the same square twice (two candidates)
  EXPECT_EQ(f.Run(true).labels, 0);
  EXPECT_TRUE(f.views[1].labels.empty());
}

TEST(Relabel, AnUnsureReadNextToALabeledCornerLabelsItsCorners) {
  Frame f;
  f.views[0].labels = {{5, 5}};  // the multi-view check labeled corner 5 in camera 0
  f.Unsure(0, "EF", kEF);
  const RelabelCounts c = RelabelByTopology(f.suit, f.quads, 2, 0.25, &f.views);
  EXPECT_EQ(c.reads, 1);
  EXPECT_EQ(c.labels, 3);
  EXPECT_EQ(f.views[0].labels, EFLabels());
}

TEST(Relabel, AReadTheLabelsContradictLabelsNothing) {
  Frame f;
  f.views[0].labels = {
      {5, 4}};  // corner 5 of camera 0 holds id 4: EF's read there is wrong (or the label is)
  f.Unsure(0, "EF", kEF);
  const RelabelCounts c = RelabelByTopology(f.suit, f.quads, 2, 0.25, &f.views);
  EXPECT_EQ(c.labels, 0);
  EXPECT_EQ(f.views[0].labels, (std::vector<std::pair<int, int>>{{5, 4}}));
}

TEST(Relabel, AnUnreadSquareNamedByItsLabeledCornersInItsTurn) {
  Frame f;
  f.views[1].labels = {{5, 5}, {6, 6}};
  f.Unsure(1, "", {10, 9, 5, 6});  // the rejector's turn, a half turn off the code's
  const RelabelCounts c = RelabelByTopology(f.suit, f.quads, 2, 0.25, &f.views);
  EXPECT_EQ(c.squares, 1);
  EXPECT_EQ(f.views[1].labels, EFLabels());
  // One labeled corner names EF and AB alike (corner 5 is in both), unless the labels contradict one of them.
  Frame g;
  g.views[1].labels = {{5, 5}};
  g.Unsure(1, "", {10, 9, 5, 6});
  EXPECT_EQ(RelabelByTopology(g.suit, g.quads, 1, 0.25, &g.views).labels, 0);
  g.views[1].labels = {{0, 0}, {5, 5}};  // AB's corner 0 is elsewhere: the square is EF
  EXPECT_EQ(RelabelByTopology(g.suit, g.quads, 2, 0.25, &g.views).labels, 0);  // one corner is not two
  EXPECT_EQ(RelabelByTopology(g.suit, g.quads, 1, 0.25, &g.views).labels, 3);
  EXPECT_EQ(g.views[1].labels, (std::vector<std::pair<int, int>>{{0, 0}, {5, 5}, {6, 6}, {9, 9}, {10, 10}}));
}

TEST(Relabel, LabelsSpreadRoundByRound) {
  Frame f;
  f.views[0].labels = {{5, 5}};
  f.Unsure(0, "", {10, 11, 15, 14});  // DC, unread: its corner 10 is labeled only once EF is
  f.Unsure(0, "EF", kEF);
  const RelabelCounts c = RelabelByTopology(f.suit, f.quads, 1, 0.25, &f.views);
  EXPECT_EQ(c.reads, 1);
  EXPECT_EQ(c.squares, 1);
  EXPECT_EQ(c.labels, 6);
  EXPECT_EQ(f.views[0].labels.size(), 7u);
}

TEST(Relabel, SkewedQuadsAreLeftOut) {
  for (const double max_skew : {0.25, 0.0}) {
    Frame f;
    f.det[0][10].x += 15;  // far from a parallelogram
    f.views[0].labels = {{5, 5}};
    f.Unsure(0, "EF", kEF);
    EXPECT_EQ(RelabelByTopology(f.suit, f.quads, 2, max_skew, &f.views).labels, max_skew > 0 ? 0 : 3);
  }
}

TEST(CrossRead, OptionsAreChecked) {
  MultiviewOptions o;
  std::string error;
  o.read_max_px = 0;
  EXPECT_FALSE(o.Check(&error));
  EXPECT_NE(error.find("read_max_px"), std::string::npos);
  o = MultiviewOptions();
  o.relabel_min_support = 0;
  EXPECT_FALSE(o.Check(&error));
  EXPECT_NE(error.find("relabel_min_support"), std::string::npos);
  o = MultiviewOptions();
  o.read_min_support = -1;
  EXPECT_FALSE(o.Check(&error));
  EXPECT_NE(error.find("read_min_support"), std::string::npos);
  o = MultiviewOptions();
  o.read_unread = true;
  EXPECT_FALSE(o.Check(&error));
  EXPECT_NE(error.find("read_across"), std::string::npos);
  o.read_across = true;
  EXPECT_TRUE(o.Check(&error));
}

}  // namespace
}  // namespace suitcap
