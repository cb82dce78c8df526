// Writing a suitcap stage plugin.
//
// Implement one of the C++ interfaces in stages.h with
//
//   class MyDetector : public suitcap::CornerDetector {
//    public:
//     struct Options {
//       int block_size = 3;  // neighbourhood (px)
//       bool Check(std::string* error) const;  // "block_size: must be odd"
//     };
//     static suitcap::OptionBinder<Options> Binder();  // names, help
//     explicit MyDetector(const Options& options);
//     std::vector<suitcap::Corner> Detect(const cv::Mat& image) override;
//   };
//   SUITCAP_CORNER_DETECTOR_PLUGIN(MyDetector, "mine", "1.0.0", "what it does")
//
// and build it with suitcap_add_plugin() (CMake). The macro exports the
// versioned C entry point of plugin_abi.h and adapts the C++ class to it:
// options are parsed and checked on creation, every exception becomes an
// error message, and results are handed to the host's sinks.
#pragma once

#include <cstdio>
#include <exception>
#include <string>
#include <vector>

#include "stages/abi_convert.h"
#include "stages/plugin_abi.h"
#include "stages/stages.h"
#include "util/options.h"

#define SUITCAP_PLUGIN_EXPORT extern "C" __attribute__((visibility("default")))

namespace suitcap::sdk {

inline void WriteError(suitcap_error_v1* error, const char* message) {
  if (error != nullptr) std::snprintf(error->message, sizeof(error->message), "%s", message);
}

// Runs fn, turning any exception into SUITCAP_FAILED + message.
template <class Fn>
int32_t Guard(suitcap_error_v1* error, Fn&& fn) {
  try {
    fn();
    return SUITCAP_OK;
  } catch (const std::exception& e) {
    WriteError(error, e.what());
  } catch (...) {
    WriteError(error, "unknown exception in plugin");
  }
  return SUITCAP_FAILED;
}

template <class Impl>
struct Lifecycle {
  static int32_t Create(const suitcap_kv_v1* kv, int32_t n, void** self, suitcap_error_v1* error) {
    return Guard(error, [&] {
      OptionValues values;
      for (int32_t i = 0; i < n; ++i) values.emplace_back(kv[i].key, kv[i].value);
      const typename Impl::Options options = Impl::Binder().Parse(values);
      *self = new Impl(options);
    });
  }
  static void Destroy(void* self) { delete static_cast<Impl*>(self); }
};

template <class Impl>
struct CornerDetectorAdapter {
  static int32_t Detect(void* self, const suitcap_image_v1* image, void* ctx, suitcap_corner_sink_v1 sink,
                        suitcap_error_v1* error) {
    return Guard(error, [&] {
      const cv::Mat view(image->height, image->width, CV_8UC1, const_cast<uint8_t*>(image->data),
                         static_cast<size_t>(image->stride));
      const std::vector<Corner> corners = static_cast<Impl*>(self)->Detect(view);
      std::vector<suitcap_corner_v1> out(corners.size());
      for (size_t i = 0; i < corners.size(); ++i) {
        out[i] = {corners[i].x, corners[i].y, corners[i].score};
      }
      sink(ctx, out.data(), static_cast<int32_t>(out.size()));
    });
  }
  static constexpr int32_t kStage = SUITCAP_STAGE_CORNER_DETECTOR;
  static inline const suitcap_corner_detector_api_v1 kApi = {&Detect};
};

template <class Impl>
struct QuadClassifierAdapter {
  static int32_t Classify(void* self, const suitcap_quad_batch_v1* batch, void* ctx,
                          suitcap_quad_sink_v1 sink, suitcap_error_v1* error) {
    return Guard(error, [&] {
      QuadBatchView view;
      view.count = batch->count;
      view.size = batch->size;
      view.pixels = batch->pixels;
      const std::vector<QuadResult> results = static_cast<Impl*>(self)->Classify(view);
      std::vector<suitcap_quad_result_v1> out(results.size());
      for (size_t i = 0; i < results.size(); ++i) out[i] = QuadResultToC(results[i]);
      sink(ctx, out.data(), static_cast<int32_t>(out.size()));
    });
  }
  static constexpr int32_t kStage = SUITCAP_STAGE_QUAD_CLASSIFIER;
  static inline const suitcap_quad_classifier_api_v1 kApi = {&Classify};
};

template <class Impl>
struct TriangulatorAdapter {
  static int32_t Triangulate(void* self, const suitcap_camera_v1* cameras, int32_t num_cameras,
                             const suitcap_observation_v1* obs, int32_t num_obs, void* ctx,
                             suitcap_point3_sink_v1 sink, suitcap_error_v1* error) {
    return Guard(error, [&] {
      const Rig rig = RigFromC(cameras, num_cameras);
      std::vector<Observation> observations(num_obs);
      for (int32_t i = 0; i < num_obs; ++i) {
        observations[i].corner_id = obs[i].corner_id;
        observations[i].camera = obs[i].camera;
        observations[i].pixel = Eigen::Vector2d(obs[i].x, obs[i].y);
      }
      const std::vector<Point3> points = static_cast<Impl*>(self)->Triangulate(rig, observations);
      PushPoints(points, ctx, sink);
    });
  }
  static constexpr int32_t kStage = SUITCAP_STAGE_TRIANGULATOR;
  static inline const suitcap_triangulator_api_v1 kApi = {&Triangulate};
};

template <class Impl>
struct InpainterAdapter {
  static int32_t Inpaint(void* self, const suitcap_inpaint_input_v1* in, double* xyz, uint8_t* state,
                         suitcap_error_v1* error) {
    return Guard(error, [&] {
      const InpaintInput input = InpaintInputFromC(*in);
      const InpaintResult result = static_cast<Impl*>(self)->Inpaint(input);
      InpaintResultToC(result, input, xyz, state);
    });
  }
  static constexpr int32_t kStage = SUITCAP_STAGE_INPAINTER;
  static inline const suitcap_inpainter_api_v1 kApi = {&Inpaint};
};

// Builds the plugin's static table once.
template <class Impl, class Adapter>
const suitcap_plugin_v1* Table(const char* name, const char* version, const char* description) {
  static const std::vector<OptionDesc> descs = Impl::Binder().Describe();
  static const std::vector<suitcap_option_v1> options = [] {
    std::vector<suitcap_option_v1> out;
    for (const OptionDesc& d : descs) out.push_back(OptionToC(d));
    return out;
  }();
  static const suitcap_plugin_v1 table = {
      sizeof(suitcap_plugin_v1),
      SUITCAP_PLUGIN_ABI_VERSION,
      Adapter::kStage,
      name,
      version,
      description,
      static_cast<int32_t>(options.size()),
      options.data(),
      &Lifecycle<Impl>::Create,
      &Lifecycle<Impl>::Destroy,
      &Adapter::kApi,
  };
  return &table;
}

}  // namespace suitcap::sdk

#define SUITCAP_DEFINE_PLUGIN_(ADAPTER, IMPL, NAME, VERSION, DESCRIPTION)                            \
  SUITCAP_PLUGIN_EXPORT const suitcap_plugin_v1* suitcap_plugin_init_v1(uint32_t host_abi_version) { \
    if (host_abi_version != SUITCAP_PLUGIN_ABI_VERSION) return nullptr;                              \
    return ::suitcap::sdk::Table<IMPL, ::suitcap::sdk::ADAPTER<IMPL>>(NAME, VERSION, DESCRIPTION);   \
  }

#define SUITCAP_CORNER_DETECTOR_PLUGIN(IMPL, NAME, VERSION, DESCRIPTION) \
  SUITCAP_DEFINE_PLUGIN_(CornerDetectorAdapter, IMPL, NAME, VERSION, DESCRIPTION)
#define SUITCAP_QUAD_CLASSIFIER_PLUGIN(IMPL, NAME, VERSION, DESCRIPTION) \
  SUITCAP_DEFINE_PLUGIN_(QuadClassifierAdapter, IMPL, NAME, VERSION, DESCRIPTION)
#define SUITCAP_TRIANGULATOR_PLUGIN(IMPL, NAME, VERSION, DESCRIPTION) \
  SUITCAP_DEFINE_PLUGIN_(TriangulatorAdapter, IMPL, NAME, VERSION, DESCRIPTION)
#define SUITCAP_INPAINTER_PLUGIN(IMPL, NAME, VERSION, DESCRIPTION) \
  SUITCAP_DEFINE_PLUGIN_(InpainterAdapter, IMPL, NAME, VERSION, DESCRIPTION)
