#include "body/pose_fit.h"

#include <ceres/ceres.h>

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <map>
#include <memory>

#include "util/error.h"
#include "util/parallel.h"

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
  // Rw_parent(j) · J_l(θ_j): ∂(rotation of j's subtree about p_j) / ∂θ_j.
  std::vector<Eigen::Matrix3d> rotation_jacobian;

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
    rotation_jacobian.resize(m);
    for (int j = 0; j < m; ++j) {
      const int par = model->joints()[j].parent;
      const Eigen::Matrix3d lj = LeftJacobian(p.rotations[j]);
      rotation_jacobian[j] = par < 0 ? lj : Eigen::Matrix3d(world.rotation[par] * lj);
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

// Points that depend on the same parameter blocks [t, θ_b for every joint b
// that is an ancestor-or-self of a joint influencing the point], in one
// residual block: a few dozen blocks per frame instead of one per point, so
// that Ceres' block-sparse normal equations run on large dense blocks.
//
// Point a's residual is r_a = Σ_j w_j (Rw_j (ṽ_a − J_j) + o_j) − x_a. With a
// Huber scale δ > 0 the block returns the robustified residual
// r̃_a = g(s_a) r_a, s_a = ‖r_a‖², g = sqrt(ρ(s)/s), ρ Ceres' HuberLoss(δ)
// (ρ = s for s ≤ δ², 2δ√s − δ² beyond), so ‖r̃_a‖² = ρ(s_a): the cost is the
// per-point Huber cost exactly, and the Jacobian is the exact one of r̃
// (∂r̃ = (g I + 2 g'(s) r rᵀ) ∂r).
class PointGroupCost : public ceres::CostFunction {
 public:
  struct Point {
    Eigen::Vector3d rest;
    Eigen::Vector3d x;
    std::vector<std::pair<int, double>> influences;  // (joint, weight), weight > 0
    std::vector<std::vector<int>> below;             // per block: the influences whose joint descends from it
  };

  PointGroupCost(const PoseState* s, std::vector<Point> points, std::vector<int> blocks, double huber_mm)
      : s_(s), points_(std::move(points)), blocks_(std::move(blocks)), huber_(huber_mm) {
    set_num_residuals(3 * static_cast<int>(points_.size()));
    mutable_parameter_block_sizes()->assign(1 + blocks_.size(), 3);
  }

  bool Evaluate(double const* const* /*parameters*/, double* residuals, double** jacobians) const override {
    // The parameter values are the user's blocks; the callback has already
    // turned them into joint transforms.
    const ActorModel& m = *s_->model;
    const JointWorld& w = s_->world;
    const int nb = static_cast<int>(blocks_.size());
    for (size_t a = 0; a < points_.size(); ++a) {
      const Point& p = points_[a];
      Eigen::Vector3d r = -p.x;
      double wsum = 0;
      q_.resize(p.influences.size());
      for (size_t k = 0; k < p.influences.size(); ++k) {
        const auto [j, wt] = p.influences[k];
        q_[k] = w.rotation[j] * (p.rest - m.joints()[j].rest_mm) + w.position[j];
        r += wt * q_[k];
        wsum += wt;
      }
      // Huber: g and C = g I + 2 g' r rᵀ (identity inside the quadratic zone).
      const double sq = r.squaredNorm();
      double g = 1;
      Eigen::Matrix3d c = Eigen::Matrix3d::Identity();
      const bool robust = huber_ > 0 && sq > huber_ * huber_;
      if (robust) {
        const double n = std::sqrt(sq);
        const double rho_over_s = 2 * huber_ / n - huber_ * huber_ / sq;
        g = std::sqrt(rho_over_s);
        // d(ρ/s)/ds = −δ s^(−3/2) + δ² s^(−2); g' = that / (2g).
        const double dg = (-huber_ / (sq * n) + huber_ * huber_ / (sq * sq)) / (2 * g);
        c = g * Eigen::Matrix3d::Identity() + 2 * dg * r * r.transpose();
      }
      Eigen::Vector3d::Map(residuals + 3 * a) = g * r;
      if (jacobians == nullptr) continue;
      // Row-major (3n x 3) blocks: point a's rows start at 9a.
      if (jacobians[0] != nullptr) Mat3Map{jacobians[0] + 9 * a} = wsum * c;
      for (int bi = 0; bi < nb; ++bi) {
        if (jacobians[bi + 1] == nullptr) continue;
        const int b = blocks_[bi];
        // ∂r/∂θ_b = −[Σ_k w_k (q_k − p_b)]_× Rw_parent(b) J_l(θ_b) over the influences below b.
        Eigen::Vector3d arm = Eigen::Vector3d::Zero();
        for (int k : p.below[bi]) arm += p.influences[k].second * (q_[k] - w.position[b]);
        const Eigen::Matrix3d jb = -Skew(arm) * s_->rotation_jacobian[b];
        if (robust) {
          Mat3Map{jacobians[bi + 1] + 9 * a} = c * jb;
        } else {
          Mat3Map{jacobians[bi + 1] + 9 * a} = jb;
        }
      }
    }
    return true;
  }

 private:
  const PoseState* s_;
  std::vector<Point> points_;
  std::vector<int> blocks_;
  double huber_;
  mutable std::vector<Eigen::Vector3d> q_;  // scratch (one problem per thread: no sharing)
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
// `state`, the points in groups of at most kGroupSize sharing their parameter
// blocks (`groups`: the point indices of each residual block, in order),
// priors.
struct PoseProblem {
  static constexpr size_t kGroupSize = 32;

  PoseState state;
  PoseCallback callback{&state};
  std::unique_ptr<ceres::Problem> problem;
  std::vector<ceres::ResidualBlockId> point_blocks;
  std::vector<std::vector<int>> groups;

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

    // Each point's blocks: the ancestors-or-self of its influencing joints
    // (a bit set over the joints), then the points grouped by that set.
    std::map<std::vector<bool>, std::vector<int>> by_blocks;
    std::vector<bool> used(m, false);
    for (size_t k = 0; k < vertices.size(); ++k) {
      std::vector<bool> anc(m, false);
      for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(model.weights(), vertices[k]); it;
           ++it) {
        if (it.value() == 0) continue;
        for (int j = static_cast<int>(it.col()); j >= 0 && !anc[j]; j = model.joints()[j].parent)
          anc[j] = true;
      }
      by_blocks[anc].push_back(static_cast<int>(k));
    }
    for (const auto& [anc, members] : by_blocks) {
      std::vector<int> blocks;
      for (int j = 0; j < m; ++j) {
        if (anc[j]) {
          blocks.push_back(j);
          used[j] = true;
        }
      }
      std::vector<double*> ptrs = {state.translation()};
      for (int b : blocks) ptrs.push_back(state.rotation(b));
      for (size_t first = 0; first < members.size(); first += kGroupSize) {
        const size_t last = std::min(members.size(), first + kGroupSize);
        std::vector<PointGroupCost::Point> pts;
        for (size_t e = first; e < last; ++e) {
          const int k = members[e];
          PointGroupCost::Point p;
          p.rest = model.rest_vertices().row(vertices[k]).transpose();
          p.x = points.row(k).transpose();
          for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(model.weights(), vertices[k]);
               it; ++it) {
            if (it.value() != 0) p.influences.push_back({static_cast<int>(it.col()), it.value()});
          }
          for (int b : blocks) {
            std::vector<int> under;
            for (size_t i = 0; i < p.influences.size(); ++i) {
              for (int j = p.influences[i].first; j >= 0; j = model.joints()[j].parent) {
                if (j == b) {
                  under.push_back(static_cast<int>(i));
                  break;
                }
              }
            }
            p.below.push_back(std::move(under));
          }
          pts.push_back(std::move(p));
        }
        groups.emplace_back(members.begin() + first, members.begin() + last);
        point_blocks.push_back(problem->AddResidualBlock(
            new PointGroupCost(&state, std::move(pts), blocks, huber_mm), nullptr, ptrs));
      }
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
                                 Eigen::MatrixXd* jacobian, double huber_mm) {
  CheckPoints(model, vertices, points, "PoseFitResiduals");
  const int m = model.num_joints();
  if (static_cast<int>(pose.rotations.size()) != m)
    throw Error("PoseFitResiduals: pose and model joints differ");
  if (vertices.empty()) {
    if (jacobian != nullptr) jacobian->resize(0, 3 + 3 * m);
    return Eigen::VectorXd();
  }
  PoseProblem pp(model, vertices, points, pose, huber_mm, 0);
  ceres::Problem::EvaluateOptions eo;
  eo.residual_blocks = pp.point_blocks;
  eo.parameter_blocks.push_back(pp.state.translation());
  for (int j = 0; j < m; ++j) eo.parameter_blocks.push_back(pp.state.rotation(j));
  std::vector<double> residuals;
  ceres::CRSMatrix crs;
  pp.problem->Evaluate(eo, nullptr, &residuals, nullptr, jacobian != nullptr ? &crs : nullptr);
  // Rows come group by group; put them back in `vertices` order.
  std::vector<int> row_of_point(vertices.size());
  int row = 0;
  for (const std::vector<int>& g : pp.groups) {
    for (int k : g) {
      row_of_point[k] = row;
      row += 3;
    }
  }
  Eigen::VectorXd out(3 * vertices.size());
  for (size_t k = 0; k < vertices.size(); ++k)
    for (int c = 0; c < 3; ++c) out[3 * k + c] = residuals[row_of_point[k] + c];
  if (jacobian != nullptr) {
    jacobian->setZero(crs.num_rows, crs.num_cols);
    for (size_t k = 0; k < vertices.size(); ++k) {
      for (int c = 0; c < 3; ++c) {
        const int r = row_of_point[k] + c;
        for (int e = crs.rows[r]; e < crs.rows[r + 1]; ++e)
          (*jacobian)(3 * k + c, crs.cols[e]) = crs.values[e];
      }
    }
  }
  return out;
}

double PoseFitCost(const ActorModel& model, const std::vector<int>& vertices, const Eigen::MatrixX3d& points,
                   const ActorPose& pose, double huber_mm) {
  CheckPoints(model, vertices, points, "PoseFitCost");
  if (static_cast<int>(pose.rotations.size()) != model.num_joints())
    throw Error("PoseFitCost: pose and model joints differ");
  if (vertices.empty()) return 0;
  PoseProblem pp(model, vertices, points, pose, huber_mm, 0);
  ceres::Problem::EvaluateOptions eo;
  eo.residual_blocks = pp.point_blocks;
  double cost = 0;
  pp.problem->Evaluate(eo, &cost, nullptr, nullptr, nullptr);
  return cost;
}

double PoseRmsMm(const ActorModel& model, const ActorPose& pose, const std::vector<int>& vertices,
                 const Eigen::MatrixX3d& points) {
  CheckPoints(model, vertices, points, "PoseRmsMm");
  if (vertices.empty()) return 0;
  const std::vector<Eigen::Affine3d> a = SkinningTransforms(model, pose);
  double s = 0;
  for (size_t k = 0; k < vertices.size(); ++k) {
    const Eigen::Vector3d v =
        BlendedTransform(model, a, vertices[k]) * model.rest_vertices().row(vertices[k]).transpose();
    s += (v - points.row(k).transpose()).squaredNorm();
  }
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
  // Block-sparse normal equations: the point groups touch a few joints each
  // (2.8x faster than the dense ones on ~1000 points, 16 joints).
  if (ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::EIGEN_SPARSE)) {
    so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
    so.sparse_linear_algebra_library_type = ceres::EIGEN_SPARSE;
  } else {
    so.linear_solver_type = ceres::DENSE_NORMAL_CHOLESKY;
  }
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

bool PoseTrackOptions::Check(std::string* error) const {
  if (!fit.Check(error)) return false;
  if (min_points < 1) {
    *error = "'min_points': must be >= 1";
    return false;
  }
  if (chunk_frames < 1) {
    *error = "'pose_chunk': must be >= 1";
    return false;
  }
  if (num_threads < 1) {
    *error = "'threads': must be >= 1";
    return false;
  }
  return true;
}

// A frame started from the rigid alignment gets this many times the
// iterations of a warm-started one (once per chunk; raised arms are ~90°
// from the rest pose: 50 iterations left the fit 0.7 % above its minimum).
constexpr int kRigidStartIterations = 4;

PoseTrack TrackPoses(const ActorModel& model, const std::vector<std::vector<int>>& vertices,
                     const std::vector<Eigen::MatrixX3d>& points, const PoseTrackOptions& options) {
  std::string err;
  if (!options.Check(&err)) throw Error("pose tracking option " + err);
  if (vertices.size() != points.size()) {
    throw Error("TrackPoses: " + std::to_string(vertices.size()) + " id lists for " +
                std::to_string(points.size()) + " point lists");
  }
  const int kf = static_cast<int>(vertices.size());
  PoseTrack track;
  track.fits.resize(kf);
  track.fitted.assign(kf, 0);
  for (PoseFitResult& r : track.fits) r.pose = ActorPose::Identity(model.num_joints());
  PoseFitOptions fo = options.fit;
  fo.num_threads = 1;
  const int chunks = (kf + options.chunk_frames - 1) / options.chunk_frames;
  ParallelFor(chunks, options.num_threads, [&](int c) {
    bool have_prev = false;
    ActorPose prev;
    for (int f = c * options.chunk_frames; f < std::min(kf, (c + 1) * options.chunk_frames); ++f) {
      if (static_cast<int>(vertices[f].size()) < options.min_points) continue;
      ActorPose start = RigidStartPose(model, vertices[f], points[f]);
      PoseFitOptions o = fo;
      if (have_prev &&
          PoseRmsMm(model, prev, vertices[f], points[f]) <= PoseRmsMm(model, start, vertices[f], points[f])) {
        start = prev;
      } else {
        o.max_iterations = kRigidStartIterations * fo.max_iterations;  // far from the start: more iterations
      }
      track.fits[f] = FitPose(model, vertices[f], points[f], start, o);
      track.fitted[f] = 1;
      prev = track.fits[f].pose;
      have_prev = true;
    }
  });
  return track;
}

}  // namespace suitcap
