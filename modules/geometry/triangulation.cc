#include "geometry/triangulation.h"

#include <ceres/ceres.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>

namespace suitcap {
namespace {

// Residual of one camera, with mrcal's gradient.
class ReprojectionCost : public ceres::SizedCostFunction<2, 3> {
 public:
  ReprojectionCost(const Camera* cam, Eigen::Vector2d q) : cam_(cam), q_(std::move(q)) {}
  bool Evaluate(double const* const* params, double* residuals, double** jacobians) const override {
    const Eigen::Vector3d p(params[0][0], params[0][1], params[0][2]);
    Eigen::Vector2d q;
    Eigen::Matrix<double, 2, 3> J;
    const bool in_front = cam_->Project(p, &q, jacobians ? &J : nullptr);
    if (!in_front || !q.allFinite()) return false;
    residuals[0] = q.x() - q_.x();
    residuals[1] = q.y() - q_.y();
    if (jacobians && jacobians[0]) {
      Eigen::Map<Eigen::Matrix<double, 2, 3, Eigen::RowMajor>> jac(jacobians[0]);
      jac = J;
    }
    return true;
  }

 private:
  const Camera* cam_;
  Eigen::Vector2d q_;
};

}  // namespace

bool LinearTriangulate(const std::vector<RayObservation>& obs, Eigen::Vector3d* point_mm) {
  if (obs.size() < 2) return false;
  Eigen::MatrixXd A(3 * obs.size(), 3);
  Eigen::VectorXd b(3 * obs.size());
  for (size_t i = 0; i < obs.size(); ++i) {
    const Eigen::Vector3d d = obs[i].camera->Unproject(obs[i].pixel);
    Eigen::Matrix3d D;
    D << 0, -d.z(), d.y(), d.z(), 0, -d.x(), -d.y(), d.x(), 0;
    A.block<3, 3>(3 * i, 0) = D * obs[i].camera->rotation();
    b.segment<3>(3 * i) = -D * obs[i].camera->translation();
  }
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(A, Eigen::ComputeThinU | Eigen::ComputeThinV);
  const auto& s = svd.singularValues();
  if (s(2) <= 1e-12 * s(0)) return false;
  *point_mm = svd.solve(b);
  return point_mm->allFinite();
}

bool RefineTriangulation(const std::vector<RayObservation>& obs, Eigen::Vector3d* point_mm,
                         int max_iterations) {
  // A start behind a camera (inconsistent, e.g. mislabeled, observations) cannot be refined; say so here
  // instead of letting Ceres fail its first evaluation (which it reports on stderr).
  for (const RayObservation& o : obs) {
    Eigen::Vector2d q;
    if (!o.camera->Project(*point_mm, &q) || !q.allFinite()) return false;
  }
  double x[3] = {point_mm->x(), point_mm->y(), point_mm->z()};
  ceres::Problem::Options popts;
  popts.cost_function_ownership = ceres::TAKE_OWNERSHIP;
  ceres::Problem problem(popts);
  for (const RayObservation& o : obs) {
    problem.AddResidualBlock(new ReprojectionCost(o.camera, o.pixel), nullptr, x);
  }
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::DENSE_QR;
  options.max_num_iterations = max_iterations;
  options.logging_type = ceres::SILENT;
  options.minimizer_progress_to_stdout = false;
  options.num_threads = 1;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  if (!summary.IsSolutionUsable()) return false;
  const Eigen::Vector3d refined(x[0], x[1], x[2]);
  if (!refined.allFinite()) return false;
  *point_mm = refined;
  return true;
}

std::vector<double> ReprojectionErrors(const std::vector<RayObservation>& obs,
                                       const Eigen::Vector3d& point_mm) {
  std::vector<double> out;
  out.reserve(obs.size());
  for (const RayObservation& o : obs) {
    Eigen::Vector2d q;
    if (!o.camera->Project(point_mm, &q) || !q.allFinite()) {
      out.push_back(std::numeric_limits<double>::infinity());
    } else {
      out.push_back((q - o.pixel).norm());
    }
  }
  return out;
}

double IqrUpperFence(std::vector<double> v, double k) {
  if (v.empty()) return std::numeric_limits<double>::infinity();
  std::sort(v.begin(), v.end());
  auto quantile = [&](double p) {
    const double pos = p * (v.size() - 1);
    const size_t lo = static_cast<size_t>(std::floor(pos));
    const size_t hi = std::min(lo + 1, v.size() - 1);
    return v[lo] + (pos - lo) * (v[hi] - v[lo]);
  };
  const double q1 = quantile(0.25), q3 = quantile(0.75);
  return q3 + k * (q3 - q1);
}

}  // namespace suitcap
