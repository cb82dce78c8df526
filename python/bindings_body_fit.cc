// suitcap._core: per-frame pose fits of an actor model along a sequence
// (modules/body/pose_fit.h), for scoring a model's fit error (paper Table
// "model fit error": the model fixed, every frame's pose fitted to its
// points), and the hole filling of a displacement field alone
// (modules/body/hole_fill.h), for its benchmark and cross-checks.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "body/actor_model.h"
#include "body/hole_fill.h"
#include "body/mesh_ops.h"
#include "body/pose_fit.h"
#include "body/skinning.h"
#include "util/error.h"

namespace py = pybind11;

namespace {

using Frames = std::vector<std::pair<py::array_t<long long, py::array::c_style | py::array::forcecast>,
                                     py::array_t<double, py::array::c_style | py::array::forcecast>>>;

py::tuple FitPoses(const std::string& model_json, const Frames& frames, double huber_mm, double pose_prior,
                   int max_iterations, int chunk_frames, int threads) {
  using namespace suitcap;
  const ActorModel model = ActorModel::FromJson(model_json, "model");
  const int m = model.num_joints();
  std::vector<std::vector<int>> ids(frames.size());
  std::vector<Eigen::MatrixX3d> pts(frames.size());
  for (size_t k = 0; k < frames.size(); ++k) {
    const auto& [a, b] = frames[k];
    if (b.ndim() != 2 || b.shape(1) != 3 || b.shape(0) != a.size()) {
      throw py::value_error("frames[" + std::to_string(k) + "]: expected (P,) ids and (P, 3) points");
    }
    for (py::ssize_t i = 0; i < a.size(); ++i) ids[k].push_back(static_cast<int>(a.data()[i]));
    pts[k].resize(b.shape(0), 3);
    for (py::ssize_t i = 0; i < b.shape(0); ++i) {
      for (int c = 0; c < 3; ++c) pts[k](i, c) = b.at(i, c);
    }
  }
  PoseTrackOptions opt;
  opt.fit.huber_mm = huber_mm;
  opt.fit.pose_prior = pose_prior;
  opt.fit.max_iterations = max_iterations;
  opt.min_points = 3;
  opt.chunk_frames = chunk_frames;
  opt.num_threads = threads;
  py::array_t<double> poses(
      {static_cast<py::ssize_t>(frames.size()), static_cast<py::ssize_t>(1 + m), py::ssize_t{3}});
  py::array_t<double> rms(static_cast<py::ssize_t>(frames.size()));
  auto P = poses.mutable_unchecked<3>();
  auto R = rms.mutable_unchecked<1>();
  {
    py::gil_scoped_release release;
    // The inpainters' tracking (body/pose_fit.h TrackPoses).
    const PoseTrack track = TrackPoses(model, ids, pts, opt);
    for (size_t k = 0; k < frames.size(); ++k) {
      const double nan = std::numeric_limits<double>::quiet_NaN();
      const PoseFitResult& r = track.fits[k];
      R(k) = track.fitted[k] ? r.rms_mm : nan;
      for (int c = 0; c < 3; ++c) P(k, 0, c) = track.fitted[k] ? r.pose.root_translation_mm[c] : nan;
      for (int j = 0; j < m; ++j)
        for (int c = 0; c < 3; ++c) P(k, 1 + j, c) = track.fitted[k] ? r.pose.rotations[j][c] : nan;
    }
  }
  return py::make_tuple(poses, rms);
}

py::tuple HoleFill(const std::string& model_json,
                   py::array_t<double, py::array::c_style | py::array::forcecast> displacements,
                   py::array_t<bool, py::array::c_style | py::array::forcecast> observed,
                   const py::dict& options) {
  using namespace suitcap;
  const ActorModel model = ActorModel::FromJson(model_json, "model");
  const int n = model.num_vertices();
  if (displacements.ndim() != 3 || displacements.shape(1) != n || displacements.shape(2) != 3)
    throw Error("body_hole_fill: displacements: expected (K, " + std::to_string(n) + ", 3)");
  const int kf = static_cast<int>(displacements.shape(0));
  if (observed.ndim() != 2 || observed.shape(0) != kf || observed.shape(1) != n)
    throw Error("body_hole_fill: observed: expected (" + std::to_string(kf) + ", " + std::to_string(n) + ")");
  HoleFillOptions o;
  for (const auto& [key, value] : options) {
    const std::string k = py::str(key);
    if (k == "w_temporal") {
      o.w_temporal = value.cast<double>();
    } else if (k == "window") {
      o.window = value.cast<int>();
    } else if (k == "overlap") {
      o.overlap = value.cast<int>();
    } else if (k == "threads") {
      o.num_threads = value.cast<int>();
    } else if (k == "pcg_tolerance") {
      o.pcg_tolerance = value.cast<double>();
    } else if (k == "spatial") {
      if (!SpatialEnergyFromName(value.cast<std::string>(), &o.spatial))
        throw Error("body_hole_fill: option 'spatial': expected dirichlet or bilaplacian");
    } else if (k == "solver") {
      if (!HoleFillSolverFromName(value.cast<std::string>(), &o.solver))
        throw Error("body_hole_fill: option 'solver': expected auto, direct or pcg");
    } else {
      throw Error("body_hole_fill: unknown option '" + k +
                  "' (expected w_temporal, window, overlap, threads, spatial, solver, pcg_tolerance)");
    }
  }
  std::string err;
  if (!o.Check(&err)) throw Error("body_hole_fill: option " + err);
  DisplacementField field(kf, n);
  std::copy(displacements.data(), displacements.data() + field.xyz.size(), field.xyz.begin());
  for (size_t e = 0; e < field.observed.size(); ++e) field.observed[e] = observed.data()[e] ? 1 : 0;
  HoleFillReport rep;
  DisplacementField filled;
  {
    py::gil_scoped_release release;
    const HoleFiller filler(CotangentLaplacian(model.rest_vertices(), model.Triangles()), o);
    filled = filler.Fill(field, &rep);
  }
  py::array_t<double> out({static_cast<py::ssize_t>(kf), static_cast<py::ssize_t>(n), py::ssize_t{3}});
  std::copy(filled.xyz.begin(), filled.xyz.end(), out.mutable_data());
  py::dict r(py::arg("windows") = rep.windows.size(), py::arg("unknowns") = rep.unknowns,
             py::arg("zero_components") = rep.zero_components,
             py::arg("weak_components") = rep.weak_components, py::arg("direct_windows") = rep.direct_windows,
             py::arg("pcg_windows") = rep.pcg_windows, py::arg("pcg_max_iterations") = rep.pcg_max_iterations,
             py::arg("assemble_seconds") = rep.assemble_seconds,
             py::arg("factor_seconds") = rep.factor_seconds, py::arg("solve_seconds") = rep.solve_seconds,
             py::arg("total_seconds") = rep.total_seconds);
  return py::make_tuple(out, r);
}

}  // namespace

void BindBodyFit(py::module_& m) {
  m.def("body_fit_poses", &FitPoses, py::arg("model_json"), py::arg("frames"), py::arg("huber_mm") = 5.0,
        py::arg("pose_prior") = 100.0, py::arg("max_iterations") = 50, py::arg("chunk_frames") = 25,
        py::arg("threads") = 1,
        "fit the pose of every frame (tracked along the sequence in chunks, as the inpainters do: "
        "body/pose_fit.h TrackPoses) with the model fixed: "
        "(poses (K, 1 + M, 3): root translation mm then rotation vectors, rms_mm (K,)); NaN for frames of < "
        "3 points");
  m.def("body_hole_fill", &HoleFill, py::arg("model_json"), py::arg("displacements"), py::arg("observed"),
        py::arg("options") = py::dict(),
        "fill a rest-frame displacement field (K, N, 3) mm known where observed (K, N) over the model's rest "
        "mesh "
        "(paper eq. 8-10; modules/body/hole_fill.h): (filled (K, N, 3), report dict with the windows, "
        "unknowns, "
        "solver and seconds)");
}
