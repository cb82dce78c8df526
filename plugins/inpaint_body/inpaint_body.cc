// The body-model inpainters (paper §5, docs/body.md).
//
// Both fit the actor model's pose to every frame's labeled points (the L_f
// term of eq. 5–6 with the model fixed; Huber loss; warm-started from the
// previous fitted frame) and keep every observed point exactly where it was
// measured (VertexState::kObserved). The other vertices (kFilled) are:
//
//   `lbs`        the skinned model, LBS(Ṽ, Θ_k): the articulated baseline
//                (the paper's blue curves);
//   `laplacian`  LBS(Ṽ + ΔṼ_k, Θ_k), with the non-articulated displacements
//                ΔṼ inverse-skinned from the observations (ΔṼ = D⁻¹(x) − Ṽ,
//                eq. 7) and hole-filled over the sequence by the
//                spatio-temporal Laplacian of eq. 8–10 (body/hole_fill.h:
//                w_T = 100, windows of 150 frames overlapping by 50; CHOLMOD
//                Cholesky or PCG preconditioned by CHOLMOD-factored blocks).
//                With the model's displacement modes (docs/body.md), each
//                frame's field is first predicted from them (coefficients by
//                ridge least squares on its observations) and only the
//                residual is hole-filled.
//
// A frame with fewer than `min_points` labeled points gets no fit of its own:
// its pose is interpolated between the nearest fitted frames before and
// after it (geodesically per joint), or copied from the nearest fitted frame
// at the sequence's ends; its observations are not used as hole-filling
// constraints (their displacements would carry the borrowed pose's error
// into their neighbours). A sequence without any frame of `min_points` points is an
// error. Observations whose displacement exceeds `max_displacement_mm`
// (mislabeled corners) are likewise not used as constraints.
//
// Built twice: SUITCAP_INPAINTER_LAPLACIAN selects laplacian.
#include <algorithm>
#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include "body/actor_model.h"
#include "body/hole_fill.h"
#include "body/mesh_ops.h"
#include "body/pose_fit.h"
#include "body/skinning.h"
#include "stages/plugin_sdk.h"

namespace suitcap {
namespace {

class BodyInpainter : public Inpainter {
 public:
  struct Options {
    // The actor model (docs/capture-format.md "Actor model"); required.
    std::string model;
    // Huber scale of the pose fit (mm).
    double huber_mm = 5.0;
    // Prior keeping unobserved joints at their start rotation (mm² per rad²).
    double pose_prior = 100.0;
    // Levenberg–Marquardt iterations per frame.
    int max_iterations = 50;
    // Least labeled points for a frame's own pose fit (16 joints x 3 + 3
    // parameters: well below ~50 points the fit is underdetermined).
    int min_points = 50;
    // Frames fitted in chunks of this many, chunks in parallel (the first
    // frame of a chunk starts from a rigid alignment, the others from the
    // previous frame; the result does not depend on `threads`).
    int pose_chunk = 25;
    // Threads: pose-fit chunks and, for laplacian, hole-filling windows.
    int threads = 1;
#ifdef SUITCAP_INPAINTER_LAPLACIAN
    // Paper w_T: weight of the temporal term (eq. 8).
    double w_temporal = 100;
    // Paper: windows of 150 frames ...
    int window = 150;
    // ... overlapping by 50.
    int overlap = 50;
    // Spatial energy: dirichlet (paper eq. 9, XᵀLX) or bilaplacian (‖LX‖²).
    std::string spatial = "dirichlet";
    // Window solver: auto, direct (CHOLMOD Cholesky) or pcg (body/hole_fill.h).
    std::string solver = "auto";
    // Observations displaced more than this from the model (mm) are not used
    // as constraints (0: no limit).
    double max_displacement_mm = 80;
    // Use the model's displacement modes when it has them (docs/body.md
    // "Displacement modes"), with this ridge on their coefficients.
    bool modes = true;
    double mode_ridge = 1.0;
#endif

    bool Check(std::string* error) const {
      if (model.empty()) {
        *error = "'model': required: the actor-model JSON file (docs/body.md), e.g. model=actor.json";
        return false;
      }
      if (!TrackOptions().Check(error)) return false;
#ifdef SUITCAP_INPAINTER_LAPLACIAN
      SpatialEnergy e;
      if (!SpatialEnergyFromName(spatial, &e)) {
        *error = "'spatial': expected dirichlet or bilaplacian, got '" + spatial + "'";
        return false;
      }
      HoleFillSolver hs;
      if (!HoleFillSolverFromName(solver, &hs)) {
        *error = "'solver': expected auto, direct or pcg, got '" + solver + "'";
        return false;
      }
      if (!(max_displacement_mm >= 0)) {
        *error = "'max_displacement_mm': must be >= 0";
        return false;
      }
      if (!(mode_ridge > 0)) {
        *error = "'mode_ridge': must be > 0";
        return false;
      }
      if (!FillOptions().Check(error)) return false;
#endif
      return true;
    }

    PoseTrackOptions TrackOptions() const {
      PoseTrackOptions t;
      t.fit.huber_mm = huber_mm;
      t.fit.pose_prior = pose_prior;
      t.fit.max_iterations = max_iterations;
      t.min_points = min_points;
      t.chunk_frames = pose_chunk;
      t.num_threads = threads;
      return t;
    }
#ifdef SUITCAP_INPAINTER_LAPLACIAN
    HoleFillOptions FillOptions() const {
      HoleFillOptions h;
      h.w_temporal = w_temporal;
      h.window = window;
      h.overlap = overlap;
      SpatialEnergyFromName(spatial, &h.spatial);
      HoleFillSolverFromName(solver, &h.solver);
      h.num_threads = threads;
      return h;
    }
#endif
  };

  static OptionBinder<Options> Binder() {
    OptionBinder<Options> b;
    b.Add("model", &Options::model, "actor-model JSON file (required)")
        .Add("huber_mm", &Options::huber_mm, "Huber scale of the pose fit (mm)")
        .Add("pose_prior", &Options::pose_prior,
             "keeps unobserved joints at their start rotation (mm^2/rad^2)")
        .Add("max_iterations", &Options::max_iterations, "pose-fit iterations per frame")
        .Add("min_points", &Options::min_points, "least labeled points for a frame's own pose fit")
        .Add("pose_chunk", &Options::pose_chunk, "frames tracked in chunks of this many, chunks in parallel")
        .Add("threads", &Options::threads, "threads (pose-fit chunks, hole-fill windows)");
#ifdef SUITCAP_INPAINTER_LAPLACIAN
    b.Add("w_temporal", &Options::w_temporal, "paper w_T = 100: weight of the temporal term")
        .Add("window", &Options::window, "paper: 150-frame windows")
        .Add("overlap", &Options::overlap, "paper: windows overlap by 50 frames")
        .Add("spatial", &Options::spatial, "dirichlet (paper eq. 9) or bilaplacian")
        .Add("solver", &Options::solver, "window solver: auto, direct (CHOLMOD) or pcg")
        .Add("max_displacement_mm", &Options::max_displacement_mm,
             "observations displaced more than this are no constraints (0: no limit)")
        .Add("modes", &Options::modes, "predict displacements from the model's displacement modes first")
        .Add("mode_ridge", &Options::mode_ridge, "ridge on the displacement modes' coefficients");
#endif
    return b;
  }

  explicit BodyInpainter(const Options& o)
      : o_(o), model_(std::make_unique<ActorModel>(ActorModel::FromFile(o.model))) {}

  InpaintResult Inpaint(const InpaintInput& in) override {
    const ActorModel& m = *model_;
    const int kf = static_cast<int>(in.frame_numbers.size());
    // The model's first vertices are the suit's corners; a model may have
    // more (mesh vertices added to close the rest mesh, never observed). The
    // first in.num_vertices model vertices are returned: the pipeline asks for
    // the suit's corners (what it writes to the C3D), `suitcap body fill` for
    // every model vertex (its meshes).
    const int corners = in.num_vertices;
    const int n = m.num_vertices();
    const int n_out = corners;
    if (static_cast<int>(in.points.size()) != kf) {
      throw Error("inpaint input: " + std::to_string(in.points.size()) + " point lists for " +
                  std::to_string(kf) + " frames");
    }
    if (n < corners) {
      throw Error(o_.model + ": the actor model has " + std::to_string(m.num_vertices()) +
                  " vertices but the suit has " + std::to_string(corners) +
                  " corners (a model built for another suit?)");
    }
    InpaintResult r;
    r.num_frames = kf;
    r.num_vertices = n_out;
    r.xyz.assign(3 * static_cast<size_t>(kf) * n_out, std::nan(""));
    r.state.assign(static_cast<size_t>(kf) * n_out, VertexState::kMissing);
    if (kf == 0) return r;

    // Observations per frame, validated.
    std::vector<std::vector<int>> ids(kf);
    std::vector<Eigen::MatrixX3d> pts(kf);
    for (int f = 0; f < kf; ++f) {
      std::vector<char> seen(n, 0);
      for (const Point3& p : in.points[f]) {
        if (p.corner_id < 0 || p.corner_id >= corners) {
          throw Error("frame " + std::to_string(in.frame_numbers[f]) + ": point with corner id " +
                      std::to_string(p.corner_id) + " outside the " + std::to_string(corners) + " corners");
        }
        if (!p.xyz_mm.allFinite()) {
          throw Error("frame " + std::to_string(in.frame_numbers[f]) + ": point of corner " +
                      std::to_string(p.corner_id) + " is not finite");
        }
        if (seen[p.corner_id]++) {
          throw Error("frame " + std::to_string(in.frame_numbers[f]) + ": corner " +
                      std::to_string(p.corner_id) + " given twice");
        }
        ids[f].push_back(p.corner_id);
      }
      pts[f].resize(ids[f].size(), 3);
      for (size_t k = 0; k < in.points[f].size(); ++k) pts[f].row(k) = in.points[f][k].xyz_mm.transpose();
    }

    // Poses: fitted where there are enough points, tracked along the
    // sequence in chunks (body/pose_fit.h TrackPoses); borrowed from the
    // nearest fitted frames elsewhere.
    const PoseTrack track = TrackPoses(m, ids, pts, o_.TrackOptions());
    const std::vector<char>& fitted = track.fitted;
    std::vector<ActorPose> pose(kf);
    for (int f = 0; f < kf; ++f) pose[f] = track.fits[f].pose;
    if (std::find(fitted.begin(), fitted.end(), 1) == fitted.end()) {
      throw Error("no frame has at least min_points = " + std::to_string(o_.min_points) +
                  " labeled points: cannot fit the actor model's pose");
    }
    for (int f = 0; f < kf; ++f) {
      if (fitted[f]) continue;
      int before = f - 1, after = f + 1;
      while (before >= 0 && !fitted[before]) --before;
      while (after < kf && !fitted[after]) ++after;
      if (before >= 0 && after < kf) {
        pose[f] = Interpolate(pose[before], pose[after], static_cast<double>(f - before) / (after - before));
      } else {
        pose[f] = pose[before >= 0 ? before : after];
      }
    }

#ifdef SUITCAP_INPAINTER_LAPLACIAN
    // Rest-frame displacements of the observations, hole-filled.
    DisplacementField field(kf, n);
    for (int f = 0; f < kf; ++f) {
      if (!fitted[f] || ids[f].empty()) continue;
      const Eigen::MatrixX3d rest = InverseSkin(m, pose[f], ids[f], pts[f]);
      for (size_t k = 0; k < ids[f].size(); ++k) {
        const Eigen::Vector3d d = (rest.row(k) - m.rest_vertices().row(ids[f][k])).transpose();
        if (o_.max_displacement_mm > 0 && d.norm() > o_.max_displacement_mm) continue;
        field.at(f, ids[f][k]) = d;
        field.observed[field.index(f, ids[f][k])] = 1;
      }
    }
    // The modes' prediction of every frame, subtracted from the observations
    // before filling and added back after.
    const std::vector<Eigen::MatrixX3d> predicted = PredictFromModes(m, field, fitted);
    if (!predicted.empty()) {
      for (int f = 0; f < kf; ++f) {
        for (int i = 0; i < n; ++i) {
          if (field.is_observed(f, i)) field.at(f, i) -= predicted[f].row(i).transpose();
        }
      }
    }
    const HoleFiller filler(CotangentLaplacian(m.rest_vertices(), m.Triangles()), o_.FillOptions());
    DisplacementField filled = filler.Fill(field);
    if (!predicted.empty()) {
      for (int f = 0; f < kf; ++f)
        for (int i = 0; i < n; ++i) filled.at(f, i) += predicted[f].row(i).transpose();
    }
#endif

    for (int f = 0; f < kf; ++f) {
#ifdef SUITCAP_INPAINTER_LAPLACIAN
      Eigen::MatrixX3d rest = m.rest_vertices();
      for (int i = 0; i < n; ++i) rest.row(i) += filled.at(f, i).transpose();
      const Eigen::MatrixX3d v = Skin(m, pose[f], rest);
#else
      const Eigen::MatrixX3d v = Skin(m, pose[f]);
#endif
      for (int i = 0; i < n_out; ++i) {
        const size_t e = static_cast<size_t>(f) * n_out + i;
        for (int c = 0; c < 3; ++c) r.xyz[3 * e + c] = v(i, c);
        r.state[e] = VertexState::kFilled;
      }
      for (size_t k = 0; k < ids[f].size(); ++k) {
        const size_t e = static_cast<size_t>(f) * n_out + ids[f][k];
        for (int c = 0; c < 3; ++c) r.xyz[3 * e + c] = pts[f](k, c);
        r.state[e] = VertexState::kObserved;
      }
    }
    return r;
  }

 private:
#ifdef SUITCAP_INPAINTER_LAPLACIAN
  // μ + Σ_r c_r B_r per frame, c by ridge least squares on the frame's
  // observed displacements (fitted frames), linearly interpolated between
  // the nearest such frames elsewhere. Empty without modes.
  std::vector<Eigen::MatrixX3d> PredictFromModes(const ActorModel& m, const DisplacementField& field,
                                                 const std::vector<char>& fitted) const {
    const int r = o_.modes ? static_cast<int>(m.modes().size()) : 0;
    if (r == 0) return {};
    const int kf = field.num_frames, n = field.num_vertices;
    std::vector<Eigen::VectorXd> c(kf);
    std::vector<char> have(kf, 0);
    for (int f = 0; f < kf; ++f) {
      if (!fitted[f]) continue;
      Eigen::MatrixXd a = o_.mode_ridge * Eigen::MatrixXd::Identity(r, r);
      Eigen::VectorXd b = Eigen::VectorXd::Zero(r);
      int count = 0;
      for (int i = 0; i < n; ++i) {
        if (!field.is_observed(f, i)) continue;
        ++count;
        const Eigen::Vector3d y = field.at(f, i) - m.mode_mean().row(i).transpose();
        for (int p = 0; p < r; ++p) {
          const Eigen::Vector3d bp = m.modes()[p].row(i).transpose();
          b[p] += bp.dot(y);
          for (int q = 0; q <= p; ++q) a(p, q) += bp.dot(m.modes()[q].row(i).transpose());
        }
      }
      if (count == 0) continue;
      c[f] = a.selfadjointView<Eigen::Lower>().ldlt().solve(b);
      have[f] = 1;
    }
    if (std::find(have.begin(), have.end(), 1) == have.end()) return {};
    std::vector<Eigen::MatrixX3d> out(kf);
    for (int f = 0; f < kf; ++f) {
      if (!have[f]) {
        int before = f - 1, after = f + 1;
        while (before >= 0 && !have[before]) --before;
        while (after < kf && !have[after]) ++after;
        if (before >= 0 && after < kf) {
          const double s = static_cast<double>(f - before) / (after - before);
          c[f] = (1 - s) * c[before] + s * c[after];
        } else {
          c[f] = c[before >= 0 ? before : after];
        }
      }
      out[f] = m.mode_mean();
      for (int p = 0; p < r; ++p) out[f] += c[f][p] * m.modes()[p];
    }
    return out;
  }
#endif

  // (1 − s) a + s b: translations linearly, each joint's rotation along the
  // geodesic R_a exp(s log(R_aᵀ R_b)).
  static ActorPose Interpolate(const ActorPose& a, const ActorPose& b, double s) {
    ActorPose p = a;
    p.root_translation_mm = (1 - s) * a.root_translation_mm + s * b.root_translation_mm;
    for (size_t j = 0; j < a.rotations.size(); ++j) {
      const Eigen::Matrix3d ra = RotationFromVector(a.rotations[j]);
      const Eigen::Matrix3d rel = ra.transpose() * RotationFromVector(b.rotations[j]);
      p.rotations[j] = VectorFromRotation(ra * RotationFromVector(s * VectorFromRotation(rel)));
    }
    return p;
  }

  Options o_;
  std::unique_ptr<ActorModel> model_;
};

}  // namespace
}  // namespace suitcap

#ifdef SUITCAP_INPAINTER_LAPLACIAN
SUITCAP_INPAINTER_PLUGIN(suitcap::BodyInpainter, "laplacian", "1.0.0",
                         "paper 5.2: actor-model pose fit + spatio-temporal Laplacian hole filling of the "
                         "non-articulated displacements (w_T 100, 150/50-frame windows, CHOLMOD)")
#else
SUITCAP_INPAINTER_PLUGIN(suitcap::BodyInpainter, "lbs", "1.0.0",
                         "actor-model pose fit; missing corners from linear blend skinning only (baseline)")
#endif
