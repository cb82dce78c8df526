// suitcap._core: Python access to the same stages and per-image / per-frame
// pipeline that suitcap-run uses (never a re-implementation). Errors arrive
// as suitcap.Error (a RuntimeError) with the C++ message.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <cstring>

#include "camera/camera.h"
#include "pipeline/pipeline.h"
#include "quads/candidate_quads.h"
#include "stages/plugin_abi.h"
#include "suit/suit.h"
#include "util/error.h"

namespace py = pybind11;
using namespace suitcap;

namespace {

cv::Mat GreyFromArray(const py::array& a) {
  auto arr = py::array_t<uint8_t, py::array::c_style | py::array::forcecast>::ensure(a);
  if (!arr || arr.ndim() != 2) throw Error("expected a 2-D uint8 grey image");
  return cv::Mat(static_cast<int>(arr.shape(0)), static_cast<int>(arr.shape(1)), CV_8UC1,
                 const_cast<uint8_t*>(arr.data()))
      .clone();
}

py::dict ImageResultToDict(const ImageResult& r) {
  py::array_t<double> corners({static_cast<py::ssize_t>(r.corners.size()), py::ssize_t{3}});
  auto c = corners.mutable_unchecked<2>();
  for (size_t i = 0; i < r.corners.size(); ++i) {
    c(i, 0) = r.corners[i].x;
    c(i, 1) = r.corners[i].y;
    c(i, 2) = r.corners[i].score;
  }
  py::list quads;
  for (const AcceptedQuad& q : r.labeling.quads) {
    py::dict d;
    d["code"] = q.code;
    d["corners"] = q.corners;
    d["confidence"] = q.confidence;
    d["source"] = QuadSourceName(q.source);
    quads.append(d);
  }
  py::dict out;
  out["corners"] = corners;
  out["quads"] = quads;
  out["labels"] = r.labeling.labels;
  out["num_candidates"] = r.num_candidates;
  out["timings_ms"] =
      py::dict(py::arg("corners") = r.timings.corners_ms, py::arg("quads") = r.timings.quads_ms,
               py::arg("classify") = r.timings.classify_ms, py::arg("label") = r.timings.label_ms);
  return out;
}

std::vector<std::filesystem::path> Paths(const std::vector<std::string>& v) {
  return std::vector<std::filesystem::path>(v.begin(), v.end());
}

// Owns the registry the pipeline refers to, and one worker.
class PyPipeline {
 public:
  PyPipeline(const std::string& config, const std::vector<std::string>& overrides,
             const std::vector<std::string>& plugin_path)
      : config_(PipelineConfig::Load(config, overrides)),
        registry_(SearchPath(config_, plugin_path)),
        pipeline_(config_, registry_),
        worker_(pipeline_.CreateWorker()) {}

  py::list DetectCorners(const py::array& image) {
    const cv::Mat grey = GreyFromArray(image);
    std::vector<Corner> corners;
    {
      py::gil_scoped_release release;
      corners = worker_.corner_detector->Detect(grey);
    }
    py::list out;
    for (const Corner& c : corners) out.append(py::make_tuple(c.x, c.y, c.score));
    return out;
  }

  py::dict ProcessImage(const py::array& image, const Suit& suit) {
    const cv::Mat grey = GreyFromArray(image);
    ImageResult r;
    {
      py::gil_scoped_release release;
      r = pipeline_.ProcessImage(worker_, grey, suit);
    }
    return ImageResultToDict(r);
  }

  // pixels: (N, 4, S, S) uint8 rectified candidates (as candidate_quads gives).
  py::list ClassifyQuads(const py::array& pixels) {
    auto arr = py::array_t<uint8_t, py::array::c_style | py::array::forcecast>::ensure(pixels);
    if (!arr || arr.ndim() != 4 || arr.shape(1) != 4 || arr.shape(2) != arr.shape(3)) {
      throw Error("classify_quads: expected an (N, 4, S, S) uint8 array");
    }
    QuadBatchView view{static_cast<int>(arr.shape(0)), static_cast<int>(arr.shape(2)), arr.data()};
    std::vector<QuadResult> results;
    {
      py::gil_scoped_release release;
      results = worker_.quad_classifier->Classify(view);
    }
    py::list out;
    for (const QuadResult& r : results)
      out.append(py::make_tuple(r.candidate, r.orientation, r.code, r.confidence));
    return out;
  }

  // The per-frame stage: labeled observations (corner_id, camera index, x, y)
  // of one frame -> labeled 3D points, with the config's triangulator.
  py::list Triangulate(const std::string& rig_dir,
                       const std::vector<std::tuple<int, int, double, double>>& obs) {
    const Rig rig = Rig::FromDirectory(rig_dir);
    std::vector<Observation> o;
    for (const auto& [id, cam, x, y] : obs) o.push_back({id, cam, Eigen::Vector2d(x, y)});
    std::vector<Point3> pts;
    {
      py::gil_scoped_release release;
      pts = worker_.triangulator->Triangulate(rig, o);
    }
    py::list out;
    for (const Point3& p : pts) {
      py::dict d;
      d["id"] = p.corner_id;
      d["xyz_mm"] = std::array<double, 3>{p.xyz_mm.x(), p.xyz_mm.y(), p.xyz_mm.z()};
      d["mean_reproj_px"] = p.mean_reproj_px;
      d["cameras"] = p.cameras;
      d["residuals_px"] = p.residuals_px;
      d["rejected_cameras"] = p.rejected_cameras;
      out.append(d);
    }
    return out;
  }

  // The sequence stage: labeled points of K frames -> complete vertices with
  // the config's inpainter (as RunCapture builds its input; no suit quads).
  py::tuple Inpaint(const std::vector<int>& frame_numbers, int num_vertices, const py::list& points) {
    if (static_cast<size_t>(points.size()) != frame_numbers.size())
      throw Error("inpaint: " + std::to_string(points.size()) + " point lists for " +
                  std::to_string(frame_numbers.size()) + " frames");
    if (num_vertices < 1) throw Error("inpaint: num_vertices must be >= 1");
    InpaintInput in;
    in.num_vertices = num_vertices;
    in.frame_numbers = frame_numbers;
    for (size_t k = 0; k < frame_numbers.size(); ++k) {
      const auto t = points[k].cast<py::tuple>();
      if (t.size() != 2) throw Error("inpaint: points[" + std::to_string(k) + "]: expected (ids, xyz)");
      const auto ids = t[0].cast<py::array_t<int64_t, py::array::c_style | py::array::forcecast>>();
      const auto xyz = t[1].cast<py::array_t<double, py::array::c_style | py::array::forcecast>>();
      if (ids.ndim() != 1 || xyz.ndim() != 2 || xyz.shape(1) != 3 || xyz.shape(0) != ids.shape(0))
        throw Error("inpaint: points[" + std::to_string(k) + "]: expected ids (P,) and xyz (P, 3)");
      const auto id = ids.unchecked<1>();
      const auto p = xyz.unchecked<2>();
      std::vector<Point3> frame(ids.shape(0));
      for (py::ssize_t i = 0; i < ids.shape(0); ++i) {
        if (id(i) < 0 || id(i) >= num_vertices)
          throw Error("inpaint: points[" + std::to_string(k) + "]: id " + std::to_string(id(i)) +
                      " out of range [0, " + std::to_string(num_vertices) + ")");
        frame[i].corner_id = static_cast<int>(id(i));
        frame[i].xyz_mm = Eigen::Vector3d(p(i, 0), p(i, 1), p(i, 2));
      }
      in.points.push_back(std::move(frame));
    }
    InpaintResult r;
    {
      py::gil_scoped_release release;
      r = pipeline_.CreateInpainter()->Inpaint(in);
    }
    const py::ssize_t kf = r.num_frames, n = r.num_vertices;
    py::array_t<double> xyz({kf, n, py::ssize_t{3}});
    py::array_t<int8_t> state({kf, n});
    std::memcpy(xyz.mutable_data(), r.xyz.data(), r.xyz.size() * sizeof(double));
    auto st = state.mutable_unchecked<2>();
    for (py::ssize_t k = 0; k < kf; ++k)
      for (py::ssize_t i = 0; i < n; ++i)
        st(k, i) = static_cast<int8_t>(r.state[k * n + i]);  // VertexState values
    return py::make_tuple(xyz, state);
  }

  std::string config_hash() const { return config_.Hash(); }

 private:
  static std::vector<std::filesystem::path> SearchPath(const PipelineConfig& c,
                                                       const std::vector<std::string>& extra) {
    std::vector<std::filesystem::path> dirs = Paths(extra);
    for (const auto& p : c.plugin_path) dirs.push_back(p);
    return PluginSearchPath(dirs);
  }
  PipelineConfig config_;
  PluginRegistry registry_;
  Pipeline pipeline_;
  Worker worker_;
};

}  // namespace

void BindBody(py::module_& m);     // bindings_body.cc
void BindBodyFit(py::module_& m);  // bindings_body_fit.cc

PYBIND11_MODULE(_core, m) {
  m.doc() = "suitcap C++ core: cameras (libmrcal), suits, stage plugins, the pipeline";
  py::register_exception<Error>(m, "Error", PyExc_RuntimeError);
  m.attr("PLUGIN_ABI_VERSION") = SUITCAP_PLUGIN_ABI_VERSION;

  py::class_<Camera>(m, "Camera")
      .def_static("from_file", &Camera::FromFile, py::arg("path"))
      .def_static(
          "from_parameters",
          [](const std::string& name, const std::string& lensmodel, std::vector<double> intrinsics,
             std::array<double, 6> rt, int w,
             int h) { return Camera::FromParameters(name, lensmodel, std::move(intrinsics), rt, w, h); },
          py::arg("name"), py::arg("lensmodel"), py::arg("intrinsics"), py::arg("rt_cam_from_world"),
          py::arg("width"), py::arg("height"))
      .def("write_file", &Camera::WriteFile, py::arg("path"))
      .def_property_readonly("name", &Camera::name)
      .def_property_readonly("lensmodel", &Camera::lensmodel)
      .def_property_readonly("intrinsics", &Camera::intrinsics)
      .def_property_readonly("rt_cam_from_world", &Camera::rt_cam_from_world)
      .def_property_readonly("width", &Camera::width)
      .def_property_readonly("height", &Camera::height)
      .def("center_in_world", &Camera::CenterInWorld)
      .def(
          "project",
          [](const Camera& cam, py::array_t<double, py::array::c_style | py::array::forcecast> pts) {
            if (pts.ndim() != 2 || pts.shape(1) != 3) throw Error("project: expected an (N, 3) array");
            py::array_t<double> out({pts.shape(0), py::ssize_t{2}});
            auto p = pts.unchecked<2>();
            auto o = out.mutable_unchecked<2>();
            for (py::ssize_t i = 0; i < pts.shape(0); ++i) {
              Eigen::Vector2d q;
              cam.Project(Eigen::Vector3d(p(i, 0), p(i, 1), p(i, 2)), &q);
              o(i, 0) = q.x();
              o(i, 1) = q.y();
            }
            return out;
          },
          py::arg("points_in_world_mm"), "project (N, 3) world points (mm) to (N, 2) pixels (mrcal)")
      .def("unproject",
           [](const Camera& cam, double x, double y) { return cam.Unproject(Eigen::Vector2d(x, y)); });

  py::class_<Suit>(m, "Suit")
      .def_static("from_file", &Suit::FromFile, py::arg("path"))
      .def_property_readonly("name", &Suit::name)
      .def_property_readonly("alphabet", &Suit::alphabet)
      .def_property_readonly("num_corners", &Suit::num_corners)
      .def_property_readonly("codes",
                             [](const Suit& s) {
                               std::vector<std::pair<std::string, std::array<int, 4>>> out;
                               for (const auto& c : s.codes()) out.emplace_back(c.code, c.corners);
                               return out;
                             })
      .def("label", &Suit::Label, py::arg("code"), py::arg("i_q"),
           "the paper's l(code, i_q): corner id of corner i_q (0..3 clockwise from the code's top-left)");

  m.def(
      "list_plugins",
      [](const std::vector<std::string>& plugin_path) {
        PluginRegistry reg(PluginSearchPath(Paths(plugin_path)));
        py::list out;
        for (const auto& mf : reg.manifests()) {
          py::dict d;
          d["name"] = mf.name;
          d["stage"] = StageName(mf.stage);
          d["version"] = mf.version;
          d["abi"] = mf.abi_version;
          d["library"] = mf.library.string();
          d["description"] = mf.description;
          py::list opts;
          for (const auto& o : mf.options) {
            opts.append(py::dict(py::arg("name") = o.name, py::arg("type") = OptionTypeName(o.type),
                                 py::arg("default") = o.default_value, py::arg("help") = o.help));
          }
          d["options"] = opts;
          out.append(d);
        }
        return out;
      },
      py::arg("plugin_path") = std::vector<std::string>{}, "plugins found (manifests only, nothing loaded)");

  m.def(
      "candidate_quads",
      [](const py::array& image, const std::vector<std::array<double, 2>>& corners,
         const std::vector<std::pair<std::string, std::string>>& options) {
        const cv::Mat grey = GreyFromArray(image);
        std::vector<Corner> cs;
        for (const auto& c : corners) cs.push_back({c[0], c[1], 0});
        const CandidateQuadOptions o = CandidateQuadOptions::Binder().Parse(options);
        CandidateQuads q;
        {
          py::gil_scoped_release release;
          q = GenerateCandidateQuads(grey, cs, o);
        }
        py::array_t<uint8_t> pixels({static_cast<py::ssize_t>(q.corners.size()), py::ssize_t{4},
                                     static_cast<py::ssize_t>(q.size), static_cast<py::ssize_t>(q.size)});
        std::memcpy(pixels.mutable_data(), q.pixels.data(), q.pixels.size());
        py::dict counts(py::arg("combinations") = q.counts.combinations, py::arg("convex") = q.counts.convex,
                        py::arg("geometric") = q.counts.geometric, py::arg("accepted") = q.counts.accepted);
        return py::make_tuple(q.corners, pixels, counts);
      },
      py::arg("image"), py::arg("corners"),
      py::arg("options") = std::vector<std::pair<std::string, std::string>>{},
      "the run-time candidate quad generator: (corner index quads, (N, 4, S, S) rectified images, counts)");

  py::class_<PyPipeline>(m, "Pipeline")
      .def(py::init<const std::string&, const std::vector<std::string>&, const std::vector<std::string>&>(),
           py::arg("config"), py::arg("overrides") = std::vector<std::string>{},
           py::arg("plugin_path") = std::vector<std::string>{})
      .def("detect_corners", &PyPipeline::DetectCorners, py::arg("image"))
      .def("process_image", &PyPipeline::ProcessImage, py::arg("image"), py::arg("suit"))
      .def("classify_quads", &PyPipeline::ClassifyQuads, py::arg("pixels"),
           "run the quad classifier on (N, 4, S, S) rectified candidates: [(candidate, orientation, code, "
           "confidence)]")
      .def("triangulate", &PyPipeline::Triangulate, py::arg("rig_dir"), py::arg("observations"),
           "the per-frame stage: [(corner_id, camera_index, x, y)] -> labeled 3D points")
      .def("inpaint", &PyPipeline::Inpaint, py::arg("frame_numbers"), py::arg("num_vertices"),
           py::arg("points"),
           "the sequence stage: [(ids (P,), xyz (P, 3) mm)] per frame -> (xyz (K, N, 3) with NaN where "
           "missing, "
           "state (K, N) int8: 0 missing, 1 observed, 2 filled)")
      .def_property_readonly("config_hash", &PyPipeline::config_hash);

  m.def(
      "write_c3d",
      [](const std::string& path, py::array_t<double, py::array::c_style | py::array::forcecast> xyz,
         py::array_t<int8_t, py::array::c_style | py::array::forcecast> state, double fps) {
        if (xyz.ndim() != 3 || xyz.shape(2) != 3) throw Error("write_c3d: xyz: expected a (K, N, 3) array");
        if (state.ndim() != 2 || state.shape(0) != xyz.shape(0) || state.shape(1) != xyz.shape(1))
          throw Error("write_c3d: state: expected a (K, N) array matching xyz");
        InpaintResult r;
        r.num_frames = static_cast<int>(xyz.shape(0));
        r.num_vertices = static_cast<int>(xyz.shape(1));
        r.xyz.assign(xyz.data(), xyz.data() + xyz.size());
        r.state.resize(state.size());
        for (py::ssize_t i = 0; i < state.size(); ++i) {
          const int8_t s = state.data()[i];
          if (s < 0 || s > 2)
            throw Error("write_c3d: state: values must be 0 (missing), 1 (observed), 2 (filled)");
          r.state[i] = static_cast<VertexState>(s);
        }
        py::gil_scoped_release release;
        WriteC3d(path, r, fps);
      },
      py::arg("path"), py::arg("xyz"), py::arg("state"), py::arg("fps"),
      "write (K, N, 3) vertex trajectories (mm) and their (K, N) states as C3D (residual 0 observed, 1 "
      "filled, "
      "-1 missing)");

  m.def(
      "run_capture",
      [](const std::string& config, const std::string& rig, const std::string& suit,
         const std::string& images, const std::string& out, const std::vector<std::string>& overrides,
         const std::vector<std::string>& plugin_path, bool resume, bool overwrite, bool quiet) {
        PipelineConfig cfg = PipelineConfig::Load(config, overrides);
        std::vector<std::filesystem::path> dirs = Paths(plugin_path);
        for (const auto& p : cfg.plugin_path) dirs.push_back(p);
        PluginRegistry registry(PluginSearchPath(dirs));
        const Pipeline pipeline(cfg, registry);
        const Capture capture = Capture::Open(rig, suit, images);
        RunOptions ro;
        ro.out_dir = out;
        ro.resume = resume;
        ro.overwrite = overwrite;
        ro.quiet = quiet;
        RunSummary s;
        {
          py::gil_scoped_release release;
          s = RunCapture(pipeline, capture, ro);
        }
        return py::dict(py::arg("images") = s.images, py::arg("frames") = s.frames,
                        py::arg("reused_images") = s.reused_images, py::arg("corners") = s.corners,
                        py::arg("labels") = s.labels, py::arg("points") = s.points,
                        py::arg("seconds") = s.seconds);
      },
      py::arg("config"), py::arg("rig"), py::arg("suit"), py::arg("images"), py::arg("out"),
      py::arg("overrides") = std::vector<std::string>{}, py::arg("plugin_path") = std::vector<std::string>{},
      py::arg("resume") = false, py::arg("overwrite") = false, py::arg("quiet") = true);

  BindBody(m);
  BindBodyFit(m);
}
