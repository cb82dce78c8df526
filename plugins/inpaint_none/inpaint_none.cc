// The `none` inpainter: passes observed points through and marks every other
// vertex missing (NaN). The body-model inpainters (`lbs`, `laplacian`) come
// with the actor model.
#include <cmath>

#include "stages/plugin_sdk.h"

namespace suitcap {
namespace {

class NoInpainter : public Inpainter {
 public:
  struct Options {
    bool Check(std::string*) const { return true; }
  };
  static OptionBinder<Options> Binder() { return {}; }
  explicit NoInpainter(const Options&) {}

  InpaintResult Inpaint(const InpaintInput& in) override {
    InpaintResult r;
    r.num_frames = static_cast<int>(in.frame_numbers.size());
    r.num_vertices = in.num_vertices;
    const size_t n = static_cast<size_t>(r.num_frames) * r.num_vertices;
    r.xyz.assign(3 * n, std::nan(""));
    r.state.assign(n, VertexState::kMissing);
    for (int f = 0; f < r.num_frames; ++f) {
      for (const Point3& p : in.points[f]) {
        if (p.corner_id < 0 || p.corner_id >= in.num_vertices) {
          throw Error("point with corner id " + std::to_string(p.corner_id) + " outside the " +
                      std::to_string(in.num_vertices) + " vertices");
        }
        const size_t v = static_cast<size_t>(f) * r.num_vertices + p.corner_id;
        for (int k = 0; k < 3; ++k) r.xyz[3 * v + k] = p.xyz_mm[k];
        r.state[v] = VertexState::kObserved;
      }
    }
    return r;
  }
};

}  // namespace
}  // namespace suitcap

SUITCAP_INPAINTER_PLUGIN(suitcap::NoInpainter, "none", "1.0.0",
                         "observed points only; everything else marked missing")
