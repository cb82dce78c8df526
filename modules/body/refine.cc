#include "body/refine.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>

#include "util/error.h"
#include "util/parallel.h"

namespace suitcap {
namespace {

using Clock = std::chrono::steady_clock;
using SparseW = Eigen::SparseMatrix<double, Eigen::RowMajor>;
constexpr double kInf = std::numeric_limits<double>::infinity();

std::string FrameField(int k, const std::string& field) {
  return "refine frame " + std::to_string(k) + ": " + field;
}

// Throws for the input errors RefineModel documents; returns ΣP.
int CheckFrames(const ActorModel& model, const std::vector<RefineFrame>& frames) {
  if (frames.empty()) throw Error("refine: no training frames");
  const int n = model.num_vertices();
  long long total = 0;
  std::vector<int> seen(n, -1);
  for (size_t k = 0; k < frames.size(); ++k) {
    const RefineFrame& f = frames[k];
    const int kk = static_cast<int>(k);
    if (f.points.rows() != static_cast<Eigen::Index>(f.vertices.size())) {
      throw Error(FrameField(kk, "points: " + std::to_string(f.points.rows()) + " rows for " +
                                     std::to_string(f.vertices.size()) + " vertex ids"));
    }
    for (size_t r = 0; r < f.vertices.size(); ++r) {
      const int i = f.vertices[r];
      const std::string at = "vertices[" + std::to_string(r) + "]";
      if (i < 0 || i >= n) {
        throw Error(FrameField(
            kk, at + ": vertex id " + std::to_string(i) + " out of range [0, " + std::to_string(n) + ")"));
      }
      if (seen[i] == kk) throw Error(FrameField(kk, at + ": vertex id " + std::to_string(i) + " repeated"));
      seen[i] = kk;
      if (!f.points.row(r).allFinite()) {
        throw Error(FrameField(kk, "points[" + std::to_string(r) + "]: not finite"));
      }
    }
    if (f.start_pose && static_cast<int>(f.start_pose->rotations.size()) != model.num_joints()) {
      throw Error(FrameField(kk, "start_pose: " + std::to_string(f.start_pose->rotations.size()) +
                                     " joint rotations, the model has " +
                                     std::to_string(model.num_joints())));
    }
    total += static_cast<long long>(f.vertices.size());
  }
  if (total > std::numeric_limits<int>::max()) throw Error("refine: too many points");
  return static_cast<int>(total);
}

Eigen::MatrixX3d JointMatrix(const ActorModel& m) {
  Eigen::MatrixX3d j(m.num_joints(), 3);
  for (int i = 0; i < m.num_joints(); ++i) j.row(i) = m.joints()[i].rest_mm.transpose();
  return j;
}

// The model of the current unknowns (everything else from `initial`).
ActorModel Build(const ActorModel& initial, const Eigen::MatrixX3d& v, const Eigen::MatrixX3d& joints,
                 const Eigen::MatrixXd& w) {
  std::vector<ActorJoint> js = initial.joints();
  for (size_t j = 0; j < js.size(); ++j) js[j].rest_mm = joints.row(j).transpose();
  std::vector<Eigen::Triplet<double>> t;
  for (int i = 0; i < w.rows(); ++i)
    for (int j = 0; j < w.cols(); ++j)
      if (w(i, j) != 0) t.emplace_back(i, j, w(i, j));
  SparseW sw(w.rows(), w.cols());
  sw.setFromTriplets(t.begin(), t.end());
  ActorModel m(v, std::move(js), std::move(sw), initial.quads(), initial.extra_triangles(), "refined model");
  m.set_suit_name(initial.suit_name());
  return m;
}

Eigen::MatrixXd DenseWeights(const ActorModel& m) { return Eigen::MatrixXd(m.weights()); }

// Σ_r min(d_r², τ²) over a frame's points; also the inliers' Σ d² and count.
double FrameFit(const ActorModel& m, const std::vector<Eigen::Affine3d>& a, const RefineFrame& f, double tau2,
                double* inlier_sq, int* inliers) {
  double s = 0, in_sq = 0;
  int in = 0;
  for (size_t r = 0; r < f.vertices.size(); ++r) {
    const int i = f.vertices[r];
    const Eigen::Vector3d x = BlendedTransform(m, a, i) * m.rest_vertices().row(i).transpose();
    const double d2 = (x - f.points.row(r).transpose()).squaredNorm();
    if (d2 <= tau2) {
      s += d2;
      in_sq += d2;
      ++in;
    } else {
      s += tau2;
    }
  }
  if (inlier_sq) *inlier_sq = in_sq;
  if (inliers) *inliers = in;
  return s;
}

std::vector<std::vector<Eigen::Affine3d>> AllTransforms(const ActorModel& m,
                                                        const std::vector<ActorPose>& poses, int threads) {
  std::vector<std::vector<Eigen::Affine3d>> a(poses.size());
  ParallelFor(static_cast<int>(poses.size()), threads,
              [&](int k) { a[k] = SkinningTransforms(m, poses[k]); });
  return a;
}

RefineLoss Loss(const ActorModel& m, const std::vector<ActorPose>& poses,
                const std::vector<RefineFrame>& frames, const Eigen::MatrixX3d& j0, const Eigen::MatrixXd& g,
                const RefineOptions& o) {
  const double tau2 = o.outlier_mm * o.outlier_mm;
  const int k = static_cast<int>(frames.size());
  std::vector<double> fit(k), in_sq(k);
  std::vector<int> in(k);
  ParallelFor(k, o.num_threads, [&](int f) {
    fit[f] = FrameFit(m, SkinningTransforms(m, poses[f]), frames[f], tau2, &in_sq[f], &in[f]);
  });
  RefineLoss l;
  double fs = 0, is = 0;
  int ni = 0;
  for (int f = 0; f < k; ++f) {
    fs += fit[f];
    is += in_sq[f];
    ni += in[f];
    l.points += static_cast<int>(frames[f].vertices.size());
  }
  l.fit = l.points > 0 ? fs / l.points : 0;
  l.rms_mm = ni > 0 ? std::sqrt(is / ni) : 0;
  l.outliers = l.points - ni;
  for (int i = 0; i < m.num_vertices(); ++i)
    for (SparseW::InnerIterator it(m.weights(), i); it; ++it)
      if (it.value() != 0) l.geodesic += g(i, it.col()) * it.value() * it.value();
  l.joints = (JointMatrix(m) - j0).squaredNorm();
  l.loss = l.fit + (o.lambda_g > 0 ? o.lambda_g * l.geodesic : 0) + o.lambda_j * l.joints;
  return l;
}

// min wᵀHw − 2fᵀw  s.t.  w ≥ 0, Σw = 1, for a symmetric positive definite H,
// from the feasible `w` (primal active-set method, Nocedal & Wright §16.3:
// the equality always active, the bounds w_j = 0 in the working set).
Eigen::VectorXd SimplexQp(const Eigen::MatrixXd& h, const Eigen::VectorXd& f, Eigen::VectorXd w) {
  const int n = static_cast<int>(w.size());
  std::vector<bool> bound(n);
  for (int j = 0; j < n; ++j) bound[j] = !(w[j] > 0);
  for (int iter = 0; iter < 20 * n + 20; ++iter) {
    std::vector<int> free;
    for (int j = 0; j < n; ++j)
      if (!bound[j]) free.push_back(j);
    const int nf = static_cast<int>(free.size());
    Eigen::MatrixXd hf(nf, nf);
    Eigen::VectorXd ff(nf);
    for (int a = 0; a < nf; ++a) {
      ff[a] = f[free[a]];
      for (int b = 0; b < nf; ++b) hf(a, b) = h(free[a], free[b]);
    }
    // x = H⁻¹f + s H⁻¹1 with s chosen so that Σx = 1 (s = ν/2, ν the
    // multiplier of the equality).
    const Eigen::LLT<Eigen::MatrixXd> llt(hf);
    const Eigen::VectorXd a = llt.solve(ff), b = llt.solve(Eigen::VectorXd::Ones(nf));
    const double s = (1 - a.sum()) / b.sum();
    const Eigen::VectorXd x = a + s * b;
    Eigen::VectorXd p(nf);
    for (int c = 0; c < nf; ++c) p[c] = x[c] - w[free[c]];
    if (p.lpNorm<Eigen::Infinity>() <= 1e-15) {
      // Stationary on the working set: release the bound with the most
      // negative multiplier λ_j = ∂/∂w_j − ν, if any.
      const Eigen::VectorXd grad = 2 * (h * w - f);
      int release = -1;
      double most = -1e-13 * (1 + std::abs(2 * s));
      for (int j = 0; j < n; ++j) {
        if (!bound[j]) continue;
        const double lambda = grad[j] - 2 * s;
        if (lambda < most) {
          most = lambda;
          release = j;
        }
      }
      if (release < 0) break;
      bound[release] = false;
      continue;
    }
    double alpha = 1;
    int block = -1;
    for (int c = 0; c < nf; ++c) {
      if (p[c] < 0) {
        const double t = -w[free[c]] / p[c];
        if (t < alpha) {
          alpha = t;
          block = free[c];
        }
      }
    }
    for (int c = 0; c < nf; ++c) w[free[c]] += alpha * p[c];
    if (block >= 0) {
      bound[block] = true;
      w[block] = 0;
    }
  }
  for (int j = 0; j < n; ++j) w[j] = bound[j] ? 0.0 : std::max(0.0, w[j]);
  return w / w.sum();
}

struct Obs {
  int frame;
  int row;
};

struct Refiner {
  Refiner(const ActorModel& m, const std::vector<RefineFrame>& f, const RefineOptions& opt)
      : initial(m), frames(f), o(opt) {}
  const ActorModel& initial;
  const std::vector<RefineFrame>& frames;
  const RefineOptions& o;
  Eigen::MatrixXd g;
  Eigen::MatrixX3d j0;
  std::vector<std::vector<Obs>> obs;  // per vertex
  int total = 0;
  double tau2 = 0;

  // The unknowns.
  Eigen::MatrixX3d v, joints;
  Eigen::MatrixXd w;
  std::vector<ActorPose> poses;

  ActorModel Model() const { return Build(initial, v, joints, w); }
  RefineLoss LossOf(const ActorModel& m, const std::vector<ActorPose>& p) const {
    return Loss(m, p, frames, j0, g, o);
  }

  RefineLoss PoseStep(const RefineLoss& before) {
    const ActorModel m = Model();
    std::vector<ActorPose> next = poses;
    ParallelFor(static_cast<int>(frames.size()), o.num_threads, [&](int k) {
      const RefineFrame& f = frames[k];
      if (f.vertices.empty()) return;
      const PoseFitResult r = FitPose(m, f.vertices, f.points, poses[k], o.pose);
      const double old_fit = FrameFit(m, SkinningTransforms(m, poses[k]), f, tau2, nullptr, nullptr);
      const double new_fit = FrameFit(m, SkinningTransforms(m, r.pose), f, tau2, nullptr, nullptr);
      if (new_fit <= old_fit) next[k] = r.pose;
    });
    const RefineLoss l = LossOf(m, next);
    if (l.loss > before.loss) return before;
    poses = std::move(next);
    return l;
  }

  // Per vertex i (with the model m and per-frame transforms a): the inlier
  // observations at the current parameters.
  template <class F>
  void ForInliers(const ActorModel& m, const std::vector<std::vector<Eigen::Affine3d>>& a, int i,
                  F&& f) const {
    const Eigen::Vector3d rest = m.rest_vertices().row(i).transpose();
    for (const Obs& ob : obs[i]) {
      const Eigen::Affine3d t = BlendedTransform(m, a[ob.frame], i);
      const Eigen::Vector3d p = frames[ob.frame].points.row(ob.row).transpose();
      if ((t * rest - p).squaredNorm() <= tau2) f(ob, t, p);
    }
  }

  RefineLoss WeightStep(const RefineLoss& before) {
    const ActorModel m = Model();
    const auto a = AllTransforms(m, poses, o.num_threads);
    const int nm = m.num_joints();
    Eigen::MatrixXd next = w;
    ParallelFor(m.num_vertices(), o.num_threads, [&](int i) {
      std::vector<int> allowed;
      for (int j = 0; j < nm; ++j)
        if (g(i, j) <= o.weight_radius_mm || w(i, j) > 0) allowed.push_back(j);
      const int n = static_cast<int>(allowed.size());
      if (obs[i].empty() || n < 2) return;
      const Eigen::Vector3d rest = m.rest_vertices().row(i).transpose();
      Eigen::MatrixXd h = Eigen::MatrixXd::Zero(n, n);
      Eigen::VectorXd f = Eigen::VectorXd::Zero(n);
      double c = 0;
      Eigen::Matrix3Xd q(3, n);
      ForInliers(m, a, i, [&](const Obs& ob, const Eigen::Affine3d&, const Eigen::Vector3d& p) {
        for (int b = 0; b < n; ++b) q.col(b) = a[ob.frame][allowed[b]] * rest;
        h.noalias() += q.transpose() * q;
        f.noalias() += q.transpose() * p;
        c += p.squaredNorm();
      });
      // F(w) = (wᵀHw − 2fᵀw + c)/ΣP + λ_g Σ g w²: the vertex's share of L_A.
      h /= total;
      f /= total;
      c /= total;
      for (int b = 0; b < n; ++b) h(b, b) += o.lambda_g * g(i, allowed[b]);
      Eigen::VectorXd w0(n);
      for (int b = 0; b < n; ++b) w0[b] = w(i, allowed[b]);
      auto value = [&](const Eigen::VectorXd& x) { return x.dot(h * x) - 2 * f.dot(x) + c; };
      // A tiny proximal term ε‖w − w0‖² makes H definite where two joints
      // move alike in every frame; the minimiser of F + ε‖w − w0‖² still
      // has F <= F(w0).
      const double eps = 1e-10 * (h.trace() / n) + 1e-300;
      Eigen::MatrixXd hr = h;
      hr.diagonal().array() += eps;
      const Eigen::VectorXd x = SimplexQp(hr, f + eps * w0, w0);
      if (!(value(x) <= value(w0))) return;
      for (int b = 0; b < n; ++b) next(i, allowed[b]) = x[b];
    });
    std::swap(w, next);
    const RefineLoss l = LossOf(Model(), poses);
    if (l.loss > before.loss) {
      std::swap(w, next);
      return before;
    }
    return l;
  }

  RefineLoss JointStep(const RefineLoss& before) {
    const ActorModel m = Model();
    const int nm = m.num_joints();
    const int dim = 3 * nm;
    // Per vertex: the joints its skinned position depends on (its influences
    // and their ancestors).
    std::vector<std::vector<int>> involved(m.num_vertices());
    for (int i = 0; i < m.num_vertices(); ++i) {
      std::vector<bool> in(nm, false);
      for (SparseW::InnerIterator it(m.weights(), i); it; ++it)
        for (int j = static_cast<int>(it.col()); j >= 0 && !in[j]; j = m.joints()[j].parent) in[j] = true;
      for (int j = 0; j < nm; ++j)
        if (in[j]) involved[i].push_back(j);
    }
    // Normal equations per chunk of frames (fixed chunks: sums in the same
    // order for any thread count).
    constexpr int kChunk = 8;
    const int k = static_cast<int>(frames.size());
    const int chunks = (k + kChunk - 1) / kChunk;
    std::vector<Eigen::MatrixXd> hs(chunks);
    std::vector<Eigen::VectorXd> rs(chunks);
    ParallelFor(chunks, o.num_threads, [&](int ch) {
      Eigen::MatrixXd h = Eigen::MatrixXd::Zero(dim, dim);
      Eigen::VectorXd r = Eigen::VectorXd::Zero(dim);
      std::vector<Eigen::Matrix3d> e(nm * nm);  // o_j = t + Σ_l E_jl J_l
      for (int f = ch * kChunk; f < std::min(k, (ch + 1) * kChunk); ++f) {
        const JointWorld jw = PoseJoints(m, poses[f]);
        const Eigen::Vector3d t = poses[f].root_translation_mm;
        for (int j : m.topological_order()) {
          const int p = m.joints()[j].parent;
          for (int l = 0; l < nm; ++l) e[j * nm + l] = p < 0 ? Eigen::Matrix3d::Zero() : e[p * nm + l];
          if (p < 0) {
            e[j * nm + j] = Eigen::Matrix3d::Identity();
          } else {
            e[j * nm + j] += jw.rotation[p];
            e[j * nm + p] -= jw.rotation[p];
          }
        }
        const RefineFrame& fr = frames[f];
        for (size_t row = 0; row < fr.vertices.size(); ++row) {
          const int i = fr.vertices[row];
          const std::vector<int>& inv = involved[i];
          const int ni = static_cast<int>(inv.size());
          const Eigen::Vector3d rest = m.rest_vertices().row(i).transpose();
          Eigen::Matrix3Xd c = Eigen::Matrix3Xd::Zero(3, 3 * ni);
          Eigen::Vector3d c0 = Eigen::Vector3d::Zero();
          for (SparseW::InnerIterator it(m.weights(), i); it; ++it) {
            const int j = static_cast<int>(it.col());
            const double wij = it.value();
            c0 += wij * (jw.rotation[j] * rest + t);
            for (int a = 0; a < ni; ++a) {
              Eigen::Matrix3d blk = e[j * nm + inv[a]];
              if (inv[a] == j) blk -= jw.rotation[j];
              c.middleCols<3>(3 * a) += wij * blk;
            }
          }
          Eigen::VectorXd jl(3 * ni);
          for (int a = 0; a < ni; ++a) jl.segment<3>(3 * a) = joints.row(inv[a]).transpose();
          const Eigen::Vector3d y = fr.points.row(row).transpose() - c0;
          if ((c * jl - y).squaredNorm() > tau2) continue;  // an outlier at the current joints
          const Eigen::MatrixXd ctc = c.transpose() * c;
          const Eigen::VectorXd cty = c.transpose() * y;
          for (int a = 0; a < ni; ++a) {
            r.segment<3>(3 * inv[a]) += cty.segment<3>(3 * a);
            for (int b = 0; b < ni; ++b)
              h.block<3, 3>(3 * inv[a], 3 * inv[b]) += ctc.block<3, 3>(3 * a, 3 * b);
          }
        }
      }
      hs[ch] = std::move(h);
      rs[ch] = std::move(r);
    });
    Eigen::MatrixXd h = Eigen::MatrixXd::Zero(dim, dim);
    Eigen::VectorXd r = Eigen::VectorXd::Zero(dim);
    for (int ch = 0; ch < chunks; ++ch) {
      h += hs[ch];
      r += rs[ch];
    }
    h /= total;
    r /= total;
    Eigen::VectorXd j0v(dim);
    for (int j = 0; j < nm; ++j) j0v.segment<3>(3 * j) = j0.row(j).transpose();
    h.diagonal().array() += o.lambda_j;
    r += o.lambda_j * j0v;
    // λ_J = 0 with a joint no point depends on leaves H singular: LDLT gives
    // one of the minimisers then (checked below like every step).
    const Eigen::VectorXd x = h.ldlt().solve(r);
    if (!x.allFinite()) return before;
    Eigen::MatrixX3d next = joints;
    for (int j = 0; j < nm; ++j) next.row(j) = x.segment<3>(3 * j).transpose();
    std::swap(joints, next);
    const RefineLoss l = LossOf(Model(), poses);
    if (l.loss > before.loss) {
      std::swap(joints, next);
      return before;
    }
    return l;
  }

  RefineLoss VertexStep(const RefineLoss& before) {
    const ActorModel m = Model();
    const auto a = AllTransforms(m, poses, o.num_threads);
    Eigen::MatrixX3d next = v;
    ParallelFor(m.num_vertices(), o.num_threads, [&](int i) {
      if (obs[i].empty()) return;
      Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
      Eigen::Vector3d r = Eigen::Vector3d::Zero();
      std::vector<std::pair<Eigen::Affine3d, Eigen::Vector3d>> used;
      ForInliers(m, a, i, [&](const Obs&, const Eigen::Affine3d& t, const Eigen::Vector3d& p) {
        h.noalias() += t.linear().transpose() * t.linear();
        r.noalias() += t.linear().transpose() * (p - t.translation());
        used.emplace_back(t, p);
      });
      if (used.empty()) return;
      const Eigen::LDLT<Eigen::Matrix3d> ldlt(h);
      if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > 1e-9 * h.trace())) return;
      const Eigen::Vector3d x = ldlt.solve(r);
      const Eigen::Vector3d x0 = v.row(i).transpose();
      double e0 = 0, e1 = 0;
      for (const auto& [t, p] : used) {
        e0 += (t * x0 - p).squaredNorm();
        e1 += (t * x - p).squaredNorm();
      }
      if (x.allFinite() && e1 <= e0) next.row(i) = x.transpose();
    });
    std::swap(v, next);
    const RefineLoss l = LossOf(Model(), poses);
    if (l.loss > before.loss) {
      std::swap(v, next);
      return before;
    }
    return l;
  }
};

}  // namespace

bool RefineOptions::Check(std::string* error) const {
  auto fail = [&](const char* field, const char* what) {
    *error = std::string("'") + field + "': " + what;
    return false;
  };
  if (!(lambda_g >= 0) || !std::isfinite(lambda_g)) return fail("lambda_g", "must be finite and >= 0");
  if (!(lambda_j >= 0) || !std::isfinite(lambda_j)) return fail("lambda_j", "must be finite and >= 0");
  if (max_rounds < 1) return fail("max_rounds", "must be >= 1");
  if (!(min_relative_decrease >= 0)) return fail("min_relative_decrease", "must be >= 0");
  if (!(weight_radius_mm > 0)) return fail("weight_radius_mm", "must be > 0");
  if (!(outlier_mm > 0)) return fail("outlier_mm", "must be > 0");
  if (min_points < 1) return fail("min_points", "must be >= 1");
  if (num_threads < 1) return fail("num_threads", "must be >= 1");
  std::string pe;
  if (!pose.Check(&pe)) {
    // "'huber_mm': ..." -> "'pose.huber_mm': ...".
    *error = !pe.empty() && pe[0] == '\'' ? "'pose." + pe.substr(1) : "pose: " + pe;
    return false;
  }
  return true;
}

Eigen::MatrixXd GeodesicMatrix(const ActorModel& initial, GeodesicMethod method) {
  const int n = initial.num_vertices(), nm = initial.num_joints();
  const Eigen::MatrixXd w = DenseWeights(initial);
  const Eigen::MatrixX3d& v = initial.rest_vertices();
  const Triangles tris = initial.Triangles();
  Eigen::MatrixXd g(n, nm);
  for (int j = 0; j < nm; ++j) {
    std::vector<int> sources;
    for (int i = 0; i < n; ++i)
      if (w(i, j) > 0) sources.push_back(i);
    if (sources.empty()) {
      g.col(j).setConstant(kInf);
      continue;
    }
    const std::vector<double> d = GeodesicDistances(v, tris, sources, method);
    for (int i = 0; i < n; ++i) {
      if (w(i, j) > 0) {
        g(i, j) = 0;
      } else if (std::isfinite(d[i])) {
        g(i, j) = d[i];
      } else {  // another component (open seams) or in no triangle
        double best = kInf;
        for (int s : sources) best = std::min(best, (v.row(i) - v.row(s)).squaredNorm());
        g(i, j) = std::sqrt(best);
      }
    }
  }
  return g;
}

RefineLoss EvaluateRefineLoss(const ActorModel& model, const std::vector<ActorPose>& poses,
                              const std::vector<RefineFrame>& frames, const Eigen::MatrixX3d& initial_joints,
                              const Eigen::MatrixXd& geodesic, const RefineOptions& options) {
  std::string err;
  if (!options.Check(&err)) throw Error("refine option " + err);
  CheckFrames(model, frames);
  if (poses.size() != frames.size()) {
    throw Error("EvaluateRefineLoss: " + std::to_string(poses.size()) + " poses for " +
                std::to_string(frames.size()) + " frames");
  }
  for (size_t k = 0; k < poses.size(); ++k) {
    if (static_cast<int>(poses[k].rotations.size()) != model.num_joints())
      throw Error("EvaluateRefineLoss: poses[" + std::to_string(k) + "] has the wrong number of joints");
  }
  if (initial_joints.rows() != model.num_joints())
    throw Error("EvaluateRefineLoss: initial_joints has " + std::to_string(initial_joints.rows()) +
                " rows, the model " + std::to_string(model.num_joints()) + " joints");
  if (geodesic.rows() != model.num_vertices() || geodesic.cols() != model.num_joints())
    throw Error("EvaluateRefineLoss: geodesic is " + std::to_string(geodesic.rows()) + " x " +
                std::to_string(geodesic.cols()) + ", expected N x M = " +
                std::to_string(model.num_vertices()) + " x " + std::to_string(model.num_joints()));
  return Loss(model, poses, frames, initial_joints, geodesic, options);
}

RefineResult RefineModel(const ActorModel& initial, const std::vector<RefineFrame>& frames,
                         const RefineOptions& options,
                         const std::function<void(const RefineRound&)>& progress) {
  std::string err;
  if (!options.Check(&err)) throw Error("refine option " + err);
  const int total = CheckFrames(initial, frames);
  if (total < options.min_points) {
    throw Error("refine: " + std::to_string(total) + " labeled points in all " +
                std::to_string(frames.size()) +
                " frames, expected at least min_points = " + std::to_string(options.min_points));
  }
  Refiner s(initial, frames, options);
  s.g = GeodesicMatrix(initial, options.geodesic);
  s.j0 = JointMatrix(initial);
  s.total = total;
  s.tau2 = options.outlier_mm * options.outlier_mm;
  s.obs.resize(initial.num_vertices());
  for (size_t k = 0; k < frames.size(); ++k)
    for (size_t r = 0; r < frames[k].vertices.size(); ++r)
      s.obs[frames[k].vertices[r]].push_back({static_cast<int>(k), static_cast<int>(r)});
  s.v = initial.rest_vertices();
  s.joints = s.j0;
  s.w = DenseWeights(initial);
  s.poses.resize(frames.size());
  ParallelFor(static_cast<int>(frames.size()), options.num_threads, [&](int k) {
    s.poses[k] = frames[k].start_pose ? *frames[k].start_pose
                                      : RigidStartPose(initial, frames[k].vertices, frames[k].points);
  });

  RefineResult result(initial);
  result.geodesic_mm = s.g;
  for (const auto& o : s.obs) result.unobserved_vertices += o.empty();
  RefineLoss cur = s.LossOf(initial, s.poses);
  result.initial = cur;
  for (int round = 1; round <= options.max_rounds; ++round) {
    const auto t0 = Clock::now();
    const double prev = cur.loss;
    RefineRound rr;
    rr.round = round;
    cur = s.PoseStep(cur);
    rr.step_loss[0] = cur.loss;
    rr.pose_seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    if (round == 1) result.initial_rms_mm = cur.rms_mm;
    cur = s.WeightStep(cur);
    rr.step_loss[1] = cur.loss;
    cur = s.JointStep(cur);
    rr.step_loss[2] = cur.loss;
    cur = s.VertexStep(cur);
    rr.step_loss[3] = cur.loss;
    rr.loss = cur.loss;
    rr.fit = cur.fit;
    rr.geodesic = cur.geodesic;
    rr.joints = cur.joints;
    rr.rms_mm = cur.rms_mm;
    rr.outliers = cur.outliers;
    rr.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    result.rounds.push_back(rr);
    if (progress) progress(rr);
    if (!(prev > 0) || (prev - cur.loss) < options.min_relative_decrease * prev) {
      result.converged = true;
      break;
    }
  }

  result.model = s.Model();
  result.poses = s.poses;
  result.final_rms_mm = cur.rms_mm;
  result.outliers = cur.outliers;
  nlohmann::json opts = {{"lambda_g", options.lambda_g},
                         {"lambda_j", options.lambda_j},
                         {"max_rounds", options.max_rounds},
                         {"min_relative_decrease", options.min_relative_decrease},
                         {"weight_radius_mm", options.weight_radius_mm},
                         {"outlier_mm", options.outlier_mm},
                         {"geodesic", options.geodesic == GeodesicMethod::kExact ? "exact" : "heat"},
                         {"pose_huber_mm", options.pose.huber_mm},
                         {"pose_prior", options.pose.pose_prior},
                         {"pose_max_iterations", options.pose.max_iterations}};
  nlohmann::json prov = {{"refined",
                          {{"builder", "suitcap RefineModel (paper eq. 5-7)"},
                           {"frames", frames.size()},
                           {"points", total},
                           {"rounds", result.rounds.size()},
                           {"converged", result.converged},
                           {"initial_loss", result.initial.loss},
                           {"final_loss", cur.loss},
                           {"final_fit", cur.fit},
                           {"final_geodesic", cur.geodesic},
                           {"final_joints", cur.joints},
                           {"initial_rms_mm", result.initial_rms_mm},
                           {"final_rms_mm", result.final_rms_mm},
                           {"outliers", result.outliers},
                           {"unobserved_vertices", result.unobserved_vertices},
                           {"options", opts}}},
                         {"initial", nlohmann::json::parse(initial.provenance_json())}};
  result.model.set_provenance_json(prov.dump());
  return result;
}

}  // namespace suitcap
