#include "labeling/multiview.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <optional>
#include <unordered_map>
#include <unordered_set>

#include "labeling/labeling.h"
#include "labeling/multiview_internal.h"

namespace suitcap {

using labeling_internal::CameraCentres;
using labeling_internal::Contains;
using labeling_internal::InsideMargin;
using labeling_internal::PlaneNormal;

bool MultiviewOptions::Check(std::string* error) const {
  if (!(max_px > 0)) {
    *error = "'max_px': must be > 0";
    return false;
  }
  if (min_neighbours < 0 || min_neighbours > 4) {
    *error = "'min_neighbours': must be in [0, 4]";
    return false;
  }
  if (!(neighbour_px > 0)) {
    *error = "'neighbour_px': must be > 0";
    return false;
  }
  if (!(min_cos >= -1 && min_cos <= 1)) {
    *error = "'min_cos': must be in [-1, 1] (-1: off)";
    return false;
  }
  if (!(drop_px > 0)) {
    *error = "'drop_px': must be > 0";
    return false;
  }
  if (!(occluder_mm >= 0)) {
    *error = "'occluder_mm': must be >= 0";
    return false;
  }
  if (complete_rounds < 0 || complete_rounds > 20) {
    *error = "'complete_rounds': must be in [0, 20] (0: off)";
    return false;
  }
  if (!(complete_tolerance > 0 && complete_tolerance < 0.5)) {
    *error = "'complete_tolerance': must be in (0, 0.5)";
    return false;
  }
  if (!(complete_isolation >= complete_tolerance && complete_isolation <= 1)) {
    *error = "'complete_isolation': must be in [complete_tolerance, 1]";
    return false;
  }
  if (!(complete_max_px > 0)) {
    *error = "'complete_max_px': must be > 0";
    return false;
  }
  if (!(complete_max_error > 0 && complete_max_error < 1)) {
    *error = "'complete_max_error': must be in (0, 1)";
    return false;
  }
  if (!(read_max_px > 0)) {
    *error = "'read_max_px': must be > 0";
    return false;
  }
  if (read_min_support < 0 || read_min_support > 16) {
    *error = "'read_min_support': must be in [0, 16]";
    return false;
  }
  if (relabel_min_support < 1 || relabel_min_support > 4) {
    *error = "'relabel_min_support': must be in [1, 4]";
    return false;
  }
  if (!(max_axis_deg >= 0 && max_axis_deg <= 90)) {
    *error = "'max_axis_deg': must be in [0, 90] (0: off)";
    return false;
  }
  if (read_unread && !read_across) {
    *error = "'read_unread': needs read_across";
    return false;
  }
  if (!(border_px >= 0)) {
    *error = "'border_px': must be >= 0";
    return false;
  }
  return true;
}

OptionBinder<MultiviewOptions> MultiviewOptions::Binder() {
  OptionBinder<MultiviewOptions> b;
  b.Add("enabled", &MultiviewOptions::enabled,
        "check and complete each image's labels against the frame's triangulated points, then triangulate "
        "again")
      .Add("max_px", &MultiviewOptions::max_px,
           "an unlabeled detection takes a point's id within this many pixels of its projection")
      .Add("min_neighbours", &MultiviewOptions::min_neighbours,
           "... when at least this many grid neighbours of the corner project onto other detections at the "
           "offsets of their projections (0-4)")
      .Add("neighbour_px", &MultiviewOptions::neighbour_px, "... each within this many pixels")
      .Add("min_cos", &MultiviewOptions::min_cos,
           "... and the surface through the corner and its triangulated neighbours faces the camera with at "
           "least this cosine (-1: off)")
      .Add("drop_px", &MultiviewOptions::drop_px,
           "drop a label more than this many pixels from its point's projection")
      .Add(
          "occluder_mm", &MultiviewOptions::occluder_mm,
          "drop (and add no) label at a detection onto which another point projects (within drop_px) that is "
          "this much nearer the camera")
      .Add("border_px", &MultiviewOptions::border_px,
           "add no label less than this many pixels inside the outermost pixel centres")
      .Add("drop_unverified", &MultiviewOptions::drop_unverified,
           "drop labels whose id no other camera of the frame labeled")
      .Add("overrule", &MultiviewOptions::overrule,
           "drop a label whose id no other camera labeled where a point of another id is seen (the test that "
           "adds labels)")
      .Add("complete_rounds", &MultiviewOptions::complete_rounds,
           "rounds of square completion in 3D: corners without a point predicted from three triangulated "
           "corners of a square, found in the images, triangulated and checked (0: off)")
      .Add("complete_tolerance", &MultiviewOptions::complete_tolerance,
           "... the detection within this part of the projected side of the prediction")
      .Add("complete_isolation", &MultiviewOptions::complete_isolation,
           "... and the only one within this part of the side")
      .Add("complete_max_px", &MultiviewOptions::complete_max_px,
           "... a completed point's largest mean reprojection error")
      .Add("complete_max_error", &MultiviewOptions::complete_max_error,
           "... and its largest distance from the prediction, as a part of the square's side")
      .Add("read_across", &MultiviewOptions::read_across,
           "before triangulating, an unsure read that another camera reads the same on the same square "
           "(every corner within read_max_px of the rays' meeting point) labels its corners")
      .Add("read_max_px", &MultiviewOptions::read_max_px,
           "... the largest distance of a corner from the projection of its two rays' meeting point")
      .Add("read_unread", &MultiviewOptions::read_unread,
           "... and a code read in one camera labels the one unread valid square of another camera that "
           "matches it (needs read_across)")
      .Add("read_min_support", &MultiviewOptions::read_min_support,
           "... a square read across cameras labels only when the frame's points agree with it (its ids' "
           "points "
           "where its corners meet, no other point there, its corners' grid neighbours a side away) and at "
           "least "
           "this many grid neighbours have points")
      .Add("relabel", &MultiviewOptions::relabel,
           "after the check, the image's topology step again with the frame's labels as seeds: unsure reads "
           "next to "
           "a labeled corner with its id, unread squares named by their labeled corners; then triangulate "
           "and check "
           "again")
      .Add("relabel_min_support", &MultiviewOptions::relabel_min_support,
           "... labeled corners that must name an unread square's code and orientation (1-4)")
      .Add("max_axis_deg", &MultiviewOptions::max_axis_deg,
           "drop a label whose detection's white diagonal turns more than this from the bisector of each of "
           "its point's white squares as the frame's points project (degrees; 0: off)");
  return b;
}

MultiviewCounts& MultiviewCounts::operator+=(const MultiviewCounts& o) {
  added += o.added;
  dropped_rejected += o.dropped_rejected;
  dropped_far += o.dropped_far;
  dropped_occluded += o.dropped_occluded;
  dropped_contradicted += o.dropped_contradicted;
  dropped_unverified += o.dropped_unverified;
  dropped_overruled += o.dropped_overruled;
  dropped_misaligned += o.dropped_misaligned;
  completed_points += o.completed_points;
  completed_labels += o.completed_labels;
  read_codes += o.read_codes;
  read_labels += o.read_labels;
  read_split += o.read_split;
  read_refused += o.read_refused;
  read_unread += o.read_unread;
  read_unfit += o.read_unfit;
  relabel_reads += o.relabel_reads;
  relabel_squares += o.relabel_squares;
  relabel_labels += o.relabel_labels;
  return *this;
}

std::vector<std::vector<CornerId>> GridNeighbours(const Suit& suit) {
  std::vector<std::vector<CornerId>> nb(suit.num_corners());
  for (const auto& sq : suit.squares()) {
    for (int a = 0; a < 4; ++a) {
      const CornerId u = sq[a], v = sq[(a + 1) % 4];
      if (u < 0 || v < 0 || u >= suit.num_corners() || v >= suit.num_corners()) continue;
      nb[u].push_back(v);
      nb[v].push_back(u);
    }
  }
  for (auto& n : nb) {
    std::sort(n.begin(), n.end());
    n.erase(std::unique(n.begin(), n.end()), n.end());
  }
  return nb;
}

std::vector<std::vector<std::array<CornerId, 2>>> WhiteSquareSides(const Suit& suit) {
  std::vector<std::vector<std::array<CornerId, 2>>> sides(suit.num_corners());
  for (const auto& code : suit.codes()) {
    const auto& c = code.corners;
    for (int t = 0; t < 4; ++t) {
      if (c[t] < 0 || c[t] >= suit.num_corners()) continue;
      sides[c[t]].push_back({c[(t + 1) % 4], c[(t + 3) % 4]});
    }
  }
  return sides;
}

int DropMisalignedViewLabels(const Rig& rig, const std::vector<std::vector<std::array<CornerId, 2>>>& sides,
                             const std::vector<Point3>& points, double max_axis_deg,
                             std::vector<ViewLabels>* views) {
  if (max_axis_deg <= 0) return 0;
  std::unordered_map<int, size_t> point_of;
  for (size_t i = 0; i < points.size(); ++i) point_of[points[i].corner_id] = i;
  int dropped = 0;
  for (ViewLabels& v : *views) {
    if (v.axes == nullptr || v.axes->size() != v.corners->size()) continue;
    const Camera& cam = rig[v.camera];
    std::unordered_map<size_t, std::optional<Eigen::Vector2d>> uv_of;  // point -> its projection
    auto project = [&](size_t i) -> const std::optional<Eigen::Vector2d>& {
      auto [it, fresh] = uv_of.try_emplace(i);
      if (fresh) {
        Eigen::Vector2d uv;
        if (cam.Project(points[i].xyz_mm, &uv) && uv.allFinite()) it->second = uv;
      }
      return it->second;
    };
    std::vector<std::pair<int, int>> kept;
    kept.reserve(v.labels.size());
    for (const auto& [d, id] : v.labels) {
      const auto ip = point_of.find(id);
      const bool known = ip != point_of.end() && id >= 0 && id < static_cast<int>(sides.size()) && d >= 0 &&
                         d < static_cast<int>(v.axes->size());
      const std::optional<Eigen::Vector2d> p = known ? project(ip->second) : std::nullopt;
      if (!p) {  // nothing to test against
        kept.emplace_back(d, id);
        continue;
      }
      const double axis = (*v.axes)[d];
      bool tested = false, fits = false;
      for (const auto& [a, b] : sides[id]) {
        const auto ia = point_of.find(a), ib = point_of.find(b);
        if (ia == point_of.end() || ib == point_of.end()) continue;
        const std::optional<Eigen::Vector2d> pa = project(ia->second), pb = project(ib->second);
        if (!pa || !pb) continue;
        const Eigen::Vector2d u = *pa - *p, w = *pb - *p;
        if (!(u.norm() > 1e-9 && w.norm() > 1e-9)) continue;
        tested = true;
        if (std::isnan(axis)) continue;
        const Eigen::Vector2d bis = u.normalized() + w.normalized();
        if (LineAngleDeg(std::atan2(bis.y(), bis.x()), axis) <= max_axis_deg) {
          fits = true;
          break;
        }
      }
      if (tested && !fits) {
        ++dropped;
        continue;
      }
      kept.emplace_back(d, id);
    }
    v.labels = std::move(kept);
  }
  return dropped;
}

MultiviewCounts CheckLabelsAcrossViews(const Rig& rig, const std::vector<std::vector<CornerId>>& neighbours,
                                       const std::vector<Point3>& points, const MultiviewOptions& opt,
                                       std::vector<ViewLabels>* views) {
  MultiviewCounts counts;
  std::unordered_map<int, size_t> point_of;
  for (size_t i = 0; i < points.size(); ++i) point_of[points[i].corner_id] = i;
  std::unordered_map<int, int> claims;  // views that labeled each id
  for (const ViewLabels& v : *views)
    for (const auto& [det, id] : v.labels) ++claims[id];
  const std::vector<Eigen::Vector3d> centers = CameraCentres(rig);

  const size_t np = points.size();
  for (ViewLabels& v : *views) {
    const Camera& cam = rig[v.camera];
    const std::vector<Corner>& det = *v.corners;
    const double w = cam.width(), h = cam.height();
    // Each point's projection, whether it is inside the image, and its nearest detection.
    std::vector<Eigen::Vector2d> uv(np);
    std::vector<char> projected(np, 0), inside(np, 0);
    std::vector<int> near(np, -1);
    std::vector<double> dnear(np, std::numeric_limits<double>::infinity());
    for (size_t i = 0; i < np; ++i) {
      if (!cam.Project(points[i].xyz_mm, &uv[i]) || !uv[i].allFinite()) continue;
      projected[i] = 1;
      const double x = uv[i].x(), y = uv[i].y();
      inside[i] = InsideMargin(x, y, w, h, opt.border_px);
      if (!inside[i]) continue;
      for (size_t j = 0; j < det.size(); ++j) {
        const double d = std::hypot(det[j].x - x, det[j].y - y);
        if (d < dnear[i]) {
          dnear[i] = d;
          near[i] = static_cast<int>(j);
        }
      }
    }

    // A point nearer the camera that also projects onto detection j hides the others there.
    const Eigen::Vector3d& centre = centers[v.camera];
    std::vector<double> depth(np);
    for (size_t i = 0; i < np; ++i) depth[i] = (points[i].xyz_mm - centre).norm();
    std::unordered_map<int, double> nearest_depth;  // detection -> depth of the nearest point claiming it
    for (size_t i = 0; i < np; ++i) {
      if (!inside[i] || near[i] < 0 || !(dnear[i] <= opt.drop_px)) continue;
      auto [it, fresh] = nearest_depth.emplace(near[i], depth[i]);
      if (!fresh) it->second = std::min(it->second, depth[i]);
    }
    auto hidden_at = [&](int j, size_t i) {
      const auto it = nearest_depth.find(j);
      return it != nearest_depth.end() && it->second < depth[i] - opt.occluder_mm;
    };
    // Point i is seen at its nearest detection j: within max_px, not behind another point, its grid
    // neighbours project onto other detections at the offsets of their projections, the surface faces us.
    auto seen_at = [&](size_t i) {
      const Point3& p = points[i];
      if (!inside[i] || near[i] < 0 || !(dnear[i] <= opt.max_px)) return false;
      if (Contains(p.rejected_cameras, v.camera)) return false;
      if (p.corner_id < 0 || p.corner_id >= static_cast<int>(neighbours.size())) return false;
      const int j = near[i];
      if (hidden_at(j, i)) return false;
      int support = 0;
      std::vector<Eigen::Vector3d> plane{p.xyz_mm};
      for (CornerId q : neighbours[p.corner_id]) {
        const auto it = point_of.find(q);
        if (it == point_of.end()) continue;
        const size_t k = it->second;
        plane.push_back(points[k].xyz_mm);
        if (!inside[k] || near[k] < 0 || near[k] == j || !(dnear[k] <= opt.neighbour_px)) continue;
        const Eigen::Vector2d seen(det[near[k]].x - det[j].x, det[near[k]].y - det[j].y);
        if ((seen - (uv[k] - uv[i])).norm() <= opt.neighbour_px) ++support;
      }
      if (support < opt.min_neighbours) return false;
      if (opt.min_cos > -1) {
        Eigen::Vector3d towards = Eigen::Vector3d::Zero();
        for (int c : p.cameras) towards += (centers[c] - p.xyz_mm).normalized();
        Eigen::Vector3d n;
        if (!PlaneNormal(plane, towards, &n)) return false;
        const Eigen::Vector3d view = (centers[v.camera] - p.xyz_mm).normalized();
        if (!(n.dot(view) >= opt.min_cos)) return false;
      }
      return true;
    };
    // Detection -> the points whose projection is within max_px of it.
    std::unordered_map<int, std::vector<size_t>> points_at;
    if (opt.overrule) {
      for (size_t i = 0; i < np; ++i)
        if (inside[i] && near[i] >= 0 && dnear[i] <= opt.max_px) points_at[near[i]].push_back(i);
    }
    auto overruled = [&](int d, int id) {
      const auto it = points_at.find(d);
      if (it == points_at.end()) return false;
      for (size_t i : it->second)
        if (points[i].corner_id != id && seen_at(i)) return true;
      return false;
    };

    // Check the labels the image gave.
    std::vector<std::pair<int, int>> kept;
    for (const auto& [d, id] : v.labels) {
      const auto it = point_of.find(id);
      if (it == point_of.end()) {
        if (claims[id] >= 2) {
          ++counts.dropped_contradicted;
        } else if (opt.drop_unverified) {
          ++counts.dropped_unverified;
        } else if (opt.overrule && overruled(d, id)) {
          ++counts.dropped_overruled;
        } else {
          kept.emplace_back(d, id);
        }
        continue;
      }
      const size_t i = it->second;
      if (Contains(points[i].rejected_cameras, v.camera)) {
        ++counts.dropped_rejected;
        continue;
      }
      if (d < 0 || d >= static_cast<int>(det.size()) || !projected[i] ||
          !(std::hypot(det[d].x - uv[i].x(), det[d].y - uv[i].y()) <= opt.drop_px)) {
        ++counts.dropped_far;
        continue;
      }
      if (hidden_at(d, i)) {
        ++counts.dropped_occluded;
        continue;
      }
      kept.emplace_back(d, id);
    }

    // Propose labels for unlabeled detections at the points' projections.
    std::unordered_set<int> labeled_det, labeled_id;
    for (const auto& [d, id] : kept) {
      labeled_det.insert(d);
      labeled_id.insert(id);
    }
    std::map<int, std::vector<int>> proposals;  // detection -> ids
    for (size_t i = 0; i < np; ++i) {
      const Point3& p = points[i];
      if (!inside[i] || near[i] < 0 || !(dnear[i] <= opt.max_px)) continue;
      if (labeled_id.count(p.corner_id) || labeled_det.count(near[i])) continue;
      if (Contains(p.cameras, v.camera)) continue;
      if (!seen_at(i)) continue;
      proposals[near[i]].push_back(p.corner_id);
    }
    for (const auto& [j, ids] : proposals) {
      if (ids.size() != 1) continue;  // two points at one detection: neither
      kept.emplace_back(j, ids[0]);
      ++counts.added;
    }
    std::sort(kept.begin(), kept.end());
    v.labels = std::move(kept);
  }
  return counts;
}

CompletionProposals ProposeCompletedCorners(const Rig& rig, const Suit& suit,
                                            const std::vector<Point3>& points,
                                            const std::vector<ViewLabels>& views,
                                            const MultiviewOptions& opt) {
  CompletionProposals out;
  std::unordered_map<int, size_t> point_of;
  for (size_t i = 0; i < points.size(); ++i) point_of[points[i].corner_id] = i;
  const std::vector<Eigen::Vector3d> centers = CameraCentres(rig);
  // Predictions from every square with three triangulated corners.
  struct Pred {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    Eigen::Vector3d normal_sum = Eigen::Vector3d::Zero();
    double side = 0;
    int n = 0;
    std::vector<int> seen_by;  // cameras that labeled the predicting corners
  };
  std::map<int, Pred> preds;
  for (const auto& sq : suit.squares()) {
    for (int k = 0; k < 4; ++k) {
      const int x = sq[k], a = sq[(k + 3) % 4], b = sq[(k + 2) % 4], c = sq[(k + 1) % 4];
      if (point_of.count(x)) continue;
      const auto ia = point_of.find(a), ib = point_of.find(b), ic = point_of.find(c);
      if (ia == point_of.end() || ib == point_of.end() || ic == point_of.end()) continue;
      const Point3 &pa = points[ia->second], &pb = points[ib->second], &pc = points[ic->second];
      Pred& p = preds[x];
      p.sum += pa.xyz_mm + pc.xyz_mm - pb.xyz_mm;
      Eigen::Vector3d n = (pa.xyz_mm - pb.xyz_mm).cross(pc.xyz_mm - pb.xyz_mm);
      Eigen::Vector3d towards = Eigen::Vector3d::Zero();
      for (int cam : pb.cameras) towards += (centers[cam] - pb.xyz_mm).normalized();
      if (n.dot(towards) < 0) n = -n;
      if (n.norm() > 0) p.normal_sum += n.normalized();
      p.side += ((pa.xyz_mm - pb.xyz_mm).norm() + (pc.xyz_mm - pb.xyz_mm).norm()) / 2;
      ++p.n;
    }
  }
  // Labels the views already give (a camera that labeled the id offers that detection).
  std::vector<std::unordered_map<int, int>> det_of_id(views.size());
  std::vector<std::unordered_set<int>> labeled_det(views.size());
  for (size_t v = 0; v < views.size(); ++v) {
    for (const auto& [d, id] : views[v].labels) {
      det_of_id[v][id] = d;
      labeled_det[v].insert(d);
    }
  }
  for (const auto& [x, p] : preds) {
    const Eigen::Vector3d X = p.sum / p.n;
    const double side = p.side / p.n;
    if (!(p.normal_sum.norm() > 0) || !(side > 0)) continue;
    const Eigen::Vector3d normal = p.normal_sum.normalized();
    std::vector<std::pair<int, int>> found;  // (view, detection)
    for (size_t v = 0; v < views.size(); ++v) {
      const Camera& cam = rig[views[v].camera];
      const std::vector<Corner>& det = *views[v].corners;
      const auto have = det_of_id[v].find(x);
      if (have != det_of_id[v].end()) {
        found.emplace_back(static_cast<int>(v), have->second);
        continue;
      }
      const Eigen::Vector3d view_dir = (centers[views[v].camera] - X).normalized();
      if (opt.min_cos > -1 && !(normal.dot(view_dir) >= opt.min_cos)) continue;
      // The projected side: the prediction and a point one side away along the surface.
      Eigen::Vector2d u, u2;
      Eigen::Vector3d along = normal.unitOrthogonal();
      if (!cam.Project(X, &u) || !cam.Project(X + side * along, &u2) || !u.allFinite()) continue;
      if (!InsideMargin(u.x(), u.y(), cam.width(), cam.height(), opt.border_px)) continue;
      // Foreshortening can shorten one direction; take the shorter of two.
      Eigen::Vector2d u3;
      double side_px = (u2 - u).norm();
      if (cam.Project(X + side * normal.cross(along).normalized(), &u3))
        side_px = std::min(side_px, (u3 - u).norm());
      if (!(side_px > 2)) continue;
      const labeling_internal::Nearest near =
          labeling_internal::NearestDetection(det, u, opt.complete_isolation * side_px);
      if (near.index < 0 || near.within != 1 || !(near.distance <= opt.complete_tolerance * side_px))
        continue;
      if (labeled_det[v].count(near.index)) continue;
      found.emplace_back(static_cast<int>(v), near.index);
    }
    if (found.size() < 2) continue;
    for (const auto& [v, d] : found) {
      Observation o;
      o.corner_id = x;
      o.camera = views[v].camera;
      o.pixel = Eigen::Vector2d((*views[v].corners)[d].x, (*views[v].corners)[d].y);
      out.observations.push_back(o);
      out.view_det.emplace_back(v, d);
    }
    out.predicted[x] = X;
    out.side_mm[x] = side;
    out.max_error_mm[x] = opt.complete_max_error * side;
  }
  return out;
}

int AcceptProposedPoints(const CompletionProposals& prop, const std::vector<Point3>& triangulated,
                         double max_px, std::vector<Point3>* points, std::vector<ViewLabels>* views,
                         int* points_added) {
  int added = 0;
  *points_added = 0;
  std::unordered_map<int, const Point3*> tri;
  for (const Point3& p : triangulated) tri[p.corner_id] = &p;
  // A detection two accepted points claim in one view: neither labels it.
  std::map<std::pair<int, int>, int> claims;
  std::vector<const Point3*> accepted;
  for (const auto& [x, X] : prop.predicted) {
    const auto it = tri.find(x);
    const auto tol = prop.max_error_mm.find(x);
    if (it == tri.end() || tol == prop.max_error_mm.end()) continue;
    const Point3& p = *it->second;
    if (p.cameras.size() < 2 || !(p.mean_reproj_px <= max_px)) continue;
    if (!((p.xyz_mm - X).norm() <= tol->second)) continue;
    accepted.push_back(&p);
  }
  std::unordered_set<int> accepted_ids;
  for (const Point3* p : accepted) accepted_ids.insert(p->corner_id);
  for (size_t k = 0; k < prop.observations.size(); ++k) {
    const Observation& o = prop.observations[k];
    if (!accepted_ids.count(o.corner_id)) continue;
    const Point3& p = *tri.at(o.corner_id);
    if (!Contains(p.cameras, o.camera)) continue;
    ++claims[prop.view_det[k]];
  }
  for (const Point3* p : accepted) {
    points->push_back(*p);
    ++*points_added;
  }
  for (size_t k = 0; k < prop.observations.size(); ++k) {
    const Observation& o = prop.observations[k];
    if (!accepted_ids.count(o.corner_id)) continue;
    const Point3& p = *tri.at(o.corner_id);
    if (!Contains(p.cameras, o.camera) || claims[prop.view_det[k]] != 1) continue;
    auto& labels = (*views)[prop.view_det[k].first].labels;
    const std::pair<int, int> lab(prop.view_det[k].second, o.corner_id);
    if (std::find(labels.begin(), labels.end(), lab) != labels.end()) continue;  // the camera's own label
    labels.push_back(lab);
    ++added;
  }
  for (auto& v : *views) std::sort(v.labels.begin(), v.labels.end());
  return added;
}

int AcceptCompletedCorners(const CompletionProposals& prop, const std::vector<Point3>& triangulated,
                           const MultiviewOptions& opt, std::vector<Point3>* points,
                           std::vector<ViewLabels>* views, MultiviewCounts* counts) {
  int npoints = 0;
  const int added = AcceptProposedPoints(prop, triangulated, opt.complete_max_px, points, views, &npoints);
  counts->completed_points += npoints;
  counts->completed_labels += added;
  return added;
}

int DropRejectedLabels(const std::vector<Point3>& points, std::vector<ViewLabels>* views) {
  std::unordered_map<int, const Point3*> point_of;
  for (const Point3& p : points) point_of[p.corner_id] = &p;
  int dropped = 0;
  for (ViewLabels& v : *views) {
    auto& l = v.labels;
    const auto end = std::remove_if(l.begin(), l.end(), [&](const std::pair<int, int>& lab) {
      const auto it = point_of.find(lab.second);
      return it != point_of.end() && Contains(it->second->rejected_cameras, v.camera);
    });
    dropped += static_cast<int>(l.end() - end);
    l.erase(end, l.end());
  }
  return dropped;
}

}  // namespace suitcap
