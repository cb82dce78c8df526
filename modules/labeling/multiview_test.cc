#include "labeling/multiview.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>

#include "camera/testing.h"
#include "labeling/testing.h"

namespace suitcap {
namespace {

using test_util::GridSuit;  // five code squares; no black square has four white edges

using test_util::GridPoints;  // the grid on the plane z = 0, 24 mm squares, triangulated from cameras 0 and 1

Rig MakeRig() {
  return test_util::GridRig();
}  // cameras 0-2 in front of the grid (z < 0), camera 3 behind it

// Detections at every point's projection into `camera`, 0.1 px off, plus a stray one.
std::vector<Corner> Detections(const Rig& rig, int camera, const std::vector<Point3>& pts) {
  return test_util::GridDetections(rig, camera, pts);
}

TEST(Multiview, LabelsTheDetectionsAtThePointsProjectionsWhereTheGridAgrees) {
  const Rig rig = MakeRig();
  const Suit suit = GridSuit();
  const auto pts = GridPoints();
  const auto det = Detections(rig, 2, pts);
  std::vector<ViewLabels> views(1);
  views[0].camera = 2;
  views[0].corners = &det;
  views[0].labels = {{5, 5}};  // camera 2 read one corner itself
  MultiviewOptions opt;
  opt.enabled = true;
  const MultiviewCounts c = CheckLabelsAcrossViews(rig, GridNeighbours(suit), pts, opt, &views);
  EXPECT_EQ(c.added, 15);
  EXPECT_EQ(c.dropped_far + c.dropped_rejected + c.dropped_contradicted + c.dropped_unverified, 0);
  ASSERT_EQ(views[0].labels.size(), 16u);
  for (int i = 0; i < 16; ++i) EXPECT_EQ(views[0].labels[i], std::make_pair(i, i));
}

TEST(Multiview, AddsNothingWhereTheSurfaceFacesAwayOrTheNeighboursAreMissing) {
  const Rig rig = MakeRig();
  const Suit suit = GridSuit();
  const auto pts = GridPoints();
  MultiviewOptions opt;
  opt.enabled = true;
  // Camera 3 sees the plane from behind: its detections at the projections are not the suit's corners.
  {
    const auto det = Detections(rig, 3, pts);
    std::vector<ViewLabels> views(1);
    views[0].camera = 3;
    views[0].corners = &det;
    EXPECT_EQ(CheckLabelsAcrossViews(rig, GridNeighbours(suit), pts, opt, &views).added, 0);
    opt.min_cos = -1;  // off: the same views label
    EXPECT_EQ(CheckLabelsAcrossViews(rig, GridNeighbours(suit), pts, opt, &views).added, 16);
    opt.min_cos = 0.2;
  }
  // One detection alone at a projection: no neighbour confirms it.
  {
    auto det = Detections(rig, 2, pts);
    det = {det[5], det[16]};
    std::vector<ViewLabels> views(1);
    views[0].camera = 2;
    views[0].corners = &det;
    EXPECT_EQ(CheckLabelsAcrossViews(rig, GridNeighbours(suit), pts, opt, &views).added, 0);
    opt.min_neighbours = 0;
    EXPECT_EQ(CheckLabelsAcrossViews(rig, GridNeighbours(suit), pts, opt, &views).added, 1);
    opt.min_neighbours = 2;
  }
  // The detections shifted by 1.5 px: more than max_px from every projection.
  {
    auto det = Detections(rig, 2, pts);
    for (Corner& d : det) d.x += 1.5;
    std::vector<ViewLabels> views(1);
    views[0].camera = 2;
    views[0].corners = &det;
    EXPECT_EQ(CheckLabelsAcrossViews(rig, GridNeighbours(suit), pts, opt, &views).added, 0);
  }
}

TEST(Multiview, AddsNothingInsideTheStudiosBorderMargin) {
  const Suit suit = GridSuit();
  const auto pts = GridPoints();
  const Rig base = MakeRig();
  Eigen::Vector2d u0;
  ASSERT_TRUE(base[2].Project(pts[0].xyz_mm, &u0));
  for (const double x0 : {2.9, 3.1}) {
    // Camera 2 moved on its sensor so that corner 0 projects at x = x0 (the studio hides corners below 3).
    std::vector<Camera> cams = base.cameras();
    cams[2] = Camera::FromParameters("cam2", "LENSMODEL_PINHOLE", {2000, 2000, 639.5 - (u0.x() - x0), 479.5},
                                     base[2].rt_cam_from_world(), 1280, 960);
    const Rig rig(std::move(cams));
    const auto det = Detections(rig, 2, pts);
    EXPECT_NEAR(det[0].x, x0 + 0.1, 1e-6);
    std::vector<ViewLabels> views(1);
    views[0].camera = 2;
    views[0].corners = &det;
    MultiviewOptions opt;
    opt.enabled = true;
    CheckLabelsAcrossViews(rig, GridNeighbours(suit), pts, opt, &views);
    const bool has0 = !views[0].labels.empty() && views[0].labels.front() == std::make_pair(0, 0);
    EXPECT_EQ(has0, x0 > 3) << x0;
    // Below the margin corner 0 is not labeled, nor are 1 and 4: their other grid neighbour (5) alone
    // supports them.
    EXPECT_EQ(views[0].labels.size(), x0 > 3 ? 16u : 13u) << x0;
  }
}

TEST(Multiview, DropsLabelsTheOtherViewsContradict) {
  const Rig rig = MakeRig();
  const Suit suit = GridSuit();
  auto pts = GridPoints();
  pts[3].cameras = {0};
  pts[3].rejected_cameras = {2};  // the triangulator found camera 2's corner 3 an outlier
  pts.erase(pts.begin() + 9);     // id 9: claimed by two views, no point
  pts.erase(pts.begin() + 11);    // id 12: claimed by camera 2 alone
  const auto det = Detections(rig, 2, GridPoints());
  const auto det1 = Detections(rig, 1, GridPoints());
  std::vector<ViewLabels> views(2);
  views[0].camera = 2;
  views[0].corners = &det;
  views[0].labels = {{3, 3}, {5, 6}, {9, 9}, {12, 12}, {0, 0}};
  views[1].camera = 1;
  views[1].corners = &det1;
  views[1].labels = {{9, 9}};
  MultiviewOptions opt;
  opt.enabled = true;
  opt.min_neighbours = 5 - 1;  // no additions in this test
  opt.max_px = 1e-9;
  auto v = views;
  MultiviewCounts c = CheckLabelsAcrossViews(rig, GridNeighbours(suit), pts, opt, &v);
  EXPECT_EQ(c.dropped_rejected, 1);      // (3, 3)
  EXPECT_EQ(c.dropped_far, 1);           // (5, 6): detection 5 is 24 mm from corner 6
  EXPECT_EQ(c.dropped_contradicted, 2);  // (9, 9) in both views
  EXPECT_EQ(c.dropped_unverified, 0);
  EXPECT_EQ(v[0].labels, (std::vector<std::pair<int, int>>{{0, 0}, {12, 12}}));
  EXPECT_TRUE(v[1].labels.empty());
  opt.drop_unverified = true;
  v = views;
  c = CheckLabelsAcrossViews(rig, GridNeighbours(suit), pts, opt, &v);
  EXPECT_EQ(c.dropped_unverified, 1);  // (12, 12)
  EXPECT_EQ(v[0].labels, (std::vector<std::pair<int, int>>{{0, 0}}));
  // After a second triangulation: the labels of the cameras a point rejected go.
  EXPECT_EQ(DropRejectedLabels(pts, &views), 1);
  EXPECT_EQ(views[0].labels.front(), std::make_pair(5, 6));
}

TEST(Multiview, OverrulesALoneLabelWhereAPointOfAnotherIdIsSeen) {
  const Rig rig = MakeRig();
  const Suit suit = GridSuit();
  auto pts = GridPoints();
  pts.erase(pts.begin() + 12);  // id 12: no point; camera 2 alone claims it
  const auto det = Detections(rig, 2, GridPoints());
  std::vector<ViewLabels> views(1);
  views[0].camera = 2;
  views[0].corners = &det;
  // Camera 2 misread: it put id 12 on detection 6, where point 6 projects; the stray detection 16 and
  // detection 12 (no point there) keep their lone labels.
  views[0].labels = {{6, 12}, {16, 13}, {12, 14}};
  pts.erase(pts.begin() + 12, pts.begin() + 14);  // ids 13, 14 have no point either
  MultiviewOptions opt;
  opt.enabled = true;
  auto v = views;
  MultiviewCounts c = CheckLabelsAcrossViews(rig, GridNeighbours(suit), pts, opt, &v);
  EXPECT_EQ(c.dropped_overruled, 1);
  EXPECT_EQ(c.dropped_far + c.dropped_contradicted + c.dropped_unverified, 0);
  EXPECT_TRUE(std::count(v[0].labels.begin(), v[0].labels.end(), std::make_pair(6, 6)));  // the point's id
  EXPECT_TRUE(std::count(v[0].labels.begin(), v[0].labels.end(), std::make_pair(16, 13)));
  EXPECT_TRUE(std::count(v[0].labels.begin(), v[0].labels.end(), std::make_pair(12, 14)));
  EXPECT_FALSE(std::count(v[0].labels.begin(), v[0].labels.end(), std::make_pair(6, 12)));
  // Where the point is not seen (here: the surface must face camera 2 more squarely than it does, cos 0.965),
  // the lone label stays.
  opt.min_cos = 0.99;
  v = views;
  c = CheckLabelsAcrossViews(rig, GridNeighbours(suit), pts, opt, &v);
  EXPECT_EQ(c.dropped_overruled, 0);
  EXPECT_TRUE(std::count(v[0].labels.begin(), v[0].labels.end(), std::make_pair(6, 12)));
  // overrule: false keeps it as before.
  opt.min_cos = 0.2;
  opt.overrule = false;
  v = views;
  c = CheckLabelsAcrossViews(rig, GridNeighbours(suit), pts, opt, &v);
  EXPECT_EQ(c.dropped_overruled, 0);
  EXPECT_TRUE(std::count(v[0].labels.begin(), v[0].labels.end(), std::make_pair(6, 12)));
  EXPECT_FALSE(std::count(v[0].labels.begin(), v[0].labels.end(), std::make_pair(6, 6)));
}

TEST(Multiview, APointNearerTheCameraHidesTheLabelsBehindIt) {
  const Rig rig = MakeRig();
  const Suit suit = GridSuit();
  const auto grid = GridPoints();
  const auto det = Detections(rig, 2, grid);
  // Corner 15 (its neighbours 11 and 14 not triangulated) floats 100 mm in front of corner 5, on camera 2's
  // ray.
  std::vector<Point3> pts;
  for (const Point3& p : grid)
    if (p.corner_id != 11 && p.corner_id != 14) pts.push_back(p);
  const Eigen::Vector3d c2 = rig[2].CenterInWorld();
  pts.back().xyz_mm = grid[5].xyz_mm + 100.0 * (c2 - grid[5].xyz_mm).normalized();
  std::vector<ViewLabels> views(1);
  views[0].camera = 2;
  views[0].corners = &det;
  views[0].labels = {{5, 5}};
  MultiviewOptions opt;
  opt.enabled = true;
  const MultiviewCounts c = CheckLabelsAcrossViews(rig, GridNeighbours(suit), pts, opt, &views);
  EXPECT_EQ(c.dropped_occluded, 1);
  EXPECT_EQ(c.added, 12);  // 0-4, 6-10, 12, 13: not 5 (hidden), 11 and 14 (no point) or 15 (no neighbours)
  for (const auto& [d, id] : views[0].labels) {
    EXPECT_NE(d, 5);
    EXPECT_EQ(d, id);
  }
  opt.occluder_mm = 200;  // a surface 100 mm nearer no longer counts as one
  views[0].labels = {{5, 5}};
  EXPECT_EQ(CheckLabelsAcrossViews(rig, GridNeighbours(suit), pts, opt, &views).dropped_occluded, 0);
}

TEST(Multiview, SquareCompletionInThreeDimensionsFindsACornerNoCameraLabeled) {
  const Rig rig = MakeRig();
  const Suit suit = GridSuit();
  const auto grid = GridPoints();
  std::vector<Point3> pts;
  for (const Point3& p : grid)
    if (p.corner_id != 5) pts.push_back(p);
  std::vector<std::vector<Corner>> det(3);
  std::vector<ViewLabels> views(3);
  for (int c = 0; c < 3; ++c) {
    det[c] = Detections(rig, c, grid);
    views[c].camera = c;
    views[c].corners = &det[c];
    for (int id = 0; id < 16; ++id)
      if (id != 5) views[c].labels.emplace_back(id, id);
  }
  det[2].push_back({det[2][5].x + 3, det[2][5].y, 0.9});  // camera 2: a second detection close to corner 5
  MultiviewOptions opt;
  opt.enabled = true;
  opt.complete_rounds = 1;
  const CompletionProposals prop = ProposeCompletedCorners(rig, suit, pts, views, opt);
  ASSERT_EQ(prop.predicted.size(), 1u);
  EXPECT_LT((prop.predicted.at(5) - grid[5].xyz_mm).norm(), 1e-9);  // the grid is flat: exact
  EXPECT_NEAR(prop.side_mm.at(5), 24, 1e-9);
  ASSERT_EQ(prop.observations.size(), 2u);  // cameras 0 and 1; camera 2's corner is not alone
  for (size_t k = 0; k < 2; ++k) {
    EXPECT_EQ(prop.observations[k].corner_id, 5);
    EXPECT_EQ(prop.view_det[k], std::make_pair(static_cast<int>(k), 5));
  }
  // What a triangulator returns for them: accepted, then rejected when off the prediction or the rays.
  Point3 p5 = grid[5];
  p5.xyz_mm.z() += 1.0;
  p5.mean_reproj_px = 0.2;
  auto points = pts;
  auto v = views;
  MultiviewCounts counts;
  EXPECT_EQ(AcceptCompletedCorners(prop, {p5}, opt, &points, &v, &counts), 2);
  EXPECT_EQ(counts.completed_points, 1);
  EXPECT_EQ(points.size(), 16u);
  EXPECT_TRUE(std::binary_search(v[0].labels.begin(), v[0].labels.end(), std::make_pair(5, 5)));
  EXPECT_TRUE(std::binary_search(v[1].labels.begin(), v[1].labels.end(), std::make_pair(5, 5)));
  EXPECT_EQ(v[2].labels.size(), 15u);
  Point3 far = p5;
  far.xyz_mm.z() += 7.0;  // 8 mm from the prediction: more than 0.25 of the 24 mm side
  Point3 blurred = p5;
  blurred.mean_reproj_px = 0.8;
  Point3 lone = p5;
  lone.cameras = {0};
  for (const Point3& bad : {far, blurred, lone}) {
    points = pts;
    v = views;
    EXPECT_EQ(AcceptCompletedCorners(prop, {bad}, opt, &points, &v, &counts), 0);
    EXPECT_EQ(points.size(), 15u);
  }
  // Seen from behind, the square adds no candidate.
  std::vector<ViewLabels> back(2);
  std::vector<Corner> det3 = Detections(rig, 3, grid);
  back[0] = views[0];
  back[1].camera = 3;
  back[1].corners = &det3;
  EXPECT_TRUE(ProposeCompletedCorners(rig, suit, pts, back, opt).observations.empty());
}

TEST(Multiview, GridNeighboursShareAnEdgeOfASquare) {
  const auto nb = GridNeighbours(GridSuit());
  EXPECT_EQ(nb[0], (std::vector<CornerId>{1, 4}));
  EXPECT_EQ(nb[5], (std::vector<CornerId>{1, 4, 6, 9}));
  EXPECT_EQ(nb[6], (std::vector<CornerId>{2, 5, 7, 10}));
}

TEST(Multiview, OptionsAreChecked) {
  std::string err;
  MultiviewOptions o;
  EXPECT_TRUE(o.Check(&err));
  o.max_px = 0;
  EXPECT_FALSE(o.Check(&err));
  EXPECT_NE(err.find("max_px"), std::string::npos);
  o = MultiviewOptions();
  o.min_neighbours = 5;
  EXPECT_FALSE(o.Check(&err));
  EXPECT_NE(err.find("min_neighbours"), std::string::npos);
  o = MultiviewOptions();
  o.min_cos = std::nan("");
  EXPECT_FALSE(o.Check(&err));
  EXPECT_NE(err.find("min_cos"), std::string::npos);
  o = MultiviewOptions();
  o.max_axis_deg = 91;
  EXPECT_FALSE(o.Check(&err));
  EXPECT_NE(err.find("max_axis_deg"), std::string::npos);
}

TEST(Multiview, WhiteSquareSidesListEachCodeSquaresNeighboursAtACorner) {
  const auto sides = WhiteSquareSides(GridSuit());
  ASSERT_EQ(sides.size(), 16u);
  // Corner 5 is AB's bottom-right ([0, 1, 5, 4]) and EF's top-left ([5, 6, 10, 9]).
  ASSERT_EQ(sides[5].size(), 2u);
  EXPECT_EQ(sides[5][0], (std::array<CornerId, 2>{4, 1}));
  EXPECT_EQ(sides[5][1], (std::array<CornerId, 2>{6, 9}));
  EXPECT_EQ(sides[0].size(), 1u);
}

TEST(Multiview, MaxAxisDegDropsLabelsWhoseDetectionTurnsAwayFromTheirWhiteSquares) {
  const Rig rig = MakeRig();
  const Suit suit = GridSuit();
  std::vector<Point3> pts = GridPoints();
  const auto det = Detections(rig, 2, pts);
  pts.erase(pts.begin());  // corner 0 has no point: corner 1's only white square (AB) cannot be tested
  const auto sides = WhiteSquareSides(suit);
  // Each detection's axis: the bisector of its first white square's projected sides, as CornerAxis finds
  // it at an X-junction.
  std::vector<float> axes(det.size(), 0.0f);
  const auto at = [&](int id) {
    Eigen::Vector2d q;
    EXPECT_TRUE(rig[2].Project(GridPoints()[id].xyz_mm, &q));
    return q;
  };
  for (int id = 0; id < 16; ++id) {
    if (sides[id].empty()) continue;
    const Eigen::Vector2d u = (at(sides[id][0][0]) - at(id)).normalized(),
                          w = (at(sides[id][0][1]) - at(id)).normalized();
    axes[id] = static_cast<float>(std::atan2(u.y() + w.y(), u.x() + w.x()));
  }
  const float turn = static_cast<float>(40 * 3.14159265358979323846 / 180);
  axes[5] += turn;                                    // another surface's junction at 5's projection
  axes[6] = std::numeric_limits<float>::quiet_NaN();  // no saddle at all
  axes[1] += turn;                                    // untestable: kept
  std::vector<ViewLabels> views(1);
  views[0].camera = 2;
  views[0].corners = &det;
  for (int id = 0; id < 16; ++id) views[0].labels.emplace_back(id, id);
  const auto before = views[0].labels;

  EXPECT_EQ(DropMisalignedViewLabels(rig, sides, pts, 0, &views), 0);   // off
  EXPECT_EQ(DropMisalignedViewLabels(rig, sides, pts, 12, &views), 0);  // no axes: nothing known
  EXPECT_EQ(views[0].labels, before);

  views[0].axes = &axes;
  EXPECT_EQ(DropMisalignedViewLabels(rig, sides, pts, 12, &views), 2);
  auto want = before;
  want.erase(want.begin() + 6);
  want.erase(want.begin() + 5);
  EXPECT_EQ(views[0].labels, want);  // 0 (no point) and 1 (untestable) stay

  views[0].labels = before;
  EXPECT_EQ(DropMisalignedViewLabels(rig, sides, pts, 45, &views), 1);  // 40 degrees fit; NaN never does
}

}  // namespace
}  // namespace suitcap
