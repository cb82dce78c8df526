#include "stages/abi_convert.h"

#include <cmath>
#include <cstring>

#include "util/error.h"

namespace suitcap {

std::vector<suitcap_camera_v1> RigToC(const Rig& rig) {
  std::vector<suitcap_camera_v1> out(rig.size());
  for (size_t i = 0; i < rig.size(); ++i) {
    const Camera& c = rig[i];
    suitcap_camera_v1& o = out[i];
    o.name = c.name().c_str();
    o.lensmodel = c.lensmodel().c_str();
    o.num_intrinsics = static_cast<int32_t>(c.intrinsics().size());
    o.intrinsics = c.intrinsics().data();
    for (int k = 0; k < 6; ++k) o.rt_cam_from_world[k] = c.rt_cam_from_world()[k];
    o.width = c.width();
    o.height = c.height();
  }
  return out;
}

Rig RigFromC(const suitcap_camera_v1* cameras, int32_t n) {
  std::vector<Camera> out;
  out.reserve(n);
  for (int32_t i = 0; i < n; ++i) {
    const suitcap_camera_v1& c = cameras[i];
    std::array<double, 6> rt;
    for (int k = 0; k < 6; ++k) rt[k] = c.rt_cam_from_world[k];
    out.push_back(Camera::FromParameters(c.name ? c.name : "", c.lensmodel ? c.lensmodel : "",
                                         std::vector<double>(c.intrinsics, c.intrinsics + c.num_intrinsics),
                                         rt, c.width, c.height));
  }
  return Rig(std::move(out));
}

suitcap_quad_result_v1 QuadResultToC(const QuadResult& r) {
  suitcap_quad_result_v1 o{};
  o.candidate = r.candidate;
  o.orientation = r.orientation;
  std::snprintf(o.code, sizeof(o.code), "%s", r.code.c_str());
  o.confidence = r.confidence;
  return o;
}

QuadResult QuadResultFromC(const suitcap_quad_result_v1& r) {
  QuadResult o;
  o.candidate = r.candidate;
  o.orientation = r.orientation;
  o.code = std::string(r.code, strnlen(r.code, sizeof(r.code)));
  o.confidence = r.confidence;
  return o;
}

void PushPoints(const std::vector<Point3>& points, void* ctx, suitcap_point3_sink_v1 sink) {
  std::vector<std::vector<int32_t>> cams(points.size()), rej(points.size());
  std::vector<suitcap_point3_v1> out(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    const Point3& p = points[i];
    cams[i].assign(p.cameras.begin(), p.cameras.end());
    rej[i].assign(p.rejected_cameras.begin(), p.rejected_cameras.end());
    SUITCAP_CHECK(p.residuals_px.size() == p.cameras.size())
        << "point " << p.corner_id << ": residuals_px and cameras differ in length";
    out[i].corner_id = p.corner_id;
    for (int k = 0; k < 3; ++k) out[i].xyz_mm[k] = p.xyz_mm[k];
    out[i].mean_reproj_px = p.mean_reproj_px;
    out[i].num_cameras = static_cast<int32_t>(cams[i].size());
    out[i].cameras = cams[i].data();
    out[i].residuals_px = p.residuals_px.data();
    out[i].num_rejected = static_cast<int32_t>(rej[i].size());
    out[i].rejected_cameras = rej[i].data();
  }
  sink(ctx, out.data(), static_cast<int32_t>(out.size()));
}

Point3 Point3FromC(const suitcap_point3_v1& p) {
  Point3 o;
  o.corner_id = p.corner_id;
  o.xyz_mm = Eigen::Vector3d(p.xyz_mm[0], p.xyz_mm[1], p.xyz_mm[2]);
  o.mean_reproj_px = p.mean_reproj_px;
  o.cameras.assign(p.cameras, p.cameras + p.num_cameras);
  o.residuals_px.assign(p.residuals_px, p.residuals_px + p.num_cameras);
  o.rejected_cameras.assign(p.rejected_cameras, p.rejected_cameras + p.num_rejected);
  return o;
}

void InpaintInputToC(const InpaintInput& input, InpaintInputC* out) {
  out->points.clear();
  for (size_t f = 0; f < input.points.size(); ++f) {
    for (const Point3& p : input.points[f]) {
      suitcap_labeled_point_v1 lp{};
      lp.frame_index = static_cast<int32_t>(f);
      lp.corner_id = p.corner_id;
      for (int k = 0; k < 3; ++k) lp.xyz_mm[k] = p.xyz_mm[k];
      lp.mean_reproj_px = p.mean_reproj_px;
      out->points.push_back(lp);
    }
  }
  out->quads.clear();
  for (const auto& q : input.quads) out->quads.insert(out->quads.end(), q.begin(), q.end());
  out->c.num_frames = static_cast<int32_t>(input.frame_numbers.size());
  out->c.frame_numbers = input.frame_numbers.data();
  out->c.num_vertices = input.num_vertices;
  out->c.num_points = static_cast<int32_t>(out->points.size());
  out->c.points = out->points.data();
  out->c.num_quads = static_cast<int32_t>(input.quads.size());
  out->c.quads = out->quads.data();
}

InpaintInput InpaintInputFromC(const suitcap_inpaint_input_v1& in) {
  InpaintInput out;
  out.num_vertices = in.num_vertices;
  out.frame_numbers.assign(in.frame_numbers, in.frame_numbers + in.num_frames);
  out.points.resize(in.num_frames);
  for (int32_t i = 0; i < in.num_points; ++i) {
    const suitcap_labeled_point_v1& lp = in.points[i];
    SUITCAP_CHECK(lp.frame_index >= 0 && lp.frame_index < in.num_frames)
        << "inpaint input: point " << i << " has frame_index " << lp.frame_index;
    SUITCAP_CHECK(lp.corner_id >= 0 && lp.corner_id < in.num_vertices)
        << "inpaint input: point " << i << " has corner_id " << lp.corner_id;
    Point3 p;
    p.corner_id = lp.corner_id;
    p.xyz_mm = Eigen::Vector3d(lp.xyz_mm[0], lp.xyz_mm[1], lp.xyz_mm[2]);
    p.mean_reproj_px = lp.mean_reproj_px;
    out.points[lp.frame_index].push_back(p);
  }
  for (int32_t q = 0; q < in.num_quads; ++q) {
    out.quads.push_back({in.quads[4 * q], in.quads[4 * q + 1], in.quads[4 * q + 2], in.quads[4 * q + 3]});
  }
  return out;
}

void InpaintResultToC(const InpaintResult& result, const InpaintInput& input, double* xyz, uint8_t* state) {
  const size_t k = input.frame_numbers.size();
  const size_t n = static_cast<size_t>(input.num_vertices);
  SUITCAP_CHECK(static_cast<size_t>(result.num_frames) == k &&
                static_cast<size_t>(result.num_vertices) == n && result.xyz.size() == 3 * k * n &&
                result.state.size() == k * n)
      << "inpainter returned " << result.num_frames << "x" << result.num_vertices << " vertices, expected "
      << k << "x" << n;
  std::memcpy(xyz, result.xyz.data(), result.xyz.size() * sizeof(double));
  for (size_t i = 0; i < k * n; ++i) state[i] = static_cast<uint8_t>(result.state[i]);
}

suitcap_option_v1 OptionToC(const OptionDesc& d) {
  suitcap_option_v1 o{};
  o.name = d.name.c_str();
  o.type = d.type == OptionType::kBool     ? SUITCAP_OPTION_BOOL
           : d.type == OptionType::kInt    ? SUITCAP_OPTION_INT
           : d.type == OptionType::kDouble ? SUITCAP_OPTION_DOUBLE
                                           : SUITCAP_OPTION_STRING;
  o.default_value = d.default_value.c_str();
  o.help = d.help.c_str();
  return o;
}

OptionDesc OptionFromC(const suitcap_option_v1& o) {
  OptionDesc d;
  d.name = o.name ? o.name : "";
  d.type = o.type == SUITCAP_OPTION_BOOL     ? OptionType::kBool
           : o.type == SUITCAP_OPTION_INT    ? OptionType::kInt
           : o.type == SUITCAP_OPTION_DOUBLE ? OptionType::kDouble
                                             : OptionType::kString;
  d.default_value = o.default_value ? o.default_value : "";
  d.help = o.help ? o.help : "";
  return d;
}

}  // namespace suitcap
