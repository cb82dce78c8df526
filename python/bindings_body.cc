// suitcap._core: the body-model functions (modules/body, docs/body.md) for
// Python: model refinement (paper eq. 5–7) and filling the rest mesh's holes.
// Arrays cross as numpy (float64 mm, int indices); the model crosses as its
// suitcap.actor-model JSON text so that both sides validate the same file.
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <limits>
#include <optional>
#include <string>

#include "body/refine.h"
#include "body/rest_mesh.h"
#include "util/error.h"

namespace py = pybind11;

void BindBody(py::module_& m) {
  // --- refinement (modules/body/refine.h) ---
  // Options: the RefineOptions fields by name, pose fit ones as pose_*.
  auto refine_options = [](const py::dict& options) {
    suitcap::RefineOptions o;
    for (const auto& [key, value] : options) {
      const std::string k = py::str(key);
      if (k == "lambda_g") {
        o.lambda_g = value.cast<double>();
      } else if (k == "lambda_j") {
        o.lambda_j = value.cast<double>();
      } else if (k == "max_rounds") {
        o.max_rounds = static_cast<int>(value.cast<double>());
      } else if (k == "min_relative_decrease") {
        o.min_relative_decrease = value.cast<double>();
      } else if (k == "weight_radius_mm") {
        o.weight_radius_mm = value.cast<double>();
      } else if (k == "outlier_mm") {
        o.outlier_mm = value.cast<double>();
      } else if (k == "geodesic") {  // "exact" or "heat"
        const std::string g = py::str(value);
        if (g != "exact" && g != "heat")
          throw py::value_error("body_refine: option 'geodesic': expected 'exact' or 'heat', got '" + g +
                                "'");
        o.geodesic = g == "exact" ? suitcap::GeodesicMethod::kExact : suitcap::GeodesicMethod::kHeat;
      } else if (k == "min_points") {
        o.min_points = static_cast<int>(value.cast<double>());
      } else if (k == "num_threads") {
        o.num_threads = static_cast<int>(value.cast<double>());
      } else if (k == "pose_huber_mm") {
        o.pose.huber_mm = value.cast<double>();
      } else if (k == "pose_prior") {
        o.pose.pose_prior = value.cast<double>();
      } else if (k == "pose_max_iterations") {
        o.pose.max_iterations = static_cast<int>(value.cast<double>());
      } else {
        throw py::value_error(
            "body_refine: unknown option '" + k +
            "' (expected lambda_g, lambda_j, max_rounds, min_relative_decrease, weight_radius_mm, "
            "outlier_mm, geodesic, min_points, num_threads, pose_huber_mm, pose_prior, "
            "pose_max_iterations)");
      }
    }
    return o;
  };
  auto round_dict = [](const suitcap::RefineRound& r) {
    return py::dict(py::arg("round") = r.round, py::arg("loss") = r.loss, py::arg("fit") = r.fit,
                    py::arg("geodesic") = r.geodesic, py::arg("joints") = r.joints,
                    py::arg("rms_mm") = r.rms_mm, py::arg("outliers") = r.outliers,
                    py::arg("step_loss") = r.step_loss, py::arg("seconds") = r.seconds,
                    py::arg("pose_seconds") = r.pose_seconds);
  };
  m.def(
      "body_refine",
      [refine_options, round_dict](const std::string& model_json, const py::list& frames,
                                   const py::dict& options, const py::object& progress) {
        using suitcap::Error;
        const suitcap::ActorModel model = suitcap::ActorModel::FromJson(model_json, "model");
        const suitcap::RefineOptions o = refine_options(options);
        std::vector<suitcap::RefineFrame> fs;
        for (size_t k = 0; k < frames.size(); ++k) {
          const auto t = frames[k].cast<py::tuple>();
          if (t.size() != 2)
            throw Error("body_refine: frames[" + std::to_string(k) + "]: expected (ids, points)");
          const auto ids = t[0].cast<py::array_t<int64_t, py::array::c_style | py::array::forcecast>>();
          const auto pts = t[1].cast<py::array_t<double, py::array::c_style | py::array::forcecast>>();
          if (ids.ndim() != 1)
            throw Error("body_refine: frames[" + std::to_string(k) + "]: ids: expected (P,)");
          if (pts.ndim() != 2 || pts.shape(1) != 3)
            throw Error("body_refine: frames[" + std::to_string(k) + "]: points: expected (P, 3)");
          suitcap::RefineFrame f;
          const auto id = ids.unchecked<1>();
          for (py::ssize_t i = 0; i < ids.shape(0); ++i) f.vertices.push_back(static_cast<int>(id(i)));
          const auto p = pts.unchecked<2>();
          f.points.resize(pts.shape(0), 3);
          for (py::ssize_t i = 0; i < pts.shape(0); ++i)
            for (int c = 0; c < 3; ++c) f.points(i, c) = p(i, c);
          fs.push_back(std::move(f));
        }
        std::function<void(const suitcap::RefineRound&)> cb;
        if (!progress.is_none()) {
          cb = [&](const suitcap::RefineRound& r) {
            py::gil_scoped_acquire acquire;
            progress(round_dict(r));
          };
        }
        std::optional<suitcap::RefineResult> res;
        {
          py::gil_scoped_release release;
          res.emplace(suitcap::RefineModel(model, fs, o, cb));
        }
        const int nm = model.num_joints();
        py::array_t<double> poses(
            {static_cast<py::ssize_t>(res->poses.size()), static_cast<py::ssize_t>(1 + nm), py::ssize_t{3}});
        auto pp = poses.mutable_unchecked<3>();
        for (size_t k = 0; k < res->poses.size(); ++k) {
          for (int c = 0; c < 3; ++c) {
            pp(k, 0, c) = res->poses[k].root_translation_mm[c];
            for (int j = 0; j < nm; ++j) pp(k, 1 + j, c) = res->poses[k].rotations[j][c];
          }
        }
        py::list rounds;
        for (const auto& r : res->rounds) rounds.append(round_dict(r));
        py::dict report(
            py::arg("rounds") = rounds, py::arg("initial_loss") = res->initial.loss,
            py::arg("initial_rms_mm") = res->initial_rms_mm, py::arg("final_rms_mm") = res->final_rms_mm,
            py::arg("unobserved_vertices") = res->unobserved_vertices, py::arg("outliers") = res->outliers,
            py::arg("converged") = res->converged, py::arg("poses") = poses);
        return py::make_tuple(res->model.ToJson(), report);
      },
      py::arg("model_json"), py::arg("frames"), py::arg("options") = py::dict(),
      py::arg("progress") = py::none(),
      "Refine an actor model on training frames [(ids (P,), points (P, 3) mm)] (paper eq. 5-7, "
      "modules/body/refine.h): (refined model JSON, report dict; report['poses'] is (K, 1 + M, 3): row 0 the "
      "root translation (mm), then the joints' rotation vectors (rad)). progress(dict) is called after each "
      "round.");
  m.def(
      "body_geodesic_matrix",
      [](const std::string& model_json, const std::string& method) {
        if (method != "exact" && method != "heat")
          throw py::value_error("body_geodesic_matrix: method: expected 'exact' or 'heat', got '" + method +
                                "'");
        const suitcap::ActorModel model = suitcap::ActorModel::FromJson(model_json, "model");
        Eigen::MatrixXd g;
        {
          py::gil_scoped_release release;
          g = suitcap::GeodesicMatrix(
              model, method == "exact" ? suitcap::GeodesicMethod::kExact : suitcap::GeodesicMethod::kHeat);
        }
        py::array_t<double> out({static_cast<py::ssize_t>(g.rows()), static_cast<py::ssize_t>(g.cols())});
        auto o = out.mutable_unchecked<2>();
        for (Eigen::Index i = 0; i < g.rows(); ++i)
          for (Eigen::Index j = 0; j < g.cols(); ++j) o(i, j) = g(i, j);
        return out;
      },
      py::arg("model_json"), py::arg("method") = "exact",
      "g (N, M) of L_g (mm): geodesic distance on the rest mesh from each vertex to the nearest vertex with "
      "initial weight for each joint (Euclidean across open seams, inf for a joint no vertex weighs).");

  // --- rest mesh (modules/body/rest_mesh.h) ---
  m.def(
      "body_fill_holes",
      [](py::array_t<double, py::array::c_style | py::array::forcecast> vertices,
         py::array_t<int64_t, py::array::c_style | py::array::forcecast> triangles,
         py::array_t<int64_t, py::array::c_style | py::array::forcecast> opening, double max_perimeter_mm) {
        using suitcap::Error;
        if (vertices.ndim() != 2 || vertices.shape(1) != 3)
          throw Error("body_fill_holes: vertices: expected an (N, 3) array");
        if (triangles.ndim() != 2 || triangles.shape(1) != 3)
          throw Error("body_fill_holes: triangles: expected a (T, 3) array");
        if (opening.ndim() != 1) throw Error("body_fill_holes: opening_of_vertex: expected an (N,) array");
        const auto r = vertices.unchecked<2>();
        Eigen::MatrixX3d v(vertices.shape(0), 3);
        for (py::ssize_t i = 0; i < vertices.shape(0); ++i)
          for (int c = 0; c < 3; ++c) v(i, c) = r(i, c);
        const auto q = triangles.unchecked<2>();
        std::vector<std::array<int, 3>> ts(triangles.shape(0));
        for (py::ssize_t i = 0; i < triangles.shape(0); ++i)
          for (int c = 0; c < 3; ++c) ts[i][c] = static_cast<int>(q(i, c));
        const auto o = opening.unchecked<1>();
        std::vector<int> os(opening.shape(0));
        for (py::ssize_t i = 0; i < opening.shape(0); ++i) os[i] = static_cast<int>(o(i));
        suitcap::HoleFillingResult res;
        {
          py::gil_scoped_release release;
          res = suitcap::FillHoles(v, ts, os, max_perimeter_mm);
        }
        py::array_t<int32_t> tris({static_cast<py::ssize_t>(res.triangles.size()), py::ssize_t{3}});
        auto t = tris.mutable_unchecked<2>();
        for (size_t i = 0; i < res.triangles.size(); ++i)
          for (int c = 0; c < 3; ++c) t(i, c) = res.triangles[i][c];
        py::dict report(py::arg("holes_filled") = res.holes_filled,
                        py::arg("holes_failed") = res.holes_failed, py::arg("open_loops") = res.open_loops,
                        py::arg("open_loop_lengths_mm") = res.open_loop_lengths_mm);
        return py::make_tuple(tris, report);
      },
      py::arg("vertices"), py::arg("triangles"), py::arg("opening_of_vertex"),
      py::arg("max_perimeter_mm") = std::numeric_limits<double>::infinity(),
      "Fill the holes of an oriented triangle mesh but its openings (modules/body/rest_mesh.h): (new "
      "triangles (T, 3) int32, report dict: holes_filled, holes_failed, open_loops (vertex lists, longest "
      "first), open_loop_lengths_mm).");
}
