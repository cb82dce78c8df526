// suitcap._core: per-frame pose fits of an actor model along a sequence
// (modules/body/pose_fit.h), for scoring a model's fit error (paper Table
// "model fit error": the model fixed, every frame's pose fitted to its points).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "body/actor_model.h"
#include "body/pose_fit.h"
#include "body/skinning.h"

namespace py = pybind11;

namespace {

using Frames = std::vector<std::pair<py::array_t<long long, py::array::c_style | py::array::forcecast>,
                                     py::array_t<double, py::array::c_style | py::array::forcecast>>>;

py::tuple FitPoses(const std::string& model_json, const Frames& frames, double huber_mm, double pose_prior,
                   int max_iterations) {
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
  PoseFitOptions opt;
  opt.huber_mm = huber_mm;
  opt.pose_prior = pose_prior;
  opt.max_iterations = max_iterations;
  py::array_t<double> poses(
      {static_cast<py::ssize_t>(frames.size()), static_cast<py::ssize_t>(1 + m), py::ssize_t{3}});
  py::array_t<double> rms(static_cast<py::ssize_t>(frames.size()));
  auto P = poses.mutable_unchecked<3>();
  auto R = rms.mutable_unchecked<1>();
  {
    py::gil_scoped_release release;
    ActorPose prev;
    bool have_prev = false;
    for (size_t k = 0; k < frames.size(); ++k) {
      if (ids[k].size() < 3) {
        R(k) = std::numeric_limits<double>::quiet_NaN();
        for (int j = 0; j <= m; ++j)
          for (int c = 0; c < 3; ++c) P(k, j, c) = std::numeric_limits<double>::quiet_NaN();
        continue;
      }
      // Warm start from the previous frame, or the rigid start where it explains the points better
      // (the same rule as the inpainters).
      ActorPose start = RigidStartPose(model, ids[k], pts[k]);
      if (have_prev && PoseRmsMm(model, prev, ids[k], pts[k]) < PoseRmsMm(model, start, ids[k], pts[k]))
        start = prev;
      const PoseFitResult r = FitPose(model, ids[k], pts[k], start, opt);
      prev = r.pose;
      have_prev = true;
      R(k) = r.rms_mm;
      for (int c = 0; c < 3; ++c) P(k, 0, c) = r.pose.root_translation_mm[c];
      for (int j = 0; j < m; ++j)
        for (int c = 0; c < 3; ++c) P(k, 1 + j, c) = r.pose.rotations[j][c];
    }
  }
  return py::make_tuple(poses, rms);
}

}  // namespace

void BindBodyFit(py::module_& m) {
  m.def("body_fit_poses", &FitPoses, py::arg("model_json"), py::arg("frames"), py::arg("huber_mm") = 5.0,
        py::arg("pose_prior") = 1.0, py::arg("max_iterations") = 50,
        "fit the pose of every frame (warm-started along the sequence) with the model fixed: "
        "(poses (K, 1 + M, 3): root translation mm then rotation vectors, rms_mm (K,)); NaN for frames of < "
        "3 points");
}
