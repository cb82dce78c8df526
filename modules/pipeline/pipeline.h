// The per-image and per-frame work of suitcap, and a whole-capture run.
//
// Data flows one way (docs/architecture.md):
//   image -> corners (CornerDetector) -> candidate quads (quads module)
//         -> accepted quads (QuadClassifier) -> labels (labeling module)
//   labels of all cameras of a frame -> labeled 3D points (Triangulator)
//   3D points of all frames -> complete vertices (Inpainter) -> C3D
//
// Each image and each frame is an idempotent task whose result is one JSON
// file (docs/file-formats.md), written atomically; a frame task only needs
// the image results of its frame. With `temporal.enabled`, a temporal task per
// frame then needs the frame results of the frames within `temporal.window`
// (never their temporal results). RunCapture schedules them on local threads.
#pragma once

#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "labeling/labeling.h"
#include "labeling/multiview.h"
#include "labeling/temporal.h"
#include "pipeline/capture.h"
#include "pipeline/config.h"
#include "plugin/plugin_registry.h"

namespace suitcap {

struct ImageTimings {
  double read_ms = 0, corners_ms = 0, quads_ms = 0, classify_ms = 0, label_ms = 0;
};

struct ImageResult {
  std::string camera;
  int camera_index = -1;
  int frame = -1;
  int width = 0, height = 0;
  std::vector<Corner> corners;
  // With `multiview.max_axis_deg`: CornerAxis at each detection (radians, NaN: none), for the frame stage.
  std::vector<float> corner_axes;
  int num_candidates = 0;
  CandidateQuadCounts candidate_counts;
  LabelingResult labeling;
  ImageTimings timings;
};

struct FrameResult {
  int frame = -1;
  std::vector<Point3> points;
  int num_observations = 0;
  double triangulate_ms = 0;
  // With `multiview.enabled`: each image's labels after the multi-view check (Rig index, labels), the
  // points triangulated again from them, and what the check did.
  bool multiview = false;
  std::vector<std::pair<int, std::vector<std::pair<int, int>>>> view_labels;
  MultiviewCounts multiview_counts;
  double multiview_ms = 0;
  // A temporal result (`temporal.enabled`): the frame's labels and points after the labels carried from the
  // frames `temporal_sources`.
  bool temporal = false;
  std::vector<int> temporal_sources;
  TemporalCounts temporal_counts;
  double temporal_ms = 0;
};

// The stage instances one worker thread uses.
struct Worker {
  std::unique_ptr<CornerDetector> corner_detector;
  std::unique_ptr<QuadClassifier> quad_classifier;
  std::unique_ptr<Triangulator> triangulator;
};

class Pipeline {
 public:
  // Validates every block of `config` against `registry` (throws Error naming
  // the config file, block and key).
  Pipeline(PipelineConfig config, const PluginRegistry& registry);

  Worker CreateWorker() const;
  std::unique_ptr<Triangulator> CreateTriangulator() const;
  std::unique_ptr<Inpainter> CreateInpainter() const;
  const PipelineConfig& config() const { return config_; }

  // 2D stage of one grey image.
  ImageResult ProcessImage(Worker& worker, const cv::Mat& grey, const Suit& suit) const;
  // 3D stage of one frame from the image results of its cameras; with `multiview.enabled` (and a suit)
  // also the multi-view label check and a second triangulation.
  FrameResult ProcessFrame(Worker& worker, const Rig& rig, int frame,
                           const std::vector<const ImageResult*>& images, const Suit* suit = nullptr) const;
  // Temporal stage of one frame (`temporal.enabled`): `frame`'s result of ProcessFrame, its images, and the
  // results of ProcessFrame of the frames around it (`sources`, nearest first). Labels carried from them,
  // the multi-view check again with the new points, a last triangulation.
  FrameResult PropagateFrame(Triangulator& triangulator, const Rig& rig, const FrameResult& frame,
                             const std::vector<const ImageResult*>& images,
                             const std::vector<const FrameResult*>& sources, const Suit& suit) const;

 private:
  PipelineConfig config_;
  const PluginRegistry& registry_;
};

struct RunOptions {
  std::filesystem::path out_dir;
  // Continue an interrupted run: reuse image/frame results written with the
  // same config hash (and, for images, the same input file size and time).
  bool resume = false;
  // Replace the results of a previous run in out_dir.
  bool overwrite = false;
  bool quiet = false;
};

struct RunSummary {
  int images = 0, frames = 0, reused_images = 0;
  int64_t corners = 0, candidates = 0, accepted_quads = 0, labels = 0, points = 0;
  int64_t multiview_labels = 0, multiview_added = 0;  // with multiview.enabled
  int64_t temporal_labels = 0, temporal_points_added = 0, temporal_labels_added = 0;  // temporal.enabled
  double seconds = 0;
};

// Runs the whole capture; writes everything under options.out_dir and returns
// the summary (also written as summary.json, last, so its presence marks a
// complete run). Throws Error on bad input; nothing half-written is left.
RunSummary RunCapture(const Pipeline& pipeline, const Capture& capture, const RunOptions& options);

// File I/O of the task results (docs/file-formats.md).
std::string ImageResultToJson(const ImageResult& r, const std::string& image_path,
                              const std::string& config_hash, const std::string& input_stamp);
ImageResult ImageResultFromJson(const std::string& text, const std::string& source);
std::string FrameResultToJson(const FrameResult& r, const Rig& rig, const std::string& config_hash);

// Writes all corner trajectories (one C3D point per suit corner, labels
// "C0000".., mm, residual = mean reprojection error or -1 if missing).
void WriteC3d(const std::filesystem::path& path, const InpaintResult& result, double fps);

// Draws corners, accepted quads and codes over the image.
cv::Mat DrawOverlay(const cv::Mat& grey, const ImageResult& r);

}  // namespace suitcap
