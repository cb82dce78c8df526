// Triangulators.
//
// `ransac` (paper §3.2 "Error filtering"): for a corner seen by cameras C_i,
// reconstruct it from every camera pair (Linear-LS + Ceres refinement), keep
// the pair whose point has the lowest reprojection error averaged over all of
// C_i, flag cameras whose error is above the 1.5 x IQR fence (and above
// `outlier_floor_px`), re-triangulate from the rest, and discard the point if
// its mean reprojection error exceeds 1.5 px.
//
// `dlt` (baseline): Linear-LS from all cameras, no refinement, no filtering.
//
// Built twice: SUITCAP_TRIANGULATOR_RANSAC selects ransac.
#include <algorithm>
#include <map>
#include <numeric>

#include "geometry/triangulation.h"
#include "stages/plugin_sdk.h"

namespace suitcap {
namespace {

class PointTriangulator : public Triangulator {
 public:
  struct Options {
    // Least cameras for a point.
    int min_cameras = 2;
#ifdef SUITCAP_TRIANGULATOR_RANSAC
    // Paper: the 1.5 x IQR rule on reprojection errors.
    double iqr_factor = 1.5;
    // A camera is only an outlier if its error also exceeds this (px): with
    // sub-pixel errors everywhere the IQR fence alone would reject inliers.
    double outlier_floor_px = 1.0;
    // Paper: discard points whose mean reprojection error exceeds 1.5 px.
    double max_mean_reproj_px = 1.5;
    // Ceres iterations of the non-linear refinement.
    int max_iterations = 20;
#else
    // Discard points whose mean reprojection error exceeds this (0 = keep all).
    double max_mean_reproj_px = 0;
#endif

    bool Check(std::string* error) const {
      if (min_cameras < 2) {
        *error = "'min_cameras': must be >= 2";
        return false;
      }
      if (!(max_mean_reproj_px >= 0)) {
        *error = "'max_mean_reproj_px': must be >= 0";
        return false;
      }
#ifdef SUITCAP_TRIANGULATOR_RANSAC
      if (!(iqr_factor > 0)) {
        *error = "'iqr_factor': must be > 0";
        return false;
      }
      if (!(outlier_floor_px >= 0)) {
        *error = "'outlier_floor_px': must be >= 0";
        return false;
      }
      if (max_iterations < 0) {
        *error = "'max_iterations': must be >= 0";
        return false;
      }
#endif
      return true;
    }
  };

  static OptionBinder<Options> Binder() {
    OptionBinder<Options> b;
    b.Add("min_cameras", &Options::min_cameras, "least cameras for a point");
#ifdef SUITCAP_TRIANGULATOR_RANSAC
    b.Add("iqr_factor", &Options::iqr_factor, "paper: 1.5 x IQR outlier rule")
        .Add("outlier_floor_px", &Options::outlier_floor_px,
             "an outlier camera's error is at least this (px)")
        .Add("max_mean_reproj_px", &Options::max_mean_reproj_px,
             "paper: discard points above 1.5 px mean error")
        .Add("max_iterations", &Options::max_iterations, "Ceres iterations");
#else
    b.Add("max_mean_reproj_px", &Options::max_mean_reproj_px,
          "discard points above this mean error (0: keep all)");
#endif
    return b;
  }

  explicit PointTriangulator(const Options& o) : o_(o) {}

  std::vector<Point3> Triangulate(const Rig& rig, const std::vector<Observation>& observations) override {
    std::map<int, std::vector<const Observation*>> by_id;
    for (const Observation& ob : observations) {
      if (ob.camera < 0 || ob.camera >= static_cast<int>(rig.size())) {
        throw Error("observation of corner " + std::to_string(ob.corner_id) + " names camera " +
                    std::to_string(ob.camera) + " but the rig has " + std::to_string(rig.size()));
      }
      if (!ob.pixel.allFinite()) {
        throw Error("observation of corner " + std::to_string(ob.corner_id) + " in camera " +
                    rig[ob.camera].name() + " is not finite");
      }
      by_id[ob.corner_id].push_back(&ob);
    }
    std::vector<Point3> out;
    for (auto& [id, obs] : by_id) {
      std::sort(obs.begin(), obs.end(), [](auto* a, auto* b) { return a->camera < b->camera; });
      for (size_t i = 1; i < obs.size(); ++i) {
        if (obs[i]->camera == obs[i - 1]->camera) {
          throw Error("corner " + std::to_string(id) + " observed twice in camera " +
                      rig[obs[i]->camera].name());
        }
      }
      if (static_cast<int>(obs.size()) < o_.min_cameras) continue;
      Point3 p;
      if (Solve(rig, id, obs, &p)) out.push_back(std::move(p));
    }
    return out;
  }

 private:
  static std::vector<RayObservation> Rays(const Rig& rig, const std::vector<const Observation*>& obs) {
    std::vector<RayObservation> rays;
    for (const Observation* o : obs) rays.push_back({&rig[o->camera], o->pixel});
    return rays;
  }

  static double Mean(const std::vector<double>& v) {
    return v.empty() ? 0 : std::accumulate(v.begin(), v.end(), 0.0) / v.size();
  }

  bool Finish(int id, const std::vector<const Observation*>& used, const std::vector<RayObservation>& rays,
              const Eigen::Vector3d& x, std::vector<int> rejected, Point3* p) const {
    const std::vector<double> err = ReprojectionErrors(rays, x);
    const double mean = Mean(err);
    if (!std::isfinite(mean)) return false;
    if (o_.max_mean_reproj_px > 0 && mean > o_.max_mean_reproj_px) return false;
    p->corner_id = id;
    p->xyz_mm = x;
    p->mean_reproj_px = mean;
    p->residuals_px = err;
    p->cameras.clear();
    for (const Observation* o : used) p->cameras.push_back(o->camera);
    p->rejected_cameras = std::move(rejected);
    return true;
  }

#ifdef SUITCAP_TRIANGULATOR_RANSAC
  bool Solve(const Rig& rig, int id, const std::vector<const Observation*>& obs, Point3* p) const {
    const std::vector<RayObservation> all = Rays(rig, obs);
    Eigen::Vector3d best = Eigen::Vector3d::Zero();
    double best_err = std::numeric_limits<double>::infinity();
    for (size_t a = 0; a < all.size(); ++a) {
      for (size_t b = a + 1; b < all.size(); ++b) {
        const std::vector<RayObservation> pair = {all[a], all[b]};
        Eigen::Vector3d x;
        if (!LinearTriangulate(pair, &x)) continue;
        RefineTriangulation(pair, &x, o_.max_iterations);
        const double e = Mean(ReprojectionErrors(all, x));
        if (e < best_err) {
          best_err = e;
          best = x;
        }
      }
    }
    if (!std::isfinite(best_err)) return false;
    std::vector<const Observation*> inliers;
    std::vector<int> rejected;
    const std::vector<double> err = ReprojectionErrors(all, best);
    // The IQR rule needs at least three cameras; with two, only the mean
    // error bound below applies (paper).
    const double fence = all.size() >= 3 ? std::max(IqrUpperFence(err, o_.iqr_factor), o_.outlier_floor_px)
                                         : std::numeric_limits<double>::infinity();
    for (size_t k = 0; k < all.size(); ++k) {
      if (err[k] > fence) {
        rejected.push_back(obs[k]->camera);
      } else {
        inliers.push_back(obs[k]);
      }
    }
    if (static_cast<int>(inliers.size()) < o_.min_cameras) return false;
    const std::vector<RayObservation> rays = Rays(rig, inliers);
    Eigen::Vector3d x = best;
    if (LinearTriangulate(rays, &x)) {
      RefineTriangulation(rays, &x, o_.max_iterations);
    } else {
      x = best;
    }
    return Finish(id, inliers, rays, x, std::move(rejected), p);
  }
#else
  bool Solve(const Rig& rig, int id, const std::vector<const Observation*>& obs, Point3* p) const {
    const std::vector<RayObservation> rays = Rays(rig, obs);
    Eigen::Vector3d x;
    if (!LinearTriangulate(rays, &x)) return false;
    return Finish(id, obs, rays, x, {}, p);
  }
#endif

  Options o_;
};

}  // namespace
}  // namespace suitcap

#ifdef SUITCAP_TRIANGULATOR_RANSAC
SUITCAP_TRIANGULATOR_PLUGIN(suitcap::PointTriangulator, "ransac", "1.0.0",
                            "paper 3.2: all-pairs + 1.5 IQR camera outliers + Ceres refine, 1.5 px bound")
#else
SUITCAP_TRIANGULATOR_PLUGIN(suitcap::PointTriangulator, "dlt", "1.0.0",
                            "Linear-LS from all cameras, no refinement or filtering (baseline)")
#endif
