#include "body/hole_fill.h"

#include <Eigen/CholmodSupport>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <memory>
#include <numbers>
#include <numeric>
#include <thread>

#include "util/error.h"
#include "util/parallel.h"

namespace suitcap {
namespace {

using Clock = std::chrono::steady_clock;

// PCG's rows are cut into this many parts (whole vertices) whatever the
// thread count, so that its result does not depend on the thread count.
constexpr int kPcgParts = 4;
double Seconds(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

// (ΔᵀΔ)_{k,k'} for the (len − 2) x len second-difference operator Δ.
double TemporalEntry(int k, int kp, int len) {
  static constexpr double c[3] = {1, -2, 1};
  double s = 0;
  const int r0 = std::max(0, std::max(k, kp) - 2), r1 = std::min(len - 3, std::min(k, kp));
  for (int r = r0; r <= r1; ++r) s += c[k - r] * c[kp - r];
  return s;
}

// Cosine ramp weight of frame `t` in window [first, last) of a K-frame sequence.
double WindowWeight(int t, int first, int last, int overlap, int num_frames) {
  double w = 1;
  if (overlap > 0) {
    if (first > 0 && t - first < overlap)
      w *= 0.5 * (1 - std::cos(std::numbers::pi * (t - first + 0.5) / overlap));
    if (last < num_frames && last - t <= overlap)
      w *= 0.5 * (1 - std::cos(std::numbers::pi * (last - t - 0.5) / overlap));
  }
  return w;
}

}  // namespace

const char* SpatialEnergyName(SpatialEnergy e) {
  return e == SpatialEnergy::kDirichlet ? "dirichlet" : "bilaplacian";
}

bool SpatialEnergyFromName(const std::string& name, SpatialEnergy* e) {
  if (name == "dirichlet") {
    *e = SpatialEnergy::kDirichlet;
  } else if (name == "bilaplacian") {
    *e = SpatialEnergy::kBilaplacian;
  } else {
    return false;
  }
  return true;
}

const char* HoleFillSolverName(HoleFillSolver s) {
  switch (s) {
    case HoleFillSolver::kDirect:
      return "direct";
    case HoleFillSolver::kPcg:
      return "pcg";
    default:
      return "auto";
  }
}

bool HoleFillSolverFromName(const std::string& name, HoleFillSolver* s) {
  for (HoleFillSolver v : {HoleFillSolver::kAuto, HoleFillSolver::kDirect, HoleFillSolver::kPcg}) {
    if (name == HoleFillSolverName(v)) {
      *s = v;
      return true;
    }
  }
  return false;
}

bool HoleFillOptions::Check(std::string* error) const {
  if (!(w_temporal >= 0)) {
    *error = "'w_temporal': must be >= 0";
    return false;
  }
  if (window < 3) {
    *error = "'window': must be >= 3 frames";
    return false;
  }
  if (overlap < 0 || 2 * overlap > window) {
    *error = "'overlap': must be in [0, window / 2]";
    return false;
  }
  if (num_threads < 1) {
    *error = "'threads': must be >= 1";
    return false;
  }
  if (direct_max_unknowns < 0) {
    *error = "'direct_max_unknowns': must be >= 0";
    return false;
  }
  if (!(pcg_tolerance > 0 && pcg_tolerance < 1)) {
    *error = "'pcg_tolerance': must be in (0, 1)";
    return false;
  }
  if (pcg_max_iterations < 1) {
    *error = "'pcg_max_iterations': must be >= 1";
    return false;
  }
  return true;
}

namespace {

// Conjugate gradients on the three columns at once for the SPD matrix `h`
// (both triangles stored, row-major), preconditioned by block-diagonal
// factors: `parts` are contiguous row ranges [begin, end) aligned with the
// blocks, `pre[p]` the CHOLMOD factor of part p's diagonal block. The parts
// run on `threads` threads; dot products are summed in part order, so the
// iterates do not depend on the thread count. Returns the iterations, or -1
// if `max_iterations` did not reach `tolerance` (‖r‖/‖b‖ per column).
using RowMajorSparse = Eigen::SparseMatrix<double, Eigen::RowMajor>;
using BlockFactor = Eigen::CholmodSimplicialLLT<Eigen::SparseMatrix<double>, Eigen::Lower>;

int PreconditionedCg(const RowMajorSparse& h, const std::vector<std::pair<int, int>>& parts,
                     const std::vector<std::unique_ptr<BlockFactor>>& pre, const Eigen::MatrixX3d& b,
                     double tolerance, int max_iterations, int threads, Eigen::MatrixX3d* x) {
  const int np = static_cast<int>(parts.size());
  const Eigen::Index n = b.rows();
  x->setZero(n, 3);
  Eigen::MatrixX3d r = b, z(n, 3), p(n, 3), q(n, 3);
  std::vector<Eigen::Array3d> part_a(np), part_b(np);
  auto rows = [&](Eigen::MatrixX3d& m, int k) {
    return m.middleRows(parts[k].first, parts[k].second - parts[k].first);
  };
  auto sum = [&](const std::vector<Eigen::Array3d>& v) {
    Eigen::Array3d s = Eigen::Array3d::Zero();
    for (const Eigen::Array3d& e : v) s += e;  // in part order
    return s;
  };
  const Eigen::Array3d b2 = b.colwise().squaredNorm().transpose().array().max(1e-300);
  // z = M⁻¹ r, ρ = rᵀz and ‖r‖² per part.
  auto precondition = [&](int k) {
    rows(z, k) = pre[k]->solve(Eigen::MatrixX3d(rows(r, k)));
    part_a[k] = (rows(r, k).array() * rows(z, k).array()).colwise().sum().transpose();
    part_b[k] = rows(r, k).colwise().squaredNorm().transpose().array();
  };
  ParallelFor(np, threads, precondition);
  p = z;
  Eigen::Array3d rz = sum(part_a);
  Eigen::Array3d rr = sum(part_b);
  for (int it = 0; it < max_iterations; ++it) {
    if ((rr / b2).sqrt().maxCoeff() < tolerance) return it;
    ParallelFor(np, threads, [&](int k) {
      rows(q, k) = h.middleRows(parts[k].first, parts[k].second - parts[k].first) * p;
      part_a[k] = (rows(p, k).array() * rows(q, k).array()).colwise().sum().transpose();
    });
    const Eigen::Array3d pq = sum(part_a);
    const Eigen::Array3d alpha = (pq > 0).select(rz / pq, 0.0);
    ParallelFor(np, threads, [&](int k) {
      rows(*x, k) += rows(p, k) * alpha.matrix().asDiagonal();
      rows(r, k) -= rows(q, k) * alpha.matrix().asDiagonal();
      precondition(k);
    });
    const Eigen::Array3d rz_new = sum(part_a);
    rr = sum(part_b);
    const Eigen::Array3d beta = (rz > 0).select(rz_new / rz, 0.0);
    ParallelFor(np, threads,
                [&](int k) { rows(p, k) = rows(z, k) + rows(p, k) * beta.matrix().asDiagonal(); });
    rz = rz_new;
  }
  return -1;
}

}  // namespace

struct HoleFiller::WindowSolution {
  int first = 0, last = 0;
  std::vector<double> xyz;  // 3 (last − first) N, frame-major
  long long unknowns = 0;
  int zero_components = 0, weak_components = 0;
  bool used_pcg = false;
  int pcg_iterations = 0;
  double assemble_s = 0, factor_s = 0, solve_s = 0;
};

HoleFiller::HoleFiller(const Eigen::SparseMatrix<double>& laplacian, const HoleFillOptions& options)
    : options_(options) {
  std::string err;
  if (!options.Check(&err)) throw Error("hole fill option " + err);
  if (laplacian.rows() != laplacian.cols()) throw Error("hole fill: the Laplacian is not square");
  const int n = static_cast<int>(laplacian.rows());
  spatial_ = options.spatial == SpatialEnergy::kDirichlet
                 ? laplacian
                 : Eigen::SparseMatrix<double>(laplacian.transpose() * laplacian);
  spatial_.prune(0.0);
  spatial_.makeCompressed();
  // Components through the Laplacian's off-diagonal entries (union-find).
  std::vector<int> parent(n);
  std::iota(parent.begin(), parent.end(), 0);
  auto find = [&](int i) {
    while (parent[i] != i) i = parent[i] = parent[parent[i]];
    return i;
  };
  for (int col = 0; col < n; ++col) {
    for (Eigen::SparseMatrix<double>::InnerIterator it(laplacian, col); it; ++it) {
      const int a = find(static_cast<int>(it.row())), b = find(col);
      if (a != b) parent[std::max(a, b)] = std::min(a, b);
    }
  }
  component_.assign(n, 0);
  std::vector<int> label(n, -1);
  for (int i = 0; i < n; ++i) {
    const int r = find(i);
    if (label[r] < 0) label[r] = num_components_++;
    component_[i] = label[r];
  }
}

std::vector<std::pair<int, int>> HoleFiller::Windows(int num_frames, int window, int overlap) {
  std::vector<std::pair<int, int>> out;
  if (num_frames <= 0) return out;
  if (num_frames <= window) return {{0, num_frames}};
  const int stride = window - overlap;
  const int n = (num_frames - window + stride - 1) / stride + 1;
  for (int w = 0; w < n; ++w) {
    const int first = static_cast<int>(std::lround(static_cast<double>(w) * (num_frames - window) / (n - 1)));
    out.push_back({first, first + window});
  }
  return out;
}

HoleFiller::WindowSolution HoleFiller::SolveWindow(const DisplacementField& f, int first, int last,
                                                   int threads) const {
  const auto t0 = Clock::now();
  const int n = num_vertices();
  const int len = last - first;
  WindowSolution sol;
  sol.first = first;
  sol.last = last;
  sol.xyz.assign(3 * static_cast<size_t>(len) * n, 0.0);

  // Which components are anchored in this window.
  std::vector<std::vector<char>> seen(num_components_);
  std::vector<int> frames_seen(num_components_, 0);
  for (int k = 0; k < len; ++k) {
    for (int i = 0; i < n; ++i) {
      if (!f.is_observed(first + k, i)) continue;
      std::vector<char>& s = seen[component_[i]];
      if (s.empty()) s.assign(len, 0);
      if (!s[k]) {
        s[k] = 1;
        ++frames_seen[component_[i]];
      }
    }
  }
  enum Status : char { kZero, kWeak, kAnchored };
  std::vector<char> status(num_components_);
  const bool temporal = len >= 3 && options_.w_temporal > 0;
  for (int c = 0; c < num_components_; ++c) {
    if (frames_seen[c] == 0) {
      status[c] = kZero;
      ++sol.zero_components;
    } else if ((temporal && frames_seen[c] >= 2) || frames_seen[c] == len) {
      status[c] = kAnchored;
    } else {
      status[c] = kWeak;
      ++sol.weak_components;
    }
  }

  // Unknowns: the free entries of non-zero components.
  // Numbered vertex by vertex (each vertex's free frames consecutive): the
  // temporal blocks of H_ff are banded blocks on its diagonal, and CG's
  // products run over nearby memory (3.9 → 3.0 s on a 2821-vertex window).
  std::vector<int> index(static_cast<size_t>(len) * n, -1);
  std::vector<int> free_k, free_i;
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < len; ++k) {
      if (f.is_observed(first + k, i)) {
        sol.xyz[3 * (static_cast<size_t>(k) * n + i) + 0] = f.at(first + k, i)[0];
        sol.xyz[3 * (static_cast<size_t>(k) * n + i) + 1] = f.at(first + k, i)[1];
        sol.xyz[3 * (static_cast<size_t>(k) * n + i) + 2] = f.at(first + k, i)[2];
      } else if (status[component_[i]] != kZero) {
        index[static_cast<size_t>(k) * n + i] = static_cast<int>(free_k.size());
        free_k.push_back(k);
        free_i.push_back(i);
      }
    }
  }
  const int nf = static_cast<int>(free_k.size());
  sol.unknowns = nf;
  if (nf == 0) {
    sol.assemble_s = Seconds(t0, Clock::now());
    return sol;
  }

  // H_ff (lower triangle) and the right-hand sides −H_fc D.
  std::vector<Eigen::Triplet<double>> trip;
  trip.reserve(static_cast<size_t>(nf) * 12);
  Eigen::MatrixX3d rhs = Eigen::MatrixX3d::Zero(nf, 3);
  std::vector<double> diag(nf, 0.0);
  const double wt = options_.w_temporal;
  for (int a = 0; a < nf; ++a) {
    const int k = free_k[a], i = free_i[a];
    for (Eigen::SparseMatrix<double>::InnerIterator it(spatial_, i); it; ++it) {
      const int j = static_cast<int>(it.row());
      const int b = index[static_cast<size_t>(k) * n + j];
      if (b >= 0) {
        if (b == a) {
          diag[a] += it.value();
        } else if (b < a) {
          trip.emplace_back(a, b, it.value());
        }
      } else if (f.is_observed(first + k, j)) {
        rhs.row(a) -= it.value() * f.at(first + k, j).transpose();
      }
    }
    if (temporal) {
      for (int kp = std::max(0, k - 2); kp <= std::min(len - 1, k + 2); ++kp) {
        const double t = wt * TemporalEntry(k, kp, len);
        if (t == 0) continue;
        const int b = index[static_cast<size_t>(kp) * n + i];
        if (b >= 0) {
          if (b == a) {
            diag[a] += t;
          } else if (b < a) {
            trip.emplace_back(a, b, t);
          }
        } else if (f.is_observed(first + kp, i)) {
          rhs.row(a) -= t * f.at(first + kp, i).transpose();
        }
      }
    }
  }
  if (sol.weak_components > 0) {
    const double eps = 1e-8 * *std::max_element(diag.begin(), diag.end());
    for (int a = 0; a < nf; ++a)
      if (status[component_[free_i[a]]] == kWeak) diag[a] += eps;
  }
  for (int a = 0; a < nf; ++a) trip.emplace_back(a, a, diag[a]);
  Eigen::SparseMatrix<double> h(nf, nf);
  h.setFromTriplets(trip.begin(), trip.end());
  const auto t1 = Clock::now();
  sol.assemble_s = Seconds(t0, t1);

  Eigen::MatrixX3d x;
  bool direct = options_.solver == HoleFillSolver::kDirect;
  Eigen::CholmodSupernodalLLT<Eigen::SparseMatrix<double>, Eigen::Lower> chol;
  if (options_.solver == HoleFillSolver::kAuto) direct = nf <= options_.direct_max_unknowns;
  if (!direct) {
    // The per-vertex temporal blocks, in kPcgParts parts of whole vertices:
    // banded, so their factors have no fill.
    std::vector<std::pair<int, int>> parts;
    for (int k = 0; k < kPcgParts; ++k) {
      int begin = parts.empty() ? 0 : parts.back().second;
      int end = static_cast<int>(static_cast<long long>(nf) * (k + 1) / kPcgParts);
      while (end > begin && end < nf && free_i[end] == free_i[end - 1]) ++end;
      if (k == kPcgParts - 1) end = nf;
      if (end > begin) parts.push_back({begin, end});
    }
    std::vector<std::unique_ptr<BlockFactor>> pre;
    for (const auto& [begin, end] : parts) {
      std::vector<Eigen::Triplet<double>> bt;
      bt.reserve(static_cast<size_t>(end - begin) * 3);
      for (int col = begin; col < end; ++col) {
        for (Eigen::SparseMatrix<double>::InnerIterator it(h, col); it; ++it) {
          if (free_i[it.row()] == free_i[col])
            bt.emplace_back(static_cast<int>(it.row()) - begin, col - begin, it.value());
        }
      }
      Eigen::SparseMatrix<double> blocks(end - begin, end - begin);
      blocks.setFromTriplets(bt.begin(), bt.end());
      pre.push_back(std::make_unique<BlockFactor>());
      pre.back()->compute(blocks);
      if (pre.back()->info() != Eigen::Success) {
        throw Error("hole fill: CHOLMOD could not factor the temporal blocks of frames " +
                    std::to_string(first) + ".." + std::to_string(last - 1) + " (not positive definite)");
      }
    }
    const RowMajorSparse full = h.selfadjointView<Eigen::Lower>();
    const auto t2 = Clock::now();
    sol.factor_s = Seconds(t1, t2);
    sol.pcg_iterations = PreconditionedCg(full, parts, pre, rhs, options_.pcg_tolerance,
                                          options_.pcg_max_iterations, threads, &x);
    sol.solve_s = Seconds(t2, Clock::now());
    if (sol.pcg_iterations < 0) {
      direct = true;  // did not converge: solve it exactly
    } else {
      sol.used_pcg = true;
    }
  }
  if (direct) {
    const auto t1b = Clock::now();
    chol.compute(h);
    const auto t2 = Clock::now();
    sol.factor_s += Seconds(t1b, t2);
    if (chol.info() != Eigen::Success) {
      throw Error("hole fill: CHOLMOD could not factor the " + std::to_string(nf) +
                  "-unknown system of frames " + std::to_string(first) + ".." + std::to_string(last - 1) +
                  " (not positive definite)");
    }
    x = chol.solve(rhs);
    sol.solve_s += Seconds(t2, Clock::now());
    if (chol.info() != Eigen::Success) {
      throw Error("hole fill: CHOLMOD solve failed for frames " + std::to_string(first) + ".." +
                  std::to_string(last - 1));
    }
  }
  if (!x.allFinite()) {
    throw Error("hole fill: the solution of frames " + std::to_string(first) + ".." +
                std::to_string(last - 1) + " is not finite");
  }
  for (int a = 0; a < nf; ++a) {
    const size_t e = static_cast<size_t>(free_k[a]) * n + free_i[a];
    for (int c = 0; c < 3; ++c) sol.xyz[3 * e + c] = x(a, c);
  }
  return sol;
}

DisplacementField HoleFiller::Fill(const DisplacementField& field, HoleFillReport* report) const {
  const auto t0 = Clock::now();
  const int n = num_vertices();
  const int kf = field.num_frames;
  if (field.num_vertices != n) {
    throw Error("hole fill: the field has " + std::to_string(field.num_vertices) + " vertices, the mesh " +
                std::to_string(n));
  }
  const size_t entries = static_cast<size_t>(kf) * n;
  if (field.xyz.size() != 3 * entries || field.observed.size() != entries) {
    throw Error("hole fill: the field's arrays do not match its " + std::to_string(kf) + " x " +
                std::to_string(n) + " size");
  }
  for (size_t e = 0; e < entries; ++e) {
    if (field.observed[e] && !(std::isfinite(field.xyz[3 * e]) && std::isfinite(field.xyz[3 * e + 1]) &&
                               std::isfinite(field.xyz[3 * e + 2]))) {
      throw Error("hole fill: observed displacement of vertex " + std::to_string(e % n) + " in frame " +
                  std::to_string(e / n) + " is not finite");
    }
  }

  const std::vector<std::pair<int, int>> windows = Windows(kf, options_.window, options_.overlap);
  HoleFillReport rep;
  rep.windows = windows;
  std::vector<double> num(3 * entries, 0.0), den(kf, 0.0);
  // Batches of num_threads windows; accumulated in window order, so the
  // result does not depend on the thread count.
  const int batch = std::max(1, options_.num_threads);
  for (size_t w0 = 0; w0 < windows.size(); w0 += batch) {
    const size_t w1 = std::min(windows.size(), w0 + batch);
    std::vector<WindowSolution> sols(w1 - w0);
    // Threads the batch leaves over run inside each window's PCG.
    const int inner_threads = std::max(1, options_.num_threads / static_cast<int>(w1 - w0));
    std::vector<std::exception_ptr> errors(w1 - w0);
    auto run = [&](size_t w) {
      try {
        sols[w - w0] = SolveWindow(field, windows[w].first, windows[w].second, inner_threads);
      } catch (...) {
        errors[w - w0] = std::current_exception();
      }
    };
    if (w1 - w0 == 1) {
      run(w0);
    } else {
      std::vector<std::thread> pool;
      for (size_t w = w0; w < w1; ++w) pool.emplace_back(run, w);
      for (auto& th : pool) th.join();
    }
    for (auto& e : errors)
      if (e) std::rethrow_exception(e);
    for (const WindowSolution& s : sols) {
      rep.unknowns += s.unknowns;
      rep.zero_components += s.zero_components;
      rep.weak_components += s.weak_components;
      if (s.unknowns > 0) (s.used_pcg ? rep.pcg_windows : rep.direct_windows) += 1;
      rep.pcg_max_iterations = std::max(rep.pcg_max_iterations, s.used_pcg ? s.pcg_iterations : 0);
      rep.assemble_seconds += s.assemble_s;
      rep.factor_seconds += s.factor_s;
      rep.solve_seconds += s.solve_s;
      for (int t = s.first; t < s.last; ++t) {
        const double wgt = WindowWeight(t, s.first, s.last, options_.overlap, kf);
        den[t] += wgt;
        const size_t src = 3 * static_cast<size_t>(t - s.first) * n, dst = 3 * static_cast<size_t>(t) * n;
        for (size_t c = 0; c < 3 * static_cast<size_t>(n); ++c) num[dst + c] += wgt * s.xyz[src + c];
      }
    }
  }

  DisplacementField out(kf, n);
  out.observed = field.observed;
  for (int t = 0; t < kf; ++t) {
    for (int i = 0; i < n; ++i) {
      const size_t e = static_cast<size_t>(t) * n + i;
      for (int c = 0; c < 3; ++c) {
        out.xyz[3 * e + c] = field.observed[e] ? field.xyz[3 * e + c] : num[3 * e + c] / den[t];
      }
    }
  }
  rep.total_seconds = Seconds(t0, Clock::now());
  if (report != nullptr) *report = std::move(rep);
  return out;
}

}  // namespace suitcap
