#include "labeling/temporal.h"

#include <Eigen/Geometry>
#include <cmath>
#include <limits>
#include <map>
#include <unordered_map>
#include <unordered_set>

#include "labeling/multiview_internal.h"

namespace suitcap {

using labeling_internal::CameraCentres;
using labeling_internal::Contains;
using labeling_internal::InsideMargin;
using labeling_internal::Nearest;
using labeling_internal::NearestDetection;
using labeling_internal::PlaneNormal;

bool TemporalOptions::Check(std::string* error) const {
  if (window < 1 || window > 100) {
    *error = "'window': must be in [1, 100] (frames before and after)";
    return false;
  }
  if (!(radius_mm > 0)) {
    *error = "'radius_mm': must be > 0";
    return false;
  }
  if (min_support < 3) {
    *error = "'min_support': must be >= 3 (a rigid motion needs three points)";
    return false;
  }
  if (!(max_fit_mm > 0)) {
    *error = "'max_fit_mm': must be > 0";
    return false;
  }
  if (!(search_px > 0)) {
    *error = "'search_px': must be > 0";
    return false;
  }
  if (!(isolation_px >= search_px)) {
    *error = "'isolation_px': must be >= search_px";
    return false;
  }
  if (min_neighbours < 0 || min_neighbours > 4) {
    *error = "'min_neighbours': must be in [0, 4]";
    return false;
  }
  if (!(max_px > 0)) {
    *error = "'max_px': must be > 0";
    return false;
  }
  if (!(max_error_mm > 0)) {
    *error = "'max_error_mm': must be > 0";
    return false;
  }
  if (!(same_camera_px >= 0 && same_camera_px <= isolation_px)) {
    *error = "'same_camera_px': must be in [0, isolation_px] (0: off)";
    return false;
  }
  return true;
}

OptionBinder<TemporalOptions> TemporalOptions::Binder() {
  OptionBinder<TemporalOptions> b;
  b.Add("enabled", &TemporalOptions::enabled,
        "carry labels between frames: corners with a point in a nearby frame but none in this one are "
        "predicted by the motion of their neighbours, found in the images and triangulated (needs "
        "multiview.enabled)")
      .Add("window", &TemporalOptions::window, "... from the frames this many before and after")
      .Add("radius_mm", &TemporalOptions::radius_mm,
           "... moved as the points within this distance of it that both frames have")
      .Add("min_support", &TemporalOptions::min_support, "... at least this many of them")
      .Add("max_fit_mm", &TemporalOptions::max_fit_mm, "... moving rigidly to within this RMS residual")
      .Add("search_px", &TemporalOptions::search_px,
           "a candidate detection lies within this many pixels of the prediction's projection")
      .Add("isolation_px", &TemporalOptions::isolation_px, "... and is the only detection within this")
      .Add("min_neighbours", &TemporalOptions::min_neighbours,
           "... with at least this many grid neighbours projecting onto other detections at its offset (0-4)")
      .Add("max_px", &TemporalOptions::max_px, "a propagated point's largest mean reprojection error")
      .Add("max_error_mm", &TemporalOptions::max_error_mm, "... and its largest distance from the prediction")
      .Add(
          "same_camera_px", &TemporalOptions::same_camera_px,
          "a camera that labeled an id in a nearby frame labels the detection within this many pixels of its "
          "point's projection here, alone within isolation_px (0: off)");
  return b;
}

TemporalCounts& TemporalCounts::operator+=(const TemporalCounts& o) {
  predicted += o.predicted;
  few_support += o.few_support;
  bad_fit += o.bad_fit;
  proposed += o.proposed;
  points_added += o.points_added;
  labels_added += o.labels_added;
  check_added += o.check_added;
  seen_added += o.seen_added;
  misaligned_dropped += o.misaligned_dropped;
  return *this;
}

CompletionProposals ProposeFromOtherFrames(const Rig& rig,
                                           const std::vector<std::vector<CornerId>>& neighbours,
                                           const std::vector<const std::vector<Point3>*>& sources,
                                           const std::vector<Point3>& points,
                                           const std::vector<ViewLabels>& views, const TemporalOptions& opt,
                                           const MultiviewOptions& mv, TemporalCounts* counts) {
  CompletionProposals out;
  std::unordered_map<int, size_t> point_of;
  for (size_t i = 0; i < points.size(); ++i) point_of[points[i].corner_id] = i;
  const std::vector<Eigen::Vector3d> centers = CameraCentres(rig);

  // Per view: what it labeled, and this frame's points as it sees them (for the occlusion test).
  struct ViewState {
    std::unordered_map<int, int> det_of_id;
    std::unordered_set<int> labeled_det;
    std::vector<Eigen::Vector2d> uv;  // projections of `points` (NaN where none)
    std::vector<double> depth;
  };
  std::vector<ViewState> vs(views.size());
  for (size_t v = 0; v < views.size(); ++v) {
    for (const auto& [d, id] : views[v].labels) {
      vs[v].det_of_id[id] = d;
      vs[v].labeled_det.insert(d);
    }
    const Camera& cam = rig[views[v].camera];
    vs[v].uv.assign(points.size(), Eigen::Vector2d::Constant(std::numeric_limits<double>::quiet_NaN()));
    vs[v].depth.resize(points.size());
    for (size_t i = 0; i < points.size(); ++i) {
      Eigen::Vector2d u;
      if (cam.Project(points[i].xyz_mm, &u) && u.allFinite()) vs[v].uv[i] = u;
      vs[v].depth[i] = (points[i].xyz_mm - centers[views[v].camera]).norm();
    }
  }

  std::unordered_set<int> done;
  for (const std::vector<Point3>* src : sources) {
    std::unordered_map<int, size_t> source_of;
    for (size_t k = 0; k < src->size(); ++k) source_of[(*src)[k].corner_id] = k;
    std::vector<size_t> both;  // source points that this frame has too
    for (size_t k = 0; k < src->size(); ++k)
      if (point_of.count((*src)[k].corner_id)) both.push_back(k);
    for (const Point3& sp : *src) {
      const int id = sp.corner_id;
      if (point_of.count(id) || done.count(id)) continue;
      if (id < 0 || id >= static_cast<int>(neighbours.size())) continue;
      // The motion of the neighbourhood: a rigid fit of the support points from the source to this frame.
      std::vector<size_t> support;
      for (size_t k : both)
        if (((*src)[k].xyz_mm - sp.xyz_mm).norm() < opt.radius_mm) support.push_back(k);
      if (static_cast<int>(support.size()) < opt.min_support) {
        ++counts->few_support;
        continue;
      }
      Eigen::Matrix3Xd a(3, support.size()), b(3, support.size());
      for (size_t s = 0; s < support.size(); ++s) {
        a.col(s) = (*src)[support[s]].xyz_mm;
        b.col(s) = points[point_of.at((*src)[support[s]].corner_id)].xyz_mm;
      }
      const Eigen::Matrix4d T = Eigen::umeyama(a, b, false);
      const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
      const Eigen::Vector3d t = T.topRightCorner<3, 1>();
      const Eigen::Matrix3Xd moved = (R * a).colwise() + t;
      const double rms = std::sqrt((moved - b).colwise().squaredNorm().mean());
      if (!(rms <= opt.max_fit_mm)) {
        ++counts->bad_fit;
        continue;
      }
      ++counts->predicted;
      const Eigen::Vector3d X = R * sp.xyz_mm + t;
      Eigen::Vector3d towards = Eigen::Vector3d::Zero();
      for (int c : sp.cameras) towards += (centers[c] - X).normalized();
      std::vector<Eigen::Vector3d> plane{X};
      for (Eigen::Index s = 0; s < moved.cols(); ++s) plane.push_back(moved.col(s));
      Eigen::Vector3d normal = Eigen::Vector3d::Zero();
      const bool have_normal = PlaneNormal(plane, towards, &normal);
      if (mv.min_cos > -1 && !have_normal) continue;
      // The grid neighbours where this frame has them, else where the source's move to.
      std::vector<Eigen::Vector3d> nb;
      for (CornerId q : neighbours[id]) {
        const auto here = point_of.find(q);
        if (here != point_of.end()) {
          nb.push_back(points[here->second].xyz_mm);
          continue;
        }
        const auto there = source_of.find(q);
        if (there != source_of.end()) nb.push_back(R * (*src)[there->second].xyz_mm + t);
      }

      std::vector<std::pair<int, int>> found;  // (view, detection)
      for (size_t v = 0; v < views.size(); ++v) {
        const auto have = vs[v].det_of_id.find(id);
        if (have != vs[v].det_of_id.end()) {
          found.emplace_back(static_cast<int>(v), have->second);
          continue;
        }
        const int c = views[v].camera;
        const Camera& cam = rig[c];
        const std::vector<Corner>& det = *views[v].corners;
        if (mv.min_cos > -1 && !(normal.dot((centers[c] - X).normalized()) >= mv.min_cos)) continue;
        Eigen::Vector2d u;
        if (!cam.Project(X, &u) || !u.allFinite()) continue;
        if (!InsideMargin(u.x(), u.y(), cam.width(), cam.height(), mv.border_px)) continue;
        const Nearest near = NearestDetection(det, u, opt.isolation_px);
        const int best = near.index;
        if (best < 0 || near.within != 1 || !(near.distance <= opt.search_px) ||
            vs[v].labeled_det.count(best))
          continue;
        const Eigen::Vector2d at(det[best].x, det[best].y);
        // The neighbours' projections, moved by the candidate's offset, land on other detections.
        if (opt.min_neighbours > 0) {
          const Eigen::Vector2d offset = at - u;
          int on = 0;
          for (const Eigen::Vector3d& q : nb) {
            Eigen::Vector2d uq;
            if (!cam.Project(q, &uq) || !uq.allFinite()) continue;
            uq += offset;
            for (size_t j = 0; j < det.size(); ++j) {
              if (static_cast<int>(j) == best) continue;
              if (std::hypot(det[j].x - uq.x(), det[j].y - uq.y()) <= mv.neighbour_px) {
                ++on;
                break;
              }
            }
          }
          if (on < opt.min_neighbours) continue;
        }
        // No point of this frame nearer the camera projects onto the candidate.
        const double depth = (X - centers[c]).norm();
        bool hidden = false;
        for (size_t i = 0; i < points.size() && !hidden; ++i) {
          const Eigen::Vector2d& up = vs[v].uv[i];
          hidden =
              up.allFinite() && (up - at).norm() <= mv.drop_px && vs[v].depth[i] < depth - mv.occluder_mm;
        }
        if (hidden) continue;
        found.emplace_back(static_cast<int>(v), best);
      }
      if (found.size() < 2) continue;
      ++counts->proposed;
      done.insert(id);
      for (const auto& [v, d] : found) {
        Observation o;
        o.corner_id = id;
        o.camera = views[v].camera;
        o.pixel = Eigen::Vector2d((*views[v].corners)[d].x, (*views[v].corners)[d].y);
        out.observations.push_back(o);
        out.view_det.emplace_back(v, d);
      }
      out.predicted[id] = X;
      out.max_error_mm[id] = opt.max_error_mm;
    }
  }
  return out;
}

int LabelSeenBefore(const Rig& rig, const std::vector<Point3>& points, const std::vector<std::set<int>>& seen,
                    const TemporalOptions& opt, const MultiviewOptions& mv, std::vector<ViewLabels>* views) {
  if (!(opt.same_camera_px > 0)) return 0;
  const std::vector<Eigen::Vector3d> centers = CameraCentres(rig);
  int added = 0;
  for (size_t v = 0; v < views->size() && v < seen.size(); ++v) {
    ViewLabels& view = (*views)[v];
    const Camera& cam = rig[view.camera];
    const std::vector<Corner>& det = *view.corners;
    std::unordered_set<int> labeled_det, labeled_id;
    for (const auto& [d, id] : view.labels) {
      labeled_det.insert(d);
      labeled_id.insert(id);
    }
    std::vector<Eigen::Vector2d> uv(points.size(),
                                    Eigen::Vector2d::Constant(std::numeric_limits<double>::quiet_NaN()));
    std::vector<double> depth(points.size());
    for (size_t i = 0; i < points.size(); ++i) {
      Eigen::Vector2d u;
      if (cam.Project(points[i].xyz_mm, &u) && u.allFinite()) uv[i] = u;
      depth[i] = (points[i].xyz_mm - centers[view.camera]).norm();
    }
    std::map<int, std::vector<int>> proposals;  // detection -> ids
    for (size_t i = 0; i < points.size(); ++i) {
      const Point3& p = points[i];
      if (!seen[v].count(p.corner_id) || labeled_id.count(p.corner_id)) continue;
      if (Contains(p.rejected_cameras, view.camera) || !uv[i].allFinite()) continue;
      if (!InsideMargin(uv[i].x(), uv[i].y(), cam.width(), cam.height(), mv.border_px)) continue;
      const Nearest near = NearestDetection(det, uv[i], opt.isolation_px);
      const int best = near.index;
      if (best < 0 || near.within != 1 || !(near.distance <= opt.same_camera_px) || labeled_det.count(best))
        continue;
      const Eigen::Vector2d at(det[best].x, det[best].y);
      bool hidden = false;
      for (size_t k = 0; k < points.size() && !hidden; ++k)
        hidden =
            uv[k].allFinite() && (uv[k] - at).norm() <= mv.drop_px && depth[k] < depth[i] - mv.occluder_mm;
      if (!hidden) proposals[best].push_back(p.corner_id);
    }
    for (const auto& [j, ids] : proposals) {
      if (ids.size() != 1) continue;
      view.labels.emplace_back(j, ids[0]);
      ++added;
    }
    std::sort(view.labels.begin(), view.labels.end());
  }
  return added;
}

}  // namespace suitcap
