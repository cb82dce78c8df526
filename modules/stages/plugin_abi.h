/* The versioned C ABI between suitcap and its stage plugins.
 *
 * A plugin is a shared library exporting one C function,
 *
 *   const suitcap_plugin_v1* suitcap_plugin_init_v1(uint32_t host_abi_version);
 *
 * returning a static table that starts with a header (struct size, ABI
 * version, stage) followed by its name, version, options and functions
 * (OpenCV videoio plugins' `*_plugin_init_v1` style). Only C types cross the
 * boundary: no C++ exceptions, no STL objects, no memory freed on the other
 * side. Results travel through host callbacks ("sinks") that copy what the
 * plugin hands them; errors are written into a host-owned buffer.
 *
 * A plugin returns NULL from the init function if it cannot serve
 * host_abi_version. The host refuses a table whose abi_version differs from
 * SUITCAP_PLUGIN_ABI_VERSION or whose struct_size is too small.
 *
 * Plugin authors do not write against this header directly: they implement a
 * C++ stage interface (stages.h) and export it with plugin_sdk.h.
 */
#ifndef SUITCAP_STAGES_PLUGIN_ABI_H_
#define SUITCAP_STAGES_PLUGIN_ABI_H_

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define SUITCAP_PLUGIN_ABI_VERSION 1u
#define SUITCAP_PLUGIN_INIT_SYMBOL_V1 "suitcap_plugin_init_v1"

enum {
  SUITCAP_STAGE_CORNER_DETECTOR = 1,
  SUITCAP_STAGE_QUAD_CLASSIFIER = 2,
  SUITCAP_STAGE_TRIANGULATOR = 3,
  SUITCAP_STAGE_INPAINTER = 4
};

enum {
  SUITCAP_OPTION_BOOL = 1,
  SUITCAP_OPTION_INT = 2,
  SUITCAP_OPTION_DOUBLE = 3,
  SUITCAP_OPTION_STRING = 4
};

/* Return codes of every plugin function. */
enum { SUITCAP_OK = 0, SUITCAP_FAILED = 1 };

/* Host-owned buffer the plugin writes a NUL-terminated message into. */
typedef struct suitcap_error_v1 {
  char message[2048];
} suitcap_error_v1;

typedef struct suitcap_option_v1 {
  const char* name;
  int32_t type; /* SUITCAP_OPTION_* */
  const char* default_value;
  const char* help;
} suitcap_option_v1;

typedef struct suitcap_kv_v1 {
  const char* key;
  const char* value;
} suitcap_kv_v1;

/* ---- corner_detector ---------------------------------------------------- */
typedef struct suitcap_image_v1 {
  int32_t width, height;
  int64_t stride;      /* bytes between rows */
  const uint8_t* data; /* 8-bit grey */
} suitcap_image_v1;

typedef struct suitcap_corner_v1 {
  double x, y, score;
} suitcap_corner_v1;

typedef void (*suitcap_corner_sink_v1)(void* ctx, const suitcap_corner_v1* corners, int32_t n);

typedef struct suitcap_corner_detector_api_v1 {
  int32_t (*detect)(void* self, const suitcap_image_v1* image, void* sink_ctx, suitcap_corner_sink_v1 sink,
                    suitcap_error_v1* error);
} suitcap_corner_detector_api_v1;

/* ---- quad_classifier ---------------------------------------------------- */
typedef struct suitcap_quad_batch_v1 {
  int32_t count, size;
  const uint8_t* pixels; /* count * 4 * size * size, see QuadBatchView */
} suitcap_quad_batch_v1;

typedef struct suitcap_quad_result_v1 {
  int32_t candidate, orientation;
  char code[8]; /* NUL-terminated */
  double confidence;
} suitcap_quad_result_v1;

typedef void (*suitcap_quad_sink_v1)(void* ctx, const suitcap_quad_result_v1* results, int32_t n);

typedef struct suitcap_quad_classifier_api_v1 {
  int32_t (*classify)(void* self, const suitcap_quad_batch_v1* batch, void* sink_ctx,
                      suitcap_quad_sink_v1 sink, suitcap_error_v1* error);
} suitcap_quad_classifier_api_v1;

/* ---- triangulator ------------------------------------------------------- */
typedef struct suitcap_camera_v1 {
  const char* name;
  const char* lensmodel; /* mrcal lens model name */
  int32_t num_intrinsics;
  const double* intrinsics;
  double rt_cam_from_world[6]; /* mrcal rt_cam_ref, mm */
  int32_t width, height;
} suitcap_camera_v1;

typedef struct suitcap_observation_v1 {
  int32_t corner_id, camera;
  double x, y;
} suitcap_observation_v1;

typedef struct suitcap_point3_v1 {
  int32_t corner_id;
  double xyz_mm[3];
  double mean_reproj_px;
  int32_t num_cameras;
  const int32_t* cameras;
  const double* residuals_px;
  int32_t num_rejected;
  const int32_t* rejected_cameras;
} suitcap_point3_v1;

typedef void (*suitcap_point3_sink_v1)(void* ctx, const suitcap_point3_v1* points, int32_t n);

typedef struct suitcap_triangulator_api_v1 {
  int32_t (*triangulate)(void* self, const suitcap_camera_v1* cameras, int32_t num_cameras,
                         const suitcap_observation_v1* observations, int32_t num_observations, void* sink_ctx,
                         suitcap_point3_sink_v1 sink, suitcap_error_v1* error);
} suitcap_triangulator_api_v1;

/* ---- inpainter ---------------------------------------------------------- */
typedef struct suitcap_labeled_point_v1 {
  int32_t frame_index; /* 0..num_frames-1 */
  int32_t corner_id;
  double xyz_mm[3];
  double mean_reproj_px;
} suitcap_labeled_point_v1;

typedef struct suitcap_inpaint_input_v1 {
  int32_t num_frames;
  const int32_t* frame_numbers;
  int32_t num_vertices;
  int32_t num_points;
  const suitcap_labeled_point_v1* points;
  int32_t num_quads;
  const int32_t* quads; /* 4 * num_quads corner ids */
} suitcap_inpaint_input_v1;

typedef struct suitcap_inpainter_api_v1 {
  /* xyz_mm: 3 * num_frames * num_vertices, state: num_frames * num_vertices
   * (0 missing, 1 observed, 2 filled); both host-allocated. */
  int32_t (*inpaint)(void* self, const suitcap_inpaint_input_v1* input, double* xyz_mm, uint8_t* state,
                     suitcap_error_v1* error);
} suitcap_inpainter_api_v1;

/* ---- the plugin table --------------------------------------------------- */
typedef struct suitcap_plugin_v1 {
  uint32_t struct_size; /* sizeof(suitcap_plugin_v1) in the plugin's build */
  uint32_t abi_version; /* SUITCAP_PLUGIN_ABI_VERSION of the plugin's build */
  int32_t stage;        /* SUITCAP_STAGE_* */
  const char* name;     /* e.g. "harris" */
  const char* version;  /* plugin version, e.g. "1.0.0" */
  const char* description;
  int32_t num_options;
  const suitcap_option_v1* options;
  /* Validates options (unknown key, bad value, Options::Check) and creates an
   * instance. On failure returns SUITCAP_FAILED and fills `error`. */
  int32_t (*create)(const suitcap_kv_v1* options, int32_t num_options, void** self, suitcap_error_v1* error);
  void (*destroy)(void* self);
  /* Points to the suitcap_<stage>_api_v1 matching `stage`. */
  const void* stage_api;
} suitcap_plugin_v1;

typedef const suitcap_plugin_v1* (*suitcap_plugin_init_v1_fn)(uint32_t host_abi_version);

#ifdef __cplusplus
}
#endif

#endif /* SUITCAP_STAGES_PLUGIN_ABI_H_ */
