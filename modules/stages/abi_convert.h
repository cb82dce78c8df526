// Conversions between the C ABI structs (plugin_abi.h) and suitcap's C++
// types, shared by the host-side loader and the plugin SDK so both sides
// agree byte for byte.
#pragma once

#include <string>
#include <vector>

#include "camera/camera.h"
#include "stages/plugin_abi.h"
#include "stages/types.h"
#include "util/options.h"

namespace suitcap {

// Borrowed views: the C structs point into `rig`, which must outlive them.
std::vector<suitcap_camera_v1> RigToC(const Rig& rig);
Rig RigFromC(const suitcap_camera_v1* cameras, int32_t n);

suitcap_quad_result_v1 QuadResultToC(const QuadResult& r);
QuadResult QuadResultFromC(const suitcap_quad_result_v1& r);

// Pushes points to a sink in one call (pointers valid during the call).
void PushPoints(const std::vector<Point3>& points, void* ctx, suitcap_point3_sink_v1 sink);
Point3 Point3FromC(const suitcap_point3_v1& p);

// The inpainter's input, flattened: keep the returned storage alive while
// the C struct is used.
struct InpaintInputC {
  std::vector<suitcap_labeled_point_v1> points;
  std::vector<int32_t> quads;
  suitcap_inpaint_input_v1 c{};
};
void InpaintInputToC(const InpaintInput& input, InpaintInputC* out);
InpaintInput InpaintInputFromC(const suitcap_inpaint_input_v1& in);
void InpaintResultToC(const InpaintResult& result, const InpaintInput& input, double* xyz, uint8_t* state);

suitcap_option_v1 OptionToC(const OptionDesc& d);  // borrows d's strings
OptionDesc OptionFromC(const suitcap_option_v1& o);

}  // namespace suitcap
