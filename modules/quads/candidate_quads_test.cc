// Unit tests of the candidate quad generator on a rendered checkerboard with
// known X-corners: recall of the coded (inner white) squares, rejection of
// glyph-like distractor corners, candidate ordering, the rectified image's
// geometry and orientations, and option validation.
#include "quads/candidate_quads.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <opencv2/imgproc.hpp>
#include <random>
#include <set>

#include "util/error.h"
#include "util/testing.h"

namespace suitcap {
namespace {

using suitcap::testing::Contains;

constexpr int kCols = 8, kRows = 6;  // squares
constexpr int kTexel = 40;           // texture pixels per square
constexpr int kBorder = 40;          // grey texture margin around the board
constexpr uint8_t kWhite = 230, kBlack = 25, kBackground = 128;

// Where the dark marker of every white square sits, as a fraction of the
// square from its board top-left corner (off-centre so orientation shows).
constexpr double kMarkU = 0.32, kMarkV = 0.32, kMarkR = 0.12;

struct Board {
  cv::Mat grey;
  // Image position of grid point (i, j), i = 0..kCols, j = 0..kRows.
  std::vector<std::vector<cv::Point2d>> grid;
  // Inner X-corners (1..kCols-1, 1..kRows-1) in `corners`, shuffled, followed
  // by distractors. index[i][j] = index in `corners` of grid point (i, j).
  std::vector<Corner> corners;
  std::map<std::pair<int, int>, int> index;
  std::set<int> distractors;
};

// A kCols x kRows checkerboard (square (i, j) white iff i + j even, as in the
// suit patches), rendered at kTexel px per square and warped with a slight
// perspective to ~25 px per square.
Board MakeBoard(unsigned seed) {
  const int tw = kCols * kTexel + 2 * kBorder, th = kRows * kTexel + 2 * kBorder;
  cv::Mat tex(th, tw, CV_8UC1, cv::Scalar(kBackground));
  for (int j = 0; j < kRows; ++j) {
    for (int i = 0; i < kCols; ++i) {
      const cv::Rect r(kBorder + i * kTexel, kBorder + j * kTexel, kTexel, kTexel);
      const bool white = (i + j) % 2 == 0;
      tex(r).setTo(white ? kWhite : kBlack);
      if (white) {
        cv::circle(
            tex, cv::Point(r.x + static_cast<int>(kMarkU * kTexel), r.y + static_cast<int>(kMarkV * kTexel)),
            static_cast<int>(kMarkR * kTexel), cv::Scalar(kBlack), cv::FILLED, cv::LINE_AA);
      }
    }
  }
  cv::GaussianBlur(tex, tex, cv::Size(0, 0), 0.8);  // anti-alias before the 0.6x warp
  // Texture pixel p covers [p - 0.5, p + 0.5]: the board's outline runs
  // along half-integer texture coordinates.
  const double x0 = kBorder - 0.5, y0 = kBorder - 0.5;
  const double x1 = x0 + kCols * kTexel, y1 = y0 + kRows * kTexel;
  const cv::Point2f src[4] = {
      {float(x0), float(y0)}, {float(x1), float(y0)}, {float(x1), float(y1)}, {float(x0), float(y1)}};
  const cv::Point2f dst[4] = {{30, 25}, {236, 33}, {229, 182}, {26, 170}};  // slight keystone
  const cv::Mat H = cv::getPerspectiveTransform(src, dst);
  Board b;
  cv::warpPerspective(tex, b.grey, H, cv::Size(270, 210), cv::INTER_LINEAR, cv::BORDER_CONSTANT,
                      cv::Scalar(kBackground));
  std::vector<cv::Point2d> tex_pts, img_pts;
  for (int i = 0; i <= kCols; ++i)
    for (int j = 0; j <= kRows; ++j) tex_pts.emplace_back(x0 + i * kTexel, y0 + j * kTexel);
  cv::perspectiveTransform(tex_pts, img_pts, H);
  b.grid.assign(kCols + 1, std::vector<cv::Point2d>(kRows + 1));
  for (int i = 0, k = 0; i <= kCols; ++i)
    for (int j = 0; j <= kRows; ++j) b.grid[i][j] = img_pts[k++];

  std::vector<std::pair<int, int>> inner;
  for (int i = 1; i < kCols; ++i)
    for (int j = 1; j < kRows; ++j) inner.emplace_back(i, j);
  std::mt19937 rng(seed);
  std::shuffle(inner.begin(), inner.end(), rng);  // corner order must not matter
  for (const auto& [i, j] : inner) {
    b.index[{i, j}] = static_cast<int>(b.corners.size());
    b.corners.push_back({b.grid[i][j].x, b.grid[i][j].y, 1.0});
  }
  return b;
}

// Fully-inner white squares: all four corners are inner X-corners. Returned
// as their board corners TL, TR, BR, BL (grid points).
std::vector<std::array<std::pair<int, int>, 4>> InnerWhiteSquares() {
  std::vector<std::array<std::pair<int, int>, 4>> out;
  for (int j = 1; j < kRows - 1; ++j)
    for (int i = 1; i < kCols - 1; ++i)
      if ((i + j) % 2 == 0) out.push_back({{{i, j}, {i + 1, j}, {i + 1, j + 1}, {i, j + 1}}});
  return out;
}

// Adds a distractor `dist_px` from grid corner `corner` of white square
// `sq` towards the square's centre (where a glyph corner would be).
void AddDistractor(Board* b, const std::array<std::pair<int, int>, 4>& sq, int corner, double dist_px) {
  cv::Point2d centre(0, 0);
  for (const auto& g : sq) centre += 0.25 * b->grid[g.first][g.second];
  const cv::Point2d c = b->grid[sq[corner].first][sq[corner].second];
  const cv::Point2d d = centre - c;
  const cv::Point2d p = c + d * (dist_px / std::hypot(d.x, d.y));
  b->distractors.insert(static_cast<int>(b->corners.size()));
  b->corners.push_back({p.x, p.y, 0.5});
}

double ShoelaceArea(const std::vector<Corner>& corners, const std::array<int, 4>& q) {
  double a = 0;
  for (int t = 0; t < 4; ++t) {
    const Corner &p = corners[q[t]], &n = corners[q[(t + 1) % 4]];
    a += p.x * n.y - n.x * p.y;
  }
  return 0.5 * a;
}

std::array<int, 4> Sorted(std::array<int, 4> a) {
  std::sort(a.begin(), a.end());
  return a;
}

TEST(CandidateQuads, BoardHelperPutsCornersOnXJunctions) {
  // Self-check of the renderer: around each inner grid point the four
  // quadrants alternate white / black, 5 px away (a fifth of a square:
  // clear of the edges' blur and of the markers).
  const Board b = MakeBoard(1);
  for (int i = 1; i < kCols; ++i) {
    for (int j = 1; j < kRows; ++j) {
      const cv::Point2d c = b.grid[i][j];
      auto at = [&](double dx, double dy) {
        return b.grey.at<uint8_t>(cvRound(c.y + dy), cvRound(c.x + dx));
      };
      const bool tl_white = (i - 1 + j - 1) % 2 == 0;
      const int tl = at(-5, -5), br = at(5, 5), tr = at(5, -5), bl = at(-5, 5);
      EXPECT_EQ(tl > 128, tl_white) << i << "," << j;
      EXPECT_EQ(br > 128, tl_white);
      EXPECT_EQ(tr > 128, !tl_white);
      EXPECT_EQ(bl > 128, !tl_white);
    }
  }
}

TEST(CandidateQuads, FindsEveryInnerWhiteSquareAndNoDistractor) {
  Board b = MakeBoard(7);
  const auto squares = InnerWhiteSquares();
  ASSERT_EQ(squares.size(), 12u);
  // Distractors at 6 px (about a quarter of a square) in four squares, at
  // different corners.
  for (int k = 0; k < 4; ++k) AddDistractor(&b, squares[3 * k], k, 6.0);
  const CandidateQuadOptions opts;
  const CandidateQuads cq = GenerateCandidateQuads(b.grey, b.corners, opts);

  std::set<std::array<int, 4>> sets;
  for (const auto& q : cq.corners) {
    EXPECT_TRUE(sets.insert(Sorted(q)).second) << "corner set generated twice";
    for (int c : q) EXPECT_FALSE(b.distractors.count(c)) << "candidate uses distractor " << c;
    // Clockwise on screen (y down) = positive shoelace area; a quad of
    // ~25 px squares has ~600 px^2.
    EXPECT_GT(ShoelaceArea(b.corners, q), 300.0);
    // Convex: every turn has the same (positive) sign.
    for (int t = 0; t < 4; ++t) {
      const Corner &p0 = b.corners[q[t]], &p1 = b.corners[q[(t + 1) % 4]], &p2 = b.corners[q[(t + 2) % 4]];
      EXPECT_GT((p1.x - p0.x) * (p2.y - p1.y) - (p1.y - p0.y) * (p2.x - p1.x), 0.0);
    }
    EXPECT_EQ(q[0], *std::min_element(q.begin(), q.end())) << "must start at the lowest index";
  }
  int found = 0;
  for (const auto& sq : squares) {
    std::array<int, 4> ids;
    for (int t = 0; t < 4; ++t) ids[t] = b.index.at(sq[t]);
    const bool in = sets.count(Sorted(ids)) > 0;
    found += in;
    EXPECT_TRUE(in) << "white square with top-left grid point " << sq[0].first << "," << sq[0].second;
  }
  EXPECT_EQ(found, 12);
  // Black squares fail the inner-mean test, multi-square quads the contrast
  // test: nothing but the 12 coded squares survives.
  EXPECT_EQ(cq.corners.size(), 12u);
  EXPECT_EQ(cq.counts.accepted, static_cast<int64_t>(cq.corners.size()));
  EXPECT_GE(cq.counts.combinations, cq.counts.convex);
  EXPECT_GE(cq.counts.convex, cq.counts.geometric);
  EXPECT_GE(cq.counts.geometric, cq.counts.accepted);
  EXPECT_GT(cq.counts.geometric, cq.counts.accepted) << "the distractor twins must reach the image tests";
}

TEST(CandidateQuads, FindsALoneSquareWhoseDiagonalExceedsTheEdgeLimit) {
  // A square at a silhouette: only its own four corners were detected, and
  // its diagonal (~35 px) is longer than max_edge_px (30) while its sides
  // (~25 px) are not. The seed then has just its two edge neighbours within
  // max_edge_px; the opposite corner is found near their parallelogram.
  const Board b = MakeBoard(3);
  const auto squares = InnerWhiteSquares();
  CandidateQuadOptions opts;
  opts.max_edge_px = 30;
  for (const auto& sq : squares) {
    std::vector<Corner> four;
    for (const auto& g : sq) four.push_back(b.corners[b.index.at(g)]);
    double side_max = 0, diag_min = 1e9;
    for (int t = 0; t < 4; ++t) {
      side_max =
          std::max(side_max, std::hypot(four[t].x - four[(t + 1) % 4].x, four[t].y - four[(t + 1) % 4].y));
    }
    for (int t = 0; t < 2; ++t) {
      diag_min = std::min(diag_min, std::hypot(four[t].x - four[t + 2].x, four[t].y - four[t + 2].y));
    }
    ASSERT_LT(side_max, opts.max_edge_px);
    ASSERT_GT(diag_min, opts.max_edge_px);
    const CandidateQuads cq = GenerateCandidateQuads(b.grey, four, opts);
    ASSERT_EQ(cq.corners.size(), 1u) << "white square with top-left grid point " << sq[0].first << ","
                                     << sq[0].second;
    EXPECT_EQ(Sorted(cq.corners[0]), (std::array<int, 4>{0, 1, 2, 3}));
  }
}

TEST(CandidateQuads, NmsAndCornerProbesEachRejectDistractors) {
  // The distractors are real competition: with both image-based rejections
  // off, quads through them are accepted; each rejection alone removes some
  // (NMS all of these, whose twins share three corners with a true square),
  // and the true squares stay.
  Board b = MakeBoard(7);
  const auto squares = InnerWhiteSquares();
  for (int k = 0; k < 4; ++k) AddDistractor(&b, squares[3 * k], k, 6.0);
  auto run = [&](double nms, bool check_corners, int* others) {
    CandidateQuadOptions opts;
    opts.nms_fraction = nms;
    opts.check_corners = check_corners;
    const CandidateQuads cq = GenerateCandidateQuads(b.grey, b.corners, opts);
    int with_distractor = 0;
    for (const auto& q : cq.corners)
      with_distractor += std::any_of(q.begin(), q.end(), [&](int c) { return b.distractors.count(c) > 0; });
    *others = static_cast<int>(cq.corners.size()) - with_distractor;
    return with_distractor;
  };
  int kept = 0;
  const int neither = run(0, false, &kept);
  EXPECT_GE(neither, 4) << "each distractor should make at least its twin quad";
  EXPECT_EQ(kept, 12);
  const int corners_only = run(0, true, &kept);
  EXPECT_LT(corners_only, neither);
  EXPECT_EQ(kept, 12);
  EXPECT_EQ(run(0.5, false, &kept), 0);
  EXPECT_EQ(kept, 12);
}

TEST(CandidateQuads, OrientationsAreRotationsAndFollowTheCornerOrder) {
  const Board b = MakeBoard(3);
  const CandidateQuadOptions opts;
  const CandidateQuads cq = GenerateCandidateQuads(b.grey, b.corners, opts);
  ASSERT_EQ(cq.size, 104);
  ASSERT_EQ(cq.pixels.size(), cq.corners.size() * 4 * 104 * 104);
  ASSERT_FALSE(cq.corners.empty());
  const QuadBatchView view = cq.view();
  ASSERT_EQ(view.count, static_cast<int>(cq.corners.size()));
  // Grid point of each corner index (inverse of Board::index).
  std::map<int, std::pair<int, int>> grid_of;
  for (const auto& [g, idx] : b.index) grid_of[idx] = g;

  for (int c = 0; c < view.count; ++c) {
    const cv::Mat o0 = view.Image(c, 0);
    std::array<cv::Point2d, 4> quad;
    for (int t = 0; t < 4; ++t) quad[t] = {b.corners[cq.corners[c][t]].x, b.corners[cq.corners[c][t]].y};
    EXPECT_EQ(cv::countNonZero(o0 != RectifyQuad(b.grey, quad, opts)), 0);
    cv::Mat r;
    cv::rotate(o0, r, cv::ROTATE_90_COUNTERCLOCKWISE);
    EXPECT_EQ(cv::countNonZero(view.Image(c, 1) != r), 0) << "candidate " << c;
    cv::rotate(o0, r, cv::ROTATE_180);
    EXPECT_EQ(cv::countNonZero(view.Image(c, 2) != r), 0);
    cv::rotate(o0, r, cv::ROTATE_90_CLOCKWISE);
    EXPECT_EQ(cv::countNonZero(view.Image(c, 3) != r), 0);

    // The marker sits near the square's board-top-left grid point, which is
    // candidate corner m. Orientation o puts candidate corner (o + k) % 4 at
    // rectified corner k, so the marker must be in quadrant (m - o) mod 4.
    int i_min = 1 << 20, j_min = 1 << 20;
    for (int t = 0; t < 4; ++t) {
      i_min = std::min(i_min, grid_of.at(cq.corners[c][t]).first);
      j_min = std::min(j_min, grid_of.at(cq.corners[c][t]).second);
    }
    int m = -1;
    for (int t = 0; t < 4; ++t)
      if (grid_of.at(cq.corners[c][t]) == std::make_pair(i_min, j_min)) m = t;
    ASSERT_GE(m, 0);
    for (int o = 0; o < 4; ++o) {
      const cv::Mat img = view.Image(c, o);
      // Mean of each quadrant of the inner 64 x 64 square (k: TL, TR, BR, BL).
      const cv::Rect quads[4] = {{20, 20, 32, 32}, {52, 20, 32, 32}, {52, 52, 32, 32}, {20, 52, 32, 32}};
      int darkest = 0;
      double lowest = 1e9;
      for (int k = 0; k < 4; ++k) {
        const double mean = cv::mean(img(quads[k]))[0];
        if (mean < lowest) lowest = mean, darkest = k;
      }
      EXPECT_EQ(darkest, (m - o + 4) % 4) << "candidate " << c << " orientation " << o;
    }
    // White inside, black margin (the neighbouring black squares): the
    // rendered levels are 230 and 25; 180 / 70 leave room for blur at the
    // edges of the sampled bands, while a quad one square off would swap them.
    // (A band along the middle of the bottom half avoids the marker in most
    // orientations; the marker covers < 15% of it in the others.)
    EXPECT_GT(cv::mean(o0(cv::Rect(30, 60, 44, 14)))[0], 180);
    EXPECT_LT(cv::mean(o0(cv::Rect(40, 4, 24, 10)))[0], 70);
  }
}

TEST(RectifyQuad, MapsCornersToHalfPixelsOutsideTheInnerSquare) {
  // An axis-aligned quad of exactly 64 px at (100.5, 50.5): the homography
  // is then the integer translation (-81, -31) iff the corners map to
  // (19.5, 19.5) ... (83.5, 83.5), so the output must be an exact crop. A
  // half-pixel error in the convention would blur every pixel.
  cv::Mat src(200, 240, CV_8UC1);
  cv::randu(src, 0, 256);
  const std::array<cv::Point2d, 4> quad = {{{100.5, 50.5}, {164.5, 50.5}, {164.5, 114.5}, {100.5, 114.5}}};
  const CandidateQuadOptions opts;
  const cv::Mat out = RectifyQuad(src, quad, opts);
  ASSERT_EQ(out.size(), cv::Size(104, 104));
  ASSERT_EQ(out.type(), CV_8UC1);
  EXPECT_EQ(cv::countNonZero(out != src(cv::Rect(81, 31, 104, 104))), 0);

  // Starting the quad at its top-right corner turns the output by 90 deg
  // (that corner becomes the top-left): again exact.
  const std::array<cv::Point2d, 4> turned = {quad[1], quad[2], quad[3], quad[0]};
  cv::Mat expected;
  cv::rotate(out, expected, cv::ROTATE_90_COUNTERCLOCKWISE);
  EXPECT_EQ(cv::countNonZero(RectifyQuad(src, turned, opts) != expected), 0);

  // Other sizes: inner 32 + margin 4 -> corners at (3.5, 3.5), (35.5, 35.5).
  CandidateQuadOptions small;
  small.rectified_inner = 32;
  small.rectified_margin = 4;
  const std::array<cv::Point2d, 4> q32 = {{{10.5, 20.5}, {42.5, 20.5}, {42.5, 52.5}, {10.5, 52.5}}};
  const cv::Mat s = RectifyQuad(src, q32, small);
  ASSERT_EQ(s.size(), cv::Size(40, 40));
  EXPECT_EQ(cv::countNonZero(s != src(cv::Rect(7, 17, 40, 40))), 0);
}

TEST(RectifyQuad, PerspectiveQuadMapsGridPointsToTheRectifiedSquare) {
  // A checkerboard square of the perspective board, rectified: the corner
  // positions are where the white/black transitions of the margin are.
  const Board b = MakeBoard(5);
  const auto sq = InnerWhiteSquares()[5];
  std::array<cv::Point2d, 4> quad;
  for (int t = 0; t < 4; ++t) quad[t] = b.grid[sq[t].first][sq[t].second];
  const cv::Mat r = RectifyQuad(b.grey, quad, CandidateQuadOptions());
  // Along row 70 (inside the square, clear of the marker), the intensity
  // crosses the black/white midpoint at x = 19.5 and 83.5 (the left and
  // right edges). Linear interpolation between neighbouring pixels; 0.3 px
  // allows for the blur of the 0.6x warp and the quad's ~2.5x upsampling.
  const int y = 70;
  const double mid = 0.5 * (kWhite + kBlack);
  auto crossing = [&](int from, int to) {
    for (int x = from; x != to; x += (to > from ? 1 : -1)) {
      const double a = r.at<uint8_t>(y, x), c = r.at<uint8_t>(y, x + (to > from ? 1 : -1));
      if ((a - mid) * (c - mid) <= 0 && a != c) return x + (to > from ? 1 : -1) * (mid - a) / (c - a);
    }
    return -1.0;
  };
  EXPECT_NEAR(crossing(5, 40), 19.5, 0.3);
  EXPECT_NEAR(crossing(98, 60), 83.5, 0.3);
}

TEST(CandidateQuadOptions, CheckRejectsBadValues) {
  std::string error;
  EXPECT_TRUE(CandidateQuadOptions().Check(&error)) << error;
  auto rejects = [](auto mutate, const std::string& field) {
    CandidateQuadOptions o;
    mutate(o);
    std::string e;
    const bool ok = o.Check(&e);
    EXPECT_FALSE(ok) << field;
    EXPECT_TRUE(Contains(e, "'" + field + "'"));
  };
  rejects([](auto& o) { o.max_edge_px = 5; }, "max_edge_px");  // < min_edge_px = 8
  rejects([](auto& o) { o.min_edge_px = -1; }, "max_edge_px");
  rejects([](auto& o) { o.max_parallelogram_error = 0; }, "max_parallelogram_error");
  rejects([](auto& o) { o.max_parallelogram_error = 1.5; }, "max_parallelogram_error");
  rejects([](auto& o) { o.max_edge_ratio = 0.9; }, "max_edge_ratio");
  rejects([](auto& o) { o.max_area_px2 = 10; }, "max_area_px2");
  rejects([](auto& o) { o.min_angle_deg = 140; }, "max_angle_deg");
  rejects([](auto& o) { o.max_angle_deg = 181; }, "max_angle_deg");
  rejects([](auto& o) { o.nms_fraction = 1; }, "nms_fraction");
  rejects([](auto& o) { o.contrast_outliers = 14; }, "contrast_outliers");
  rejects([](auto& o) { o.ring_inset = 0.3; }, "ring_inset");
  rejects([](auto& o) { o.rectified_inner = 4; }, "rectified_inner");
  rejects([](auto& o) { o.rectified_margin = -1; }, "rectified_inner");
}

TEST(CandidateQuadOptions, BinderParsesAndValidates) {
  const auto b = CandidateQuadOptions::Binder();
  const auto o = b.Parse({{"max_edge_px", "80"}, {"check_corners", "false"}, {"rectified_margin", "10"}});
  EXPECT_EQ(o.max_edge_px, 80);
  EXPECT_FALSE(o.check_corners);
  EXPECT_EQ(o.rectified_margin, 10);
  EXPECT_EQ(o.min_edge_px, 8);  // default kept
  try {
    b.Parse({{"max_edge_px", "5"}});
    ADD_FAILURE() << "max_edge_px < min_edge_px accepted";
  } catch (const Error& e) {
    EXPECT_TRUE(Contains(e.what(), "'max_edge_px'"));
  }
  // Every option is described with its default.
  const auto d = b.Describe();
  EXPECT_EQ(d.size(), 17u);
  const auto it =
      std::find_if(d.begin(), d.end(), [](const OptionDesc& x) { return x.name == "max_area_px2"; });
  ASSERT_NE(it, d.end());
  EXPECT_EQ(it->default_value, "3600");
}

}  // namespace
}  // namespace suitcap
