#include "labeling/temporal.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <set>

#include "camera/testing.h"
#include "labeling/testing.h"

namespace suitcap {
namespace {

using test_util::GridSuit;  // a 4 x 4 grid of corners, five code squares

Rig MakeRig() {
  return test_util::GridRig();
}  // cameras 0-2 in front of the grid (z < 0), camera 3 behind it

// The grid (24 mm squares) in the source frame: on the plane z = 0, seen by cameras 0 and 1.
std::vector<Point3> SourcePoints() { return test_util::GridPoints(); }

// The motion from the source frame to this one: turned 6 degrees about y, moved 12 mm.
Eigen::Vector3d Move(const Eigen::Vector3d& x) {
  return Eigen::AngleAxisd(6 * M_PI / 180, Eigen::Vector3d::UnitY()) * x + Eigen::Vector3d(8, -5, 7);
}

std::vector<Point3> Moved(const std::vector<Point3>& src) {
  std::vector<Point3> out = src;
  for (Point3& p : out) p.xyz_mm = Move(p.xyz_mm);
  return out;
}

// Detections at the projections into `camera` (0.1 px off), plus a stray one.
std::vector<Corner> Detections(const Rig& rig, int camera, const std::vector<Point3>& pts) {
  return test_util::GridDetections(rig, camera, pts);
}

// This frame: the moved grid without corners 5 and 6 (no camera labeled them), seen by `cameras`.
struct Frame {
  std::vector<Point3> truth, points;
  std::vector<std::vector<Corner>> det;
  std::vector<ViewLabels> views;
};

Frame MakeFrame(const Rig& rig, const std::vector<int>& cameras) {
  Frame f;
  f.truth = Moved(SourcePoints());
  for (const Point3& p : f.truth)
    if (p.corner_id != 5 && p.corner_id != 6) f.points.push_back(p);
  f.det.resize(cameras.size());
  f.views.resize(cameras.size());
  for (size_t k = 0; k < cameras.size(); ++k) {
    f.det[k] = Detections(rig, cameras[k], f.truth);
    f.views[k].camera = cameras[k];
    f.views[k].corners = &f.det[k];
    for (int id = 0; id < 16; ++id)
      if (id != 5 && id != 6) f.views[k].labels.emplace_back(id, id);
  }
  return f;
}

TEST(Temporal, PredictsTheCornersANeighbouringFrameHasByTheirNeighboursMotion) {
  const Rig rig = MakeRig();
  const auto nb = GridNeighbours(GridSuit());
  Frame f = MakeFrame(rig, {0, 1, 2});
  const auto src = SourcePoints();
  TemporalOptions opt;
  MultiviewOptions mv;
  TemporalCounts counts;
  const CompletionProposals prop =
      ProposeFromOtherFrames(rig, nb, {&src}, f.points, f.views, opt, mv, &counts);
  ASSERT_EQ(prop.predicted.size(), 2u);
  EXPECT_LT((prop.predicted.at(5) - f.truth[5].xyz_mm).norm(), 1e-6);  // a rigid motion is recovered exactly
  EXPECT_LT((prop.predicted.at(6) - f.truth[6].xyz_mm).norm(), 1e-6);
  EXPECT_EQ(prop.max_error_mm.at(5), opt.max_error_mm);
  EXPECT_EQ(counts.predicted, 2);
  EXPECT_EQ(counts.proposed, 2);
  ASSERT_EQ(prop.observations.size(), 6u);  // both corners in all three cameras, at their own detections
  for (size_t k = 0; k < prop.observations.size(); ++k)
    EXPECT_EQ(prop.view_det[k].second, prop.observations[k].corner_id);

  // What a triangulator returns for them: both accepted, each labels three cameras.
  std::vector<Point3> tri = {f.truth[5], f.truth[6]};
  for (Point3& p : tri) {
    p.cameras = {0, 1, 2};
    p.residuals_px = {0.1, 0.1, 0.1};
    p.mean_reproj_px = 0.1;
  }
  auto points = f.points;
  auto views = f.views;
  int added_points = 0;
  EXPECT_EQ(AcceptProposedPoints(prop, tri, opt.max_px, &points, &views, &added_points), 6);
  EXPECT_EQ(added_points, 2);
  EXPECT_EQ(points.size(), 16u);
  for (const ViewLabels& v : views) {
    EXPECT_TRUE(std::binary_search(v.labels.begin(), v.labels.end(), std::make_pair(5, 5)));
    EXPECT_TRUE(std::binary_search(v.labels.begin(), v.labels.end(), std::make_pair(6, 6)));
  }
  // Off the prediction, or off the rays: nothing.
  Point3 far = tri[0];
  far.xyz_mm.z() += opt.max_error_mm + 1;
  Point3 blurred = tri[0];
  blurred.mean_reproj_px = opt.max_px + 0.1;
  Point3 lone = tri[0];
  lone.cameras = {0};
  for (const Point3& bad : {far, blurred, lone}) {
    points = f.points;
    views = f.views;
    EXPECT_EQ(AcceptProposedPoints(prop, {bad}, opt.max_px, &points, &views, &added_points), 0);
    EXPECT_EQ(added_points, 0);
    EXPECT_EQ(points.size(), 14u);
  }
}

TEST(Temporal, TheNearestSourceFramePredictsFirst) {
  const Rig rig = MakeRig();
  const auto nb = GridNeighbours(GridSuit());
  Frame f = MakeFrame(rig, {0, 1});
  const auto near = SourcePoints();
  std::vector<Point3> far = near;  // a farther frame where corner 6 lay 30 mm from its place in the grid
  far[6].xyz_mm.x() += 30;
  TemporalOptions opt;
  MultiviewOptions mv;
  TemporalCounts counts;
  const auto prop = ProposeFromOtherFrames(rig, nb, {&near, &far}, f.points, f.views, opt, mv, &counts);
  ASSERT_EQ(prop.predicted.size(), 2u);
  EXPECT_EQ(counts.proposed, 2);
  EXPECT_LT((prop.predicted.at(6) - f.truth[6].xyz_mm).norm(), 1e-6);
  // Alone, the farther frame predicts corner 6 where no detection is.
  counts = TemporalCounts();
  const auto alone = ProposeFromOtherFrames(rig, nb, {&far}, f.points, f.views, opt, mv, &counts);
  EXPECT_EQ(counts.predicted, 2);
  EXPECT_EQ(alone.predicted.count(5), 1u);
  EXPECT_EQ(alone.predicted.count(6), 0u);
}

TEST(Temporal, NoPredictionWhereTheNeighbourhoodIsThinOrDidNotMoveRigidly) {
  const Rig rig = MakeRig();
  const auto nb = GridNeighbours(GridSuit());
  const auto src = SourcePoints();
  TemporalOptions opt;
  MultiviewOptions mv;
  {
    Frame f = MakeFrame(rig, {0, 1});
    for (size_t i = 0; i < f.points.size(); ++i)  // the neighbourhood deformed by ~5 mm (max_fit_mm 3)
      f.points[i].xyz_mm +=
          5.0 * Eigen::Vector3d(std::sin(3.0 * i), std::cos(5.0 * i), std::sin(7.0 * i + 1));
    TemporalCounts counts;
    EXPECT_TRUE(
        ProposeFromOtherFrames(rig, nb, {&src}, f.points, f.views, opt, mv, &counts).predicted.empty());
    EXPECT_EQ(counts.bad_fit, 2);
  }
  {
    Frame f = MakeFrame(rig, {0, 1});
    opt.radius_mm = 25;  // corner 5 has 3 support points within 25 mm (1, 4, 9), fewer than min_support
    TemporalCounts counts;
    EXPECT_TRUE(
        ProposeFromOtherFrames(rig, nb, {&src}, f.points, f.views, opt, mv, &counts).predicted.empty());
    EXPECT_EQ(counts.few_support, 2);
    opt.min_support = 3;
    counts = TemporalCounts();
    EXPECT_EQ(ProposeFromOtherFrames(rig, nb, {&src}, f.points, f.views, opt, mv, &counts).predicted.size(),
              2u);
  }
}

TEST(Temporal, CamerasThatCannotConfirmTheCornerOfferNoCandidate) {
  const Rig rig = MakeRig();
  const auto nb = GridNeighbours(GridSuit());
  const auto src = SourcePoints();
  TemporalOptions opt;
  MultiviewOptions mv;
  auto observed_by = [&](const CompletionProposals& prop, int id) {
    std::vector<int> cams;
    for (const Observation& o : prop.observations)
      if (o.corner_id == id) cams.push_back(o.camera);
    std::sort(cams.begin(), cams.end());
    return cams;
  };
  TemporalCounts counts;
  // Camera 3 sees the surface from behind.
  {
    Frame f = MakeFrame(rig, {0, 1, 3});
    const auto prop = ProposeFromOtherFrames(rig, nb, {&src}, f.points, f.views, opt, mv, &counts);
    EXPECT_EQ(observed_by(prop, 5), (std::vector<int>{0, 1}));
    mv.min_cos = -1;  // off: camera 3 too
    EXPECT_EQ(observed_by(ProposeFromOtherFrames(rig, nb, {&src}, f.points, f.views, opt, mv, &counts), 5),
              (std::vector<int>{0, 1, 3}));
    mv.min_cos = 0.2;
  }
  // Camera 2: a second detection 3 px from corner 5 (within isolation_px); corner 6 alone in the image.
  {
    Frame f = MakeFrame(rig, {0, 1, 2});
    f.det[2].push_back({f.det[2][5].x + 3, f.det[2][5].y, 0.9});
    const auto prop = ProposeFromOtherFrames(rig, nb, {&src}, f.points, f.views, opt, mv, &counts);
    EXPECT_EQ(observed_by(prop, 5), (std::vector<int>{0, 1}));
    EXPECT_EQ(observed_by(prop, 6), (std::vector<int>{0, 1, 2}));
  }
  // Camera 2: corner 6's detection 1.9 px off (search_px 1, neighbour_px 1.5); a lone detection no neighbour
  // confirms.
  {
    Frame f = MakeFrame(rig, {0, 1, 2});
    f.det[2][6].x += 1.8;
    f.det[2] = {f.det[2][5], f.det[2][6], f.det[2][16]};  // camera 2 detected only corners 5 and 6
    for (ViewLabels& v : f.views)
      if (v.camera == 2) v.labels.clear();
    const auto prop = ProposeFromOtherFrames(rig, nb, {&src}, f.points, f.views, opt, mv, &counts);
    EXPECT_EQ(observed_by(prop, 5), (std::vector<int>{0, 1}));
    EXPECT_EQ(observed_by(prop, 6), (std::vector<int>{0, 1}));
    opt.min_neighbours = 0;
    const auto loose = ProposeFromOtherFrames(rig, nb, {&src}, f.points, f.views, opt, mv, &counts);
    EXPECT_EQ(observed_by(loose, 5), (std::vector<int>{0, 1, 2}));
    EXPECT_EQ(observed_by(loose, 6), (std::vector<int>{0, 1}));
    opt.min_neighbours = 1;
  }
  // Camera 2: a point of this frame 100 mm nearer the camera projects onto corner 5's detection.
  {
    Frame f = MakeFrame(rig, {0, 1, 2});
    const Eigen::Vector3d c2 = rig[2].CenterInWorld();
    Point3 occluder;
    occluder.corner_id = 99;  // another surface's corner
    occluder.xyz_mm = f.truth[5].xyz_mm + 100 * (c2 - f.truth[5].xyz_mm).normalized();
    occluder.cameras = {2};
    f.points.push_back(occluder);
    const auto prop = ProposeFromOtherFrames(rig, nb, {&src}, f.points, f.views, opt, mv, &counts);
    EXPECT_EQ(observed_by(prop, 5), (std::vector<int>{0, 1}));
    EXPECT_EQ(observed_by(prop, 6), (std::vector<int>{0, 1, 2}));
  }
}

TEST(Temporal, ALabelOnlyOneCameraGaveIsACandidate) {
  const Rig rig = MakeRig();
  const auto nb = GridNeighbours(GridSuit());
  Frame f = MakeFrame(rig, {0, 1});
  f.views[0].labels.emplace_back(5, 5);  // camera 0 named corner 5 alone: no point
  std::sort(f.views[0].labels.begin(), f.views[0].labels.end());
  f.det[1][5].x += 0.6;  // camera 1 sees it 0.7 px off: within search_px (1)
  const auto src = SourcePoints();
  TemporalCounts counts;
  const auto prop = ProposeFromOtherFrames(rig, nb, {&src}, f.points, f.views, TemporalOptions(),
                                           MultiviewOptions(), &counts);
  ASSERT_EQ(prop.predicted.count(5), 1u);
  int n = 0;
  for (size_t k = 0; k < prop.observations.size(); ++k)
    if (prop.observations[k].corner_id == 5) {
      EXPECT_EQ(prop.view_det[k].second, 5);
      ++n;
    }
  EXPECT_EQ(n, 2);
  // Accepted, the point adds camera 1's label and keeps camera 0's (not twice).
  Point3 p = f.truth[5];
  p.cameras = {0, 1};
  p.mean_reproj_px = 0.3;
  auto points = f.points;
  auto views = f.views;
  int added_points = 0;
  EXPECT_EQ(AcceptProposedPoints(prop, {p}, 1.0, &points, &views, &added_points), 1);
  EXPECT_EQ(std::count(views[0].labels.begin(), views[0].labels.end(), std::make_pair(5, 5)), 1);
}

TEST(Temporal, ACameraThatLabeledTheCornerInANearbyFrameLabelsItAtThePointsProjection) {
  const Rig rig = MakeRig();
  const std::vector<Point3> pts = Moved(SourcePoints());
  TemporalOptions opt;
  opt.same_camera_px = 0.5;
  MultiviewOptions mv;
  auto run = [&](std::vector<Corner> det, const std::vector<Point3>& points, const std::set<int>& seen) {
    std::vector<ViewLabels> views(1);
    views[0].camera = 2;
    views[0].corners = &det;
    for (int id = 0; id < 16; ++id)
      if (id != 5) views[0].labels.emplace_back(id, id);
    const int added = LabelSeenBefore(rig, points, {seen}, opt, mv, &views);
    EXPECT_EQ(views[0].labels.size(), 15u + added);
    if (added == 1) {
      EXPECT_TRUE(std::binary_search(views[0].labels.begin(), views[0].labels.end(), std::make_pair(5, 5)));
    }
    return added;
  };
  const std::vector<Corner> det = Detections(rig, 2, pts);
  EXPECT_EQ(run(det, pts, {5}), 1);
  EXPECT_EQ(run(det, pts, {4, 6}), 0);  // this camera did not label corner 5 in the source frames
  opt.same_camera_px = 0;               // off
  EXPECT_EQ(run(det, pts, {5}), 0);
  opt.same_camera_px = 0.5;
  {
    auto off = det;
    off[5].x += 0.5;  // 0.6 px from the projection
    EXPECT_EQ(run(off, pts, {5}), 0);
    auto crowded = det;
    crowded.push_back({det[5].x + 4, det[5].y, 0.9});  // within isolation_px
    EXPECT_EQ(run(crowded, pts, {5}), 0);
  }
  {
    auto rejected = pts;
    rejected[5].rejected_cameras = {2};  // the triangulator rejected camera 2 for this point
    EXPECT_EQ(run(det, rejected, {5}), 0);
    auto hidden = pts;
    Point3 occluder;
    occluder.corner_id = 99;
    occluder.xyz_mm = pts[5].xyz_mm + 100 * (rig[2].CenterInWorld() - pts[5].xyz_mm).normalized();
    hidden.push_back(occluder);
    EXPECT_EQ(run(det, hidden, {5}), 0);
  }
}

TEST(Temporal, OptionsAreChecked) {
  std::string err;
  TemporalOptions o;
  EXPECT_TRUE(o.Check(&err));
  o.window = 0;
  EXPECT_FALSE(o.Check(&err));
  EXPECT_NE(err.find("window"), std::string::npos);
  o = TemporalOptions();
  o.min_support = 2;
  EXPECT_FALSE(o.Check(&err));
  EXPECT_NE(err.find("min_support"), std::string::npos);
  o = TemporalOptions();
  o.isolation_px = 0.5;
  EXPECT_FALSE(o.Check(&err));
  EXPECT_NE(err.find("isolation_px"), std::string::npos);
  o = TemporalOptions();
  o.max_error_mm = std::nan("");
  EXPECT_FALSE(o.Check(&err));
  EXPECT_NE(err.find("max_error_mm"), std::string::npos);
  o = TemporalOptions();
  o.same_camera_px = o.isolation_px + 1;
  EXPECT_FALSE(o.Check(&err));
  EXPECT_NE(err.find("same_camera_px"), std::string::npos);
}

}  // namespace
}  // namespace suitcap
