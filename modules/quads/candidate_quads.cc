#include "quads/candidate_quads.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>
#include <opencv2/imgproc.hpp>
#include <set>
#include <unordered_map>

namespace suitcap {
namespace {

constexpr double kPi = 3.14159265358979323846;

double Cross(const cv::Point2d& a, const cv::Point2d& b) { return a.x * b.y - a.y * b.x; }

// Bilinear sample with clamping (image criteria only; cheap).
double Sample(const cv::Mat& g, double x, double y) {
  x = std::clamp(x, 0.0, g.cols - 1.001);
  y = std::clamp(y, 0.0, g.rows - 1.001);
  const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
  const double fx = x - x0, fy = y - y0;
  const uint8_t* r0 = g.ptr<uint8_t>(y0);
  const uint8_t* r1 = g.ptr<uint8_t>(y0 + 1);
  return (1 - fy) * ((1 - fx) * r0[x0] + fx * r0[x0 + 1]) + fy * ((1 - fx) * r1[x0] + fx * r1[x0 + 1]);
}

// Bilinear map of the unit square onto the quad (enough for coarse sampling;
// the rectification itself uses the exact homography).
cv::Point2d MapUnit(const std::array<cv::Point2d, 4>& q, double u, double v) {
  return (1 - u) * (1 - v) * q[0] + u * (1 - v) * q[1] + u * v * q[2] + (1 - u) * v * q[3];
}

struct GridIndex {
  double cell;
  std::unordered_map<int64_t, std::vector<int>> cells;
  static int64_t Key(int cx, int cy) { return (static_cast<int64_t>(cx) << 32) ^ static_cast<uint32_t>(cy); }
};

}  // namespace

bool CandidateQuadOptions::Check(std::string* error) const {
  auto fail = [&](const std::string& m) {
    *error = m;
    return false;
  };
  if (!(max_parallelogram_error > 0 && max_parallelogram_error <= 1)) {
    return fail("'max_parallelogram_error': must be in (0, 1]");
  }
  if (!(min_edge_px >= 0 && max_edge_px > min_edge_px))
    return fail("'max_edge_px': must be > min_edge_px >= 0");
  if (!(max_edge_ratio >= 1)) return fail("'max_edge_ratio': must be >= 1");
  if (!(min_area_px2 >= 0 && max_area_px2 > min_area_px2))
    return fail("'max_area_px2': must be > min_area_px2 >= 0");
  if (!(min_angle_deg >= 0 && max_angle_deg <= 180 && max_angle_deg > min_angle_deg)) {
    return fail("'max_angle_deg': need 0 <= min_angle_deg < max_angle_deg <= 180");
  }
  if (!(nms_fraction >= 0 && nms_fraction < 1)) return fail("'nms_fraction': must be in [0, 1)");
  if (contrast_outliers < 0 || contrast_outliers > 13) return fail("'contrast_outliers': must be in [0, 13]");
  if (!(ring_inset > 0 && ring_inset < 0.3)) return fail("'ring_inset': must be in (0, 0.3)");
  if (rectified_inner < 8 || rectified_margin < 0)
    return fail("'rectified_inner': must be >= 8 (margin >= 0)");
  return true;
}

OptionBinder<CandidateQuadOptions> CandidateQuadOptions::Binder() {
  using O = CandidateQuadOptions;
  OptionBinder<O> b;
  b.Add("max_parallelogram_error", &O::max_parallelogram_error,
        "4th corner's distance from the parallelogram prediction, in mean edge lengths")
      .Add("min_edge_px", &O::min_edge_px, "shortest allowed quad edge (px)")
      .Add("max_edge_px", &O::max_edge_px, "longest allowed quad edge (px)")
      .Add("max_edge_ratio", &O::max_edge_ratio, "longest / shortest edge")
      .Add("min_area_px2", &O::min_area_px2, "smallest quad area (px^2)")
      .Add("max_area_px2", &O::max_area_px2, "largest quad area (px^2)")
      .Add("min_angle_deg", &O::min_angle_deg, "smallest interior angle (deg)")
      .Add("max_angle_deg", &O::max_angle_deg, "largest interior angle (deg)")
      .Add("min_inner_mean", &O::min_inner_mean, "least mean intensity inside the quad")
      .Add("max_inner_std", &O::max_inner_std, "largest intensity std inside the quad")
      .Add("min_contrast", &O::min_contrast,
           "darkest inside-an-edge mean minus the brightest outside-an-edge mean")
      .Add("nms_fraction", &O::nms_fraction,
           "suppress the weaker of two candidates differing in one corner closer than this (edge fractions); "
           "0 = off")
      .Add("check_corners", &O::check_corners, "require black outside both edges next to every corner")
      .Add("contrast_outliers", &O::contrast_outliers,
           "samples of the 28 per ring ignored by the contrast test")
      .Add("ring_inset", &O::ring_inset, "where the inside-an-edge samples lie, as a fraction of the quad")
      .Add("rectified_inner", &O::rectified_inner, "rectified square size (paper: 64)")
      .Add("rectified_margin", &O::rectified_margin, "rectified margin (paper: 20)");
  return b;
}

cv::Mat RectifyQuad(const cv::Mat& grey, const std::array<cv::Point2d, 4>& quad,
                    const CandidateQuadOptions& o) {
  const int size = o.rectified_inner + 2 * o.rectified_margin;
  // Pixel centres are integers: the inner square covers pixels
  // [margin, margin + inner - 1], i.e. its corners sit half a pixel outside.
  const float a = static_cast<float>(o.rectified_margin) - 0.5f;
  const float b = a + static_cast<float>(o.rectified_inner);
  const cv::Point2f dst[4] = {{a, a}, {b, a}, {b, b}, {a, b}};
  const cv::Point2f src[4] = {cv::Point2f(quad[0]), cv::Point2f(quad[1]), cv::Point2f(quad[2]),
                              cv::Point2f(quad[3])};
  const cv::Mat H = cv::getPerspectiveTransform(src, dst);
  cv::Mat out;
  cv::warpPerspective(grey, out, H, cv::Size(size, size), cv::INTER_LINEAR, cv::BORDER_CONSTANT,
                      cv::Scalar(0));
  return out;
}

CandidateQuads GenerateCandidateQuads(const cv::Mat& grey, const std::vector<Corner>& corners,
                                      const CandidateQuadOptions& o) {
  CV_Assert(grey.type() == CV_8UC1);
  CandidateQuads out;
  out.size = o.rectified_inner + 2 * o.rectified_margin;
  const int n = static_cast<int>(corners.size());

  // Two hash grids: coarse for the seed's edge neighbours, fine for the
  // small search around the predicted opposite corner.
  GridIndex coarse{std::max(o.max_edge_px, 1.0), {}};
  GridIndex fine{std::max(4.0, 0.25 * o.max_edge_px), {}};
  for (GridIndex* g : {&coarse, &fine}) {
    for (int i = 0; i < n; ++i) {
      g->cells[GridIndex::Key(static_cast<int>(std::floor(corners[i].x / g->cell)),
                              static_cast<int>(std::floor(corners[i].y / g->cell)))]
          .push_back(i);
    }
  }
  // Corners with index > `above` within `radius` of `p`.
  auto within = [&](const GridIndex& grid, const cv::Point2d& p, double radius, int above,
                    std::vector<int>* found) {
    found->clear();
    const int x0 = static_cast<int>(std::floor((p.x - radius) / grid.cell));
    const int x1 = static_cast<int>(std::floor((p.x + radius) / grid.cell));
    const int y0 = static_cast<int>(std::floor((p.y - radius) / grid.cell));
    const int y1 = static_cast<int>(std::floor((p.y + radius) / grid.cell));
    const double r2 = radius * radius;
    for (int cx = x0; cx <= x1; ++cx) {
      for (int cy = y0; cy <= y1; ++cy) {
        auto it = grid.cells.find(GridIndex::Key(cx, cy));
        if (it == grid.cells.end()) continue;
        for (int j : it->second) {
          if (j <= above) continue;
          const double ddx = corners[j].x - p.x, ddy = corners[j].y - p.y;
          if (ddx * ddx + ddy * ddy <= r2) found->push_back(j);
        }
      }
    }
  };
  const double min_cos = std::cos(o.max_angle_deg * kPi / 180.0);
  const double max_cos = std::cos(o.min_angle_deg * kPi / 180.0);

  // A quad {s, a, c, b} is generated once, from its lowest-index corner s:
  // a and b are its two edge neighbours (a < b), c the opposite corner,
  // searched near the parallelogram prediction a + b - s.
  std::vector<int> near, opposite;
  std::set<std::array<int, 4>> seen;
  std::vector<double> scores;
  for (int s = 0; s < n; ++s) {
    const cv::Point2d ps(corners[s].x, corners[s].y);
    within(coarse, ps, o.max_edge_px, s, &near);
    // Two edge neighbours are enough: the opposite corner is searched on its
    // own, and a square's diagonal is longer than max_edge_px whenever its
    // sides exceed max_edge_px / sqrt(2).
    if (near.size() < 2) continue;
    for (size_t ia = 0; ia < near.size(); ++ia) {
      const cv::Point2d pa(corners[near[ia]].x, corners[near[ia]].y);
      const cv::Point2d ea = pa - ps;
      const double la = std::hypot(ea.x, ea.y);
      if (la < o.min_edge_px) continue;
      for (size_t ib = ia + 1; ib < near.size(); ++ib) {
        const cv::Point2d pb(corners[near[ib]].x, corners[near[ib]].y);
        const cv::Point2d eb = pb - ps;
        const double lb = std::hypot(eb.x, eb.y);
        if (lb < o.min_edge_px) continue;
        if (std::max(la, lb) > o.max_edge_ratio * std::min(la, lb)) continue;
        const double cosang = ea.dot(eb) / (la * lb);
        if (cosang < min_cos || cosang > max_cos) continue;
        within(fine, pa + eb, o.max_parallelogram_error * 0.5 * (la + lb), s, &opposite);
        for (int c : opposite) {
          if (c == near[ia] || c == near[ib]) continue;
          ++out.counts.combinations;
          std::array<int, 4> ids = {s, near[ia], near[ib], c};
          std::array<cv::Point2d, 4> p;
          cv::Point2d centre(0, 0);
          for (int t = 0; t < 4; ++t) {
            p[t] = cv::Point2d(corners[ids[t]].x, corners[ids[t]].y);
            centre += p[t] * 0.25;
          }
          // Clockwise with y down = increasing atan2(dy, dx).
          std::array<int, 4> order = {0, 1, 2, 3};
          std::array<double, 4> ang;
          for (int t = 0; t < 4; ++t) ang[t] = std::atan2(p[t].y - centre.y, p[t].x - centre.x);
          std::sort(order.begin(), order.end(), [&](int u, int v) { return ang[u] < ang[v]; });
          // Start at the seed (the lowest index): it is ids[0].
          const int start = static_cast<int>(std::find(order.begin(), order.end(), 0) - order.begin());
          std::array<int, 4> qid;
          std::array<cv::Point2d, 4> q;
          for (int t = 0; t < 4; ++t) {
            qid[t] = ids[order[(start + t) % 4]];
            q[t] = p[order[(start + t) % 4]];
          }
          bool convex = true;
          std::array<double, 4> len;
          for (int t = 0; t < 4; ++t) {
            const cv::Point2d e1 = q[(t + 1) % 4] - q[t];
            const cv::Point2d e2 = q[(t + 2) % 4] - q[(t + 1) % 4];
            if (Cross(e1, e2) <= 0) convex = false;
            len[t] = std::hypot(e1.x, e1.y);
          }
          if (!convex) continue;
          ++out.counts.convex;
          const double lmin = *std::min_element(len.begin(), len.end());
          const double lmax = *std::max_element(len.begin(), len.end());
          if (lmin < o.min_edge_px || lmax > o.max_edge_px || lmax > o.max_edge_ratio * lmin) continue;
          const double area =
              0.5 * (Cross(q[0], q[1]) + Cross(q[1], q[2]) + Cross(q[2], q[3]) + Cross(q[3], q[0]));
          if (area < o.min_area_px2 || area > o.max_area_px2) continue;
          bool angles_ok = true;
          for (int t = 0; t < 4 && angles_ok; ++t) {
            const cv::Point2d u = q[(t + 3) % 4] - q[t];
            const cv::Point2d v = q[(t + 1) % 4] - q[t];
            const double cosang = u.dot(v) / (std::hypot(u.x, u.y) * std::hypot(v.x, v.y));
            angles_ok = cosang >= min_cos && cosang <= max_cos;
          }
          if (!angles_ok) continue;
          ++out.counts.geometric;

          // Quick test first (most candidates fail it): at the middle of at
          // least three of the four edges, inside must beat outside by
          // min_contrast.
          int mid_ok = 0;
          for (int side = 0; side < 4; ++side) {
            const double r = o.ring_inset;
            const cv::Point2d in = side == 0   ? MapUnit(q, 0.5, r)
                                   : side == 1 ? MapUnit(q, 1 - r, 0.5)
                                   : side == 2 ? MapUnit(q, 0.5, 1 - r)
                                               : MapUnit(q, r, 0.5);
            const cv::Point2d outp = side == 0   ? MapUnit(q, 0.5, -0.25)
                                     : side == 1 ? MapUnit(q, 1.25, 0.5)
                                     : side == 2 ? MapUnit(q, 0.5, 1.25)
                                                 : MapUnit(q, -0.25, 0.5);
            mid_ok += Sample(grey, in.x, in.y) - Sample(grey, outp.x, outp.y) >= o.min_contrast;
          }
          if (mid_ok < 3) continue;
          // Each side of a white square: just outside it is a black square,
          // just inside it is white (the code sits in the middle). Over the
          // 28 samples of the four sides, the (k+1)-th darkest inside sample
          // must beat the (k+1)-th brightest outside sample by min_contrast
          // (k = contrast_outliers: a stroke touching the ring, a speck).
          // Quads spanning several squares fail here.
          std::array<double, 4 * 7> inside_s, outside_s;
          int ni = 0;
          for (int side = 0; side < 4; ++side) {
            for (int k = 0; k < 7; ++k) {
              const double t = 0.2 + 0.1 * k;
              const double r = o.ring_inset;
              const cv::Point2d in = side == 0   ? MapUnit(q, t, r)
                                     : side == 1 ? MapUnit(q, 1 - r, t)
                                     : side == 2 ? MapUnit(q, t, 1 - r)
                                                 : MapUnit(q, r, t);
              const cv::Point2d outp = side == 0   ? MapUnit(q, t, -0.25)
                                       : side == 1 ? MapUnit(q, 1.25, t)
                                       : side == 2 ? MapUnit(q, t, 1.25)
                                                   : MapUnit(q, -0.25, t);
              inside_s[ni] = Sample(grey, in.x, in.y);
              outside_s[ni] = Sample(grey, outp.x, outp.y);
              ++ni;
            }
          }
          const int k = o.contrast_outliers;
          std::nth_element(inside_s.begin(), inside_s.begin() + k, inside_s.end());
          std::nth_element(outside_s.begin(), outside_s.end() - 1 - k, outside_s.end());
          const double darkest_ring = inside_s[k];
          const double brightest_side = outside_s[outside_s.size() - 1 - k];
          if (darkest_ring - brightest_side < o.min_contrast) continue;
          // Near each corner, both edge-adjacent outside neighbours must be
          // black too, with no outlier allowed: a glyph corner standing in
          // for a true corner has white there.
          bool corners_ok = true;
          if (o.check_corners) {
            constexpr double a = 0.12, b = 0.88, out = -0.2, far = 1.2;
            const double probes[8][2] = {{a, out}, {b, out}, {far, a}, {far, b},
                                         {b, far}, {a, far}, {out, b}, {out, a}};
            for (const auto& pr : probes) {
              const cv::Point2d m = MapUnit(q, pr[0], pr[1]);
              if (darkest_ring - Sample(grey, m.x, m.y) < o.min_contrast) {
                corners_ok = false;
                break;
              }
            }
          }
          if (!corners_ok) continue;
          double sum = 0, sum2 = 0;
          constexpr int kGrid = 8;
          for (int iy = 0; iy < kGrid; ++iy) {
            for (int ix = 0; ix < kGrid; ++ix) {
              const cv::Point2d m =
                  MapUnit(q, 0.15 + 0.7 * (ix + 0.5) / kGrid, 0.15 + 0.7 * (iy + 0.5) / kGrid);
              const double v = Sample(grey, m.x, m.y);
              sum += v;
              sum2 += v * v;
            }
          }
          const double mean = sum / (kGrid * kGrid);
          const double stdev = std::sqrt(std::max(0.0, sum2 / (kGrid * kGrid) - mean * mean));
          if (mean < o.min_inner_mean || stdev > o.max_inner_std) continue;
          std::array<int, 4> key = qid;
          std::sort(key.begin(), key.end());
          if (!seen.insert(key).second) continue;
          out.corners.push_back(qid);
          scores.push_back(darkest_ring - brightest_side);
        }
      }
    }
  }

  // Non-maximum suppression: candidates that share three corners and whose
  // fourth corners are within nms_fraction of an edge of each other are
  // alternatives for the same square (typically a glyph corner next to the
  // true corner); only the one with the best contrast survives.
  if (o.nms_fraction > 0) {
    std::map<std::array<int, 3>, std::vector<int>> by_three;
    for (int i = 0; i < static_cast<int>(out.corners.size()); ++i) {
      for (int drop = 0; drop < 4; ++drop) {
        std::array<int, 3> k3;
        for (int t = 0, u = 0; t < 4; ++t)
          if (t != drop) k3[u++] = out.corners[i][t];
        std::sort(k3.begin(), k3.end());
        by_three[k3].push_back(i);
      }
    }
    std::vector<bool> suppressed(out.corners.size(), false);
    auto fourth = [&](int i, const std::array<int, 3>& k3) {
      for (int c : out.corners[i])
        if (!std::binary_search(k3.begin(), k3.end(), c)) return c;
      return -1;
    };
    for (const auto& [k3, group] : by_three) {
      if (group.size() < 2) continue;
      const cv::Point2d a(corners[k3[0]].x, corners[k3[0]].y), b(corners[k3[1]].x, corners[k3[1]].y);
      const double scale = std::hypot(a.x - b.x, a.y - b.y);
      for (size_t u = 0; u < group.size(); ++u) {
        for (size_t v = u + 1; v < group.size(); ++v) {
          const Corner& cu = corners[fourth(group[u], k3)];
          const Corner& cv_ = corners[fourth(group[v], k3)];
          if (std::hypot(cu.x - cv_.x, cu.y - cv_.y) > o.nms_fraction * scale) continue;
          suppressed[scores[group[u]] >= scores[group[v]] ? group[v] : group[u]] = true;
        }
      }
    }
    std::vector<std::array<int, 4>> kept;
    for (size_t i = 0; i < out.corners.size(); ++i)
      if (!suppressed[i]) kept.push_back(out.corners[i]);
    out.corners = std::move(kept);
  }
  out.counts.accepted = static_cast<int64_t>(out.corners.size());

  // Rectify the survivors once; the other three orientations are exact
  // 90-degree rotations of the first (the layout is symmetric about the
  // image centre).
  const size_t plane = static_cast<size_t>(out.size) * out.size;
  out.pixels.resize(out.corners.size() * 4 * plane);
  for (size_t i = 0; i < out.corners.size(); ++i) {
    std::array<cv::Point2d, 4> q;
    for (int t = 0; t < 4; ++t) {
      const Corner& c = corners[out.corners[i][t]];
      q[t] = cv::Point2d(c.x, c.y);
    }
    const cv::Mat r0 = RectifyQuad(grey, q, o);
    for (int orient = 0; orient < 4; ++orient) {
      cv::Mat dst(out.size, out.size, CV_8UC1, out.pixels.data() + (4 * i + orient) * plane);
      // Orientation o puts candidate corner o at the top-left: rotate the
      // orientation-0 image counter-clockwise o times.
      switch (orient) {
        case 0:
          r0.copyTo(dst);
          break;
        case 1:
          cv::rotate(r0, dst, cv::ROTATE_90_COUNTERCLOCKWISE);
          break;
        case 2:
          cv::rotate(r0, dst, cv::ROTATE_180);
          break;
        case 3:
          cv::rotate(r0, dst, cv::ROTATE_90_CLOCKWISE);
          break;
      }
    }
  }
  return out;
}

}  // namespace suitcap
