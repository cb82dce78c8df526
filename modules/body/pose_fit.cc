#include "body/pose_fit.h"

#include <ceres/ceres.h>

#include <Eigen/SVD>
#include <cmath>
#include <memory>
#include <set>

#include "util/error.h"

namespace suitcap {
namespace {

// A Ceres Jacobian block (row-major 3 x 3).
using Mat3Map = Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>;

Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d k;
  k << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return k;
}

// Left Jacobian of SO(3): exp(θ + δ) ≈ exp(J_l(θ) δ) exp(θ).
Eigen::Matrix3d LeftJacobian(const Eigen::Vector3d& r) {
  const double t2 = r.squaredNorm();
  const Eigen::Matrix3d k = Skew(r);
  double a, b;  // (1 − cos t)/t², (t − sin t)/t³
  if (t2 < 1e-10) {
    a = 0.5 - t2 / 24;
    b = 1.0 / 6 - t2 / 120;
  } else {
    const double t = std::sqrt(t2);
    a = (1 - std::cos(t)) / t2;
    b = (t - std::sin(t)) / (t2 * t);
  }
  return Eigen::Matrix3d::Identity() + a * k + b * k * k;
}

// Parameters: [t (3) | θ_0 (3) | θ_1 (3) | ...], one Ceres block each.
struct PoseState {
  const ActorModel* model = nullptr;
  std::vector<double> params;
  JointWorld world;
  std::vector<Eigen::Matrix3d> parent_rotation;  // Rw of each joint's parent (I for the root)
  std::vector<Eigen::Matrix3d> left_jacobian;

  double* translation() { return params.data(); }
  double* rotation(int j) { return params.data() + 3 + 3 * j; }

  ActorPose Pose() const {
    ActorPose p = ActorPose::Identity(model->num_joints());
    p.root_translation_mm = Eigen::Vector3d(params[0], params[1], params[2]);
    for (int j = 0; j < model->num_joints(); ++j)
      p.rotations[j] = Eigen::Vector3d::Map(params.data() + 3 + 3 * j);
    return p;
  }
  void Update() {
    const ActorPose p = Pose();
    world = PoseJoints(*model, p);
    const int m = model->num_joints();
    parent_rotation.resize(m);
    left_jacobian.resize(m);
    for (int j = 0; j < m; ++j) {
      const int par = model->joints()[j].parent;
      parent_rotation[j] = par < 0 ? Eigen::Matrix3d::Identity() : world.rotation[par];
      left_jacobian[j] = LeftJacobian(p.rotations[j]);
    }
  }
};

class PoseCallback : public ceres::EvaluationCallback {
 public:
  explicit PoseCallback(PoseState* s) : s_(s) {}
  // 16 joints: recomputing everything is cheaper than tracking what changed.
  void PrepareForEvaluation(bool /*evaluate_jacobians*/, bool /*new_evaluation_point*/) override {
    s_->Update();
  }

 private:
  PoseState* s_;
};

// r = Σ_j w_j (Rw_j (ṽ − J_j) + o_j) − x; blocks: t, then θ_b for every joint
// b that is an ancestor-or-self of a joint influencing the vertex.
class PointCost : public ceres::CostFunction {
 public:
  PointCost(const PoseState* s, int vertex, const Eigen::Vector3d& x, std::vector<int> blocks)
      : s_(s), x_(x), blocks_(std::move(blocks)) {
    const ActorModel& m = *s->model;
    rest_ = m.rest_vertices().row(vertex).transpose();
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(m.weights(), vertex); it; ++it) {
      if (it.value() != 0) influences_.push_back({static_cast<int>(it.col()), it.value()});
    }
    // For each block b: the influences whose joint descends from b.
    for (int b : blocks_) {
      std::vector<int> under;
      for (size_t k = 0; k < influences_.size(); ++k) {
        for (int j = influences_[k].first; j >= 0; j = m.joints()[j].parent) {
          if (j == b) {
            under.push_back(static_cast<int>(k));
            break;
          }
        }
      }
      below_.push_back(std::move(under));
    }
    set_num_residuals(3);
    mutable_parameter_block_sizes()->assign(1 + blocks_.size(), 3);
  }

  bool Evaluate(double const* const* /*parameters*/, double* residuals, double** jacobians) const override {
    // The parameter values are the user's blocks; the callback has already
    // turned them into joint transforms.
    const ActorModel& m = *s_->model;
    Eigen::Vector3d r = -x_;
    double wsum = 0;
    q_.resize(influences_.size());
    for (size_t k = 0; k < influences_.size(); ++k) {
      const auto [j, w] = influences_[k];
      q_[k] = s_->world.rotation[j] * (rest_ - m.joints()[j].rest_mm) + s_->world.position[j];
      r += w * q_[k];
      wsum += w;
    }
    Eigen::Vector3d::Map(residuals) = r;
    if (jacobians == nullptr) return true;
    if (jacobians[0] != nullptr) {
      Mat3Map{jacobians[0]} = wsum * Eigen::Matrix3d::Identity();
    }
    for (size_t bi = 0; bi < blocks_.size(); ++bi) {
      if (jacobians[bi + 1] == nullptr) continue;
      const int b = blocks_[bi];
      Eigen::Matrix3d sk = Eigen::Matrix3d::Zero();
      for (int k : below_[bi]) sk += influences_[k].second * Skew(q_[k] - s_->world.position[b]);
      Mat3Map{jacobians[bi + 1]} = -sk * s_->parent_rotation[b] * s_->left_jacobian[b];
    }
    return true;
  }

 private:
  const PoseState* s_;
  Eigen::Vector3d x_;
  Eigen::Vector3d rest_;
  std::vector<int> blocks_;
  std::vector<std::pair<int, double>> influences_;
  std::vector<std::vector<int>> below_;
  mutable std::vector<Eigen::Vector3d>
      q_;  // scratch (one cost per residual block: no sharing across threads)
};

// sqrt(λ) (θ − θ⁰).
class PriorCost : public ceres::SizedCostFunction<3, 3> {
 public:
  PriorCost(const Eigen::Vector3d& start, double weight) : start_(start), s_(std::sqrt(weight)) {}
  bool Evaluate(double const* const* p, double* residuals, double** jacobians) const override {
    Eigen::Vector3d::Map(residuals) = s_ * (Eigen::Vector3d::Map(p[0]) - start_);
    if (jacobians != nullptr && jacobians[0] != nullptr) {
      Mat3Map{jacobians[0]} = s_ * Eigen::Matrix3d::Identity();
    }
    return true;
  }

 private:
  Eigen::Vector3d start_;
  double s_;
};

// The Ceres problem of one frame's fit: parameter blocks [t, θ_0, ...] in
// `state`, one residual block per point (`point_blocks`), priors.
struct PoseProblem {
  PoseState state;
  PoseCallback callback{&state};
  std::unique_ptr<ceres::Problem> problem;
  std::vector<ceres::ResidualBlockId> point_blocks;

  PoseProblem(const ActorModel& model, const std::vector<int>& vertices, const Eigen::MatrixX3d& points,
              const ActorPose& start, double huber_mm, double pose_prior) {
    const int m = model.num_joints();
    state.model = &model;
    state.params.resize(3 + 3 * m);
    Eigen::Vector3d::Map(state.translation()) = start.root_translation_mm;
    for (int j = 0; j < m; ++j) Eigen::Vector3d::Map(state.rotation(j)) = start.rotations[j];
    ceres::Problem::Options po;
    po.evaluation_callback = &callback;
    problem = std::make_unique<ceres::Problem>(po);
    problem->AddParameterBlock(state.translation(), 3);
    for (int j = 0; j < m; ++j) problem->AddParameterBlock(state.rotation(j), 3);
    // One Huber loss object per residual block (the problem owns each).
    std::vector<bool> used(m, false);
    for (size_t k = 0; k < vertices.size(); ++k) {
      std::set<int> anc;
      for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(model.weights(), vertices[k]); it;
           ++it) {
        if (it.value() == 0) continue;
        for (int j = static_cast<int>(it.col()); j >= 0; j = model.joints()[j].parent) anc.insert(j);
      }
      std::vector<int> blocks(anc.begin(), anc.end());
      std::vector<double*> ptrs = {state.translation()};
      for (int b : blocks) {
        ptrs.push_back(state.rotation(b));
        used[b] = true;
      }
      point_blocks.push_back(
          problem->AddResidualBlock(new PointCost(&state, vertices[k], points.row(k).transpose(), blocks),
                                    huber_mm > 0 ? new ceres::HuberLoss(huber_mm) : nullptr, ptrs));
    }
    for (int j = 0; j < m; ++j) {
      if (pose_prior > 0) {
        problem->AddResidualBlock(new PriorCost(start.rotations[j], pose_prior), nullptr, state.rotation(j));
      } else if (!used[j]) {
        problem->SetParameterBlockConstant(state.rotation(j));
      }
    }
  }
};

void CheckPoints(const ActorModel& model, const std::vector<int>& vertices, const Eigen::MatrixX3d& points,
                 const char* what) {
  if (points.rows() != static_cast<Eigen::Index>(vertices.size())) {
    throw Error(std::string(what) + ": " + std::to_string(points.rows()) + " points for " +
                std::to_string(vertices.size()) + " vertex ids");
  }
  for (size_t k = 0; k < vertices.size(); ++k) {
    if (vertices[k] < 0 || vertices[k] >= model.num_vertices()) {
      throw Error(std::string(what) + ": vertex id " + std::to_string(vertices[k]) + " out of range [0, " +
                  std::to_string(model.num_vertices()) + ")");
    }
    if (!points.row(k).allFinite()) {
      throw Error(std::string(what) + ": the point of vertex " + std::to_string(vertices[k]) +
                  " is not finite");
    }
  }
}

}  // namespace

bool PoseFitOptions::Check(std::string* error) const {
  if (!(huber_mm > 0)) {
    *error = "'huber_mm': must be > 0";
    return false;
  }
  if (!(pose_prior >= 0)) {
    *error = "'pose_prior': must be >= 0";
    return false;
  }
  if (max_iterations < 1) {
    *error = "'max_iterations': must be >= 1";
    return false;
  }
  if (num_threads < 1) {
    *error = "'threads': must be >= 1";
    return false;
  }
  return true;
}

Eigen::VectorXd PoseFitResiduals(const ActorModel& model, const std::vector<int>& vertices,
                                 const Eigen::MatrixX3d& points, const ActorPose& pose,
                                 Eigen::MatrixXd* jacobian) {
  CheckPoints(model, vertices, points, "PoseFitResiduals");
  const int m = model.num_joints();
  if (static_cast<int>(pose.rotations.size()) != m)
    throw Error("PoseFitResiduals: pose and model joints differ");
  if (vertices.empty()) {
    if (jacobian != nullptr) jacobian->resize(0, 3 + 3 * m);
    return Eigen::VectorXd();
  }
  PoseProblem pp(model, vertices, points, pose, 0, 0);
  ceres::Problem::EvaluateOptions eo;
  eo.apply_loss_function = false;
  eo.residual_blocks = pp.point_blocks;
  eo.parameter_blocks.push_back(pp.state.translation());
  for (int j = 0; j < m; ++j) eo.parameter_blocks.push_back(pp.state.rotation(j));
  std::vector<double> residuals;
  ceres::CRSMatrix crs;
  pp.problem->Evaluate(eo, nullptr, &residuals, nullptr, jacobian != nullptr ? &crs : nullptr);
  if (jacobian != nullptr) {
    jacobian->setZero(crs.num_rows, crs.num_cols);
    for (int r = 0; r < crs.num_rows; ++r)
      for (int e = crs.rows[r]; e < crs.rows[r + 1]; ++e) (*jacobian)(r, crs.cols[e]) = crs.values[e];
  }
  return Eigen::Map<const Eigen::VectorXd>(residuals.data(), static_cast<Eigen::Index>(residuals.size()));
}

double PoseRmsMm(const ActorModel& model, const ActorPose& pose, const std::vector<int>& vertices,
                 const Eigen::MatrixX3d& points) {
  CheckPoints(model, vertices, points, "PoseRmsMm");
  if (vertices.empty()) return 0;
  const Eigen::MatrixX3d v = Skin(model, pose);
  double s = 0;
  for (size_t k = 0; k < vertices.size(); ++k) s += (v.row(vertices[k]) - points.row(k)).squaredNorm();
  return std::sqrt(s / vertices.size());
}

ActorPose RigidStartPose(const ActorModel& model, const std::vector<int>& vertices,
                         const Eigen::MatrixX3d& points) {
  CheckPoints(model, vertices, points, "RigidStartPose");
  ActorPose pose = ActorPose::Identity(model.num_joints());
  if (vertices.empty()) return pose;
  Eigen::MatrixX3d rest(vertices.size(), 3);
  for (size_t k = 0; k < vertices.size(); ++k) rest.row(k) = model.rest_vertices().row(vertices[k]);
  const Eigen::Vector3d cr = rest.colwise().mean().transpose();
  const Eigen::Vector3d cx = points.colwise().mean().transpose();
  Eigen::Matrix3d r = Eigen::Matrix3d::Identity();
  if (vertices.size() >= 3) {
    const Eigen::Matrix3d h =
        (rest.rowwise() - cr.transpose()).transpose() * (points.rowwise() - cx.transpose());
    const Eigen::JacobiSVD<Eigen::Matrix3d> svd(h, Eigen::ComputeFullU | Eigen::ComputeFullV);
    Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
    d(2, 2) = (svd.matrixV() * svd.matrixU().transpose()).determinant() < 0 ? -1 : 1;
    r = svd.matrixV() * d * svd.matrixU().transpose();
  }
  // x = R ṽ + (cx − R cr) and A_root(ṽ) = R (ṽ − J0) + J0 + t.
  const int root = model.topological_order().front();
  const Eigen::Vector3d j0 = model.joints()[root].rest_mm;
  pose.rotations[root] = VectorFromRotation(r);
  pose.root_translation_mm = cx - r * cr - j0 + r * j0;
  return pose;
}

PoseFitResult FitPose(const ActorModel& model, const std::vector<int>& vertices,
                      const Eigen::MatrixX3d& points, const ActorPose& start, const PoseFitOptions& options) {
  std::string err;
  if (!options.Check(&err)) throw Error("pose fit option " + err);
  CheckPoints(model, vertices, points, "FitPose");
  if (static_cast<int>(start.rotations.size()) != model.num_joints()) {
    throw Error("FitPose: the start pose has " + std::to_string(start.rotations.size()) +
                " joints, the model " + std::to_string(model.num_joints()));
  }
  PoseFitResult result;
  result.num_points = static_cast<int>(vertices.size());
  result.initial_rms_mm = PoseRmsMm(model, start, vertices, points);
  if (vertices.empty()) {
    result.pose = start;
    result.converged = true;
    return result;
  }

  PoseProblem pp(model, vertices, points, start, options.huber_mm, options.pose_prior);
  ceres::Problem& problem = *pp.problem;
  PoseState& state = pp.state;

  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_NORMAL_CHOLESKY;
  so.max_num_iterations = options.max_iterations;
  so.num_threads = options.num_threads;
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;
  so.function_tolerance = 1e-10;
  so.parameter_tolerance = 1e-10;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);

  result.pose = state.Pose();
  result.iterations = static_cast<int>(summary.iterations.size());
  result.converged = summary.termination_type == ceres::CONVERGENCE;
  result.rms_mm = PoseRmsMm(model, result.pose, vertices, points);
  return result;
}

}  // namespace suitcap
