#include "pipeline/pipeline.h"

#include <ezc3d/ezc3d_all.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <exception>
#include <mutex>
#include <nlohmann/json.hpp>
#include <numeric>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <set>
#include <thread>

#include "image/image_io.h"
#include "labeling/crossread.h"
#include "util/atomic_file.h"
#include "util/error.h"
#include "util/progress.h"

namespace suitcap {
namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

double Ms(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

std::string FrameName(int frame) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%06d", frame);
  return buf;
}

std::string InputStamp(const std::filesystem::path& p) {
  std::error_code ec;
  const auto size = std::filesystem::file_size(p, ec);
  const auto t = std::filesystem::last_write_time(p, ec);
  return std::to_string(size) + ":" + std::to_string(t.time_since_epoch().count());
}

double Round(double v, double scale) { return std::round(v * scale) / scale; }

// The labels of `views` as observations to triangulate.
std::vector<Observation> ObservationsOf(const std::vector<ViewLabels>& views) {
  std::vector<Observation> obs;
  for (const ViewLabels& v : views) {
    for (const auto& [det, id] : v.labels) {
      Observation o;
      o.corner_id = id;
      o.camera = v.camera;
      o.pixel = Eigen::Vector2d(v.corners->at(det).x, v.corners->at(det).y);
      obs.push_back(o);
    }
  }
  return obs;
}

}  // namespace

Pipeline::Pipeline(PipelineConfig config, const PluginRegistry& registry)
    : config_(std::move(config)), registry_(registry) {
  config_.CheckPlugins(registry_);
}

Worker Pipeline::CreateWorker() const {
  Worker w;
  w.corner_detector =
      registry_.CreateCornerDetector(config_.corner_detector.plugin, config_.corner_detector.options);
  w.quad_classifier =
      registry_.CreateQuadClassifier(config_.quad_classifier.plugin, config_.quad_classifier.options);
  w.triangulator = CreateTriangulator();
  return w;
}

std::unique_ptr<Triangulator> Pipeline::CreateTriangulator() const {
  return registry_.CreateTriangulator(config_.triangulator.plugin, config_.triangulator.options);
}

std::unique_ptr<Inpainter> Pipeline::CreateInpainter() const {
  return registry_.CreateInpainter(config_.inpainter.plugin, config_.inpainter.options);
}

ImageResult Pipeline::ProcessImage(Worker& w, const cv::Mat& grey, const Suit& suit) const {
  ImageResult r;
  r.width = grey.cols;
  r.height = grey.rows;
  auto t0 = Clock::now();
  r.corners = w.corner_detector->Detect(grey);
  auto t1 = Clock::now();
  const CandidateQuads cands = GenerateCandidateQuads(grey, r.corners, config_.candidate_quads);
  r.num_candidates = static_cast<int>(cands.corners.size());
  r.candidate_counts = cands.counts;
  auto t2 = Clock::now();
  const std::vector<QuadResult> accepted =
      cands.corners.empty() ? std::vector<QuadResult>{} : w.quad_classifier->Classify(cands.view());
  auto t3 = Clock::now();
  r.labeling = LabelCorners(suit, cands.corners, accepted, config_.labeling, r.corners);
  DropAsymmetricLabels(grey, r.corners, config_.labeling, &r.labeling);
  DropMisalignedLabels(grey, r.corners, config_.labeling, &r.labeling);
  if (config_.multiview.enabled && config_.multiview.max_axis_deg > 0) {
    r.corner_axes.reserve(r.corners.size());
    for (const Corner& c : r.corners) r.corner_axes.push_back(static_cast<float>(CornerAxis(grey, c.x, c.y)));
  }
  auto t4 = Clock::now();
  r.timings.corners_ms = Ms(t0, t1);
  r.timings.quads_ms = Ms(t1, t2);
  r.timings.classify_ms = Ms(t2, t3);
  r.timings.label_ms = Ms(t3, t4);
  return r;
}

FrameResult Pipeline::ProcessFrame(Worker& w, const Rig& rig, int frame,
                                   const std::vector<const ImageResult*>& images, const Suit* suit) const {
  FrameResult fr;
  fr.frame = frame;
  std::vector<ViewLabels> views;
  for (const ImageResult* img : images) {
    ViewLabels v;
    v.camera = img->camera_index;
    v.corners = &img->corners;
    v.axes = img->corner_axes.empty() ? nullptr : &img->corner_axes;
    v.labels = img->labeling.labels;
    views.push_back(std::move(v));
  }
  std::vector<Observation> obs = ObservationsOf(views);
  fr.num_observations = static_cast<int>(obs.size());
  const auto t0 = Clock::now();
  fr.points = w.triangulator->Triangulate(rig, obs);
  fr.triangulate_ms = Ms(t0, Clock::now());
  if (config_.multiview.enabled && suit != nullptr) {
    const auto t1 = Clock::now();
    fr.multiview = true;
    const MultiviewOptions& mo = config_.multiview;
    const auto neighbours = GridNeighbours(*suit);
    MultiviewCounts& mc = fr.multiview_counts;
    std::vector<ViewQuads> quads;
    if (mo.read_across || mo.relabel)
      for (const ImageResult* img : images) quads.push_back({img->labeling.quads, img->labeling.unsure});
    if (mo.read_across) {
      CrossReadOptions ro;
      ro.max_px = mo.read_max_px;
      ro.unread = mo.read_unread;
      ro.min_support = mo.read_min_support;
      const CrossReadCounts c = ReadAcrossViews(rig, *suit, neighbours, fr.points, quads, ro, &views);
      mc.read_codes = c.codes;
      mc.read_labels = c.labels;
      mc.read_split = c.split;
      mc.read_refused = c.refused;
      mc.read_unread = c.unread;
      mc.read_unfit = c.unfit;
      if (c.labels > 0) fr.points = w.triangulator->Triangulate(rig, ObservationsOf(views));
    }
    auto check = [&]() { mc += CheckLabelsAcrossViews(rig, neighbours, fr.points, mo, &views); };
    check();
    for (int round = 0; round < mo.complete_rounds; ++round) {
      const CompletionProposals prop = ProposeCompletedCorners(rig, *suit, fr.points, views, mo);
      if (prop.observations.empty()) break;
      const std::vector<Point3> tri = w.triangulator->Triangulate(rig, prop.observations);
      if (AcceptCompletedCorners(prop, tri, mo, &fr.points, &views, &mc) == 0) break;
      check();  // the new points label the cameras that did not see them yet
    }
    if (mo.relabel) {
      const RelabelCounts rc =
          RelabelByTopology(*suit, quads, mo.relabel_min_support, config_.labeling.max_skew, &views);
      mc.relabel_reads = rc.reads;
      mc.relabel_squares = rc.squares;
      mc.relabel_labels = rc.labels;
      if (rc.labels > 0) {
        fr.points = w.triangulator->Triangulate(rig, ObservationsOf(views));
        check();
      }
    }
    if (mo.max_axis_deg > 0)
      mc.dropped_misaligned +=
          DropMisalignedViewLabels(rig, WhiteSquareSides(*suit), fr.points, mo.max_axis_deg, &views);
    obs = ObservationsOf(views);
    fr.num_observations = static_cast<int>(obs.size());
    fr.points = w.triangulator->Triangulate(rig, obs);
    mc.dropped_rejected += DropRejectedLabels(fr.points, &views);
    for (const ViewLabels& v : views) fr.view_labels.emplace_back(v.camera, v.labels);
    fr.multiview_ms = Ms(t1, Clock::now());
  }
  std::sort(fr.points.begin(), fr.points.end(),
            [](const Point3& a, const Point3& b) { return a.corner_id < b.corner_id; });
  return fr;
}

FrameResult Pipeline::PropagateFrame(Triangulator& triangulator, const Rig& rig, const FrameResult& frame,
                                     const std::vector<const ImageResult*>& images,
                                     const std::vector<const FrameResult*>& sources, const Suit& suit) const {
  const auto t0 = Clock::now();
  FrameResult fr = frame;
  fr.temporal = true;
  std::map<int, const ImageResult*> image_of;  // Rig index -> image result
  for (const ImageResult* img : images) image_of[img->camera_index] = img;
  std::vector<ViewLabels> views;
  for (const auto& [cam, labels] : frame.view_labels) {
    const auto it = image_of.find(cam);
    if (it == image_of.end()) continue;
    ViewLabels v;
    v.camera = cam;
    v.corners = &it->second->corners;
    v.axes = it->second->corner_axes.empty() ? nullptr : &it->second->corner_axes;
    v.labels = labels;
    views.push_back(std::move(v));
  }
  std::vector<const std::vector<Point3>*> source_points;
  for (const FrameResult* s : sources) {
    source_points.push_back(&s->points);
    fr.temporal_sources.push_back(s->frame);
  }
  const MultiviewOptions& mo = config_.multiview;
  const auto neighbours = GridNeighbours(suit);
  TemporalCounts& tc = fr.temporal_counts;
  const CompletionProposals prop =
      ProposeFromOtherFrames(rig, neighbours, source_points, fr.points, views, config_.temporal, mo, &tc);
  if (!prop.observations.empty()) {
    const std::vector<Point3> tri = triangulator.Triangulate(rig, prop.observations);
    tc.labels_added =
        AcceptProposedPoints(prop, tri, config_.temporal.max_px, &fr.points, &views, &tc.points_added);
  }
  // The new points label the cameras that did not see them yet.
  if (tc.points_added > 0)
    tc.check_added = CheckLabelsAcrossViews(rig, neighbours, fr.points, mo, &views).added;
  if (config_.temporal.same_camera_px > 0) {
    std::map<int, std::set<int>> seen_by_camera;  // Rig index -> the ids it labeled in the sources
    for (const FrameResult* s : sources)
      for (const auto& [cam, labels] : s->view_labels)
        for (const auto& [det, id] : labels) seen_by_camera[cam].insert(id);
    std::vector<std::set<int>> seen;
    for (const ViewLabels& v : views) seen.push_back(seen_by_camera[v.camera]);
    tc.seen_added = LabelSeenBefore(rig, fr.points, seen, config_.temporal, mo, &views);
  }
  if ((tc.points_added > 0 || tc.seen_added > 0) && mo.max_axis_deg > 0)
    tc.misaligned_dropped =
        DropMisalignedViewLabels(rig, WhiteSquareSides(suit), fr.points, mo.max_axis_deg, &views);
  if (tc.points_added > 0 || tc.seen_added > 0) {
    // The frame is triangulated again; the labels of cameras a point rejects are dropped.
    const std::vector<Observation> obs = ObservationsOf(views);
    fr.num_observations = static_cast<int>(obs.size());
    fr.points = triangulator.Triangulate(rig, obs);
    DropRejectedLabels(fr.points, &views);
  }
  fr.view_labels.clear();
  for (const ViewLabels& v : views) fr.view_labels.emplace_back(v.camera, v.labels);
  std::sort(fr.points.begin(), fr.points.end(),
            [](const Point3& a, const Point3& b) { return a.corner_id < b.corner_id; });
  fr.temporal_ms = Ms(t0, Clock::now());
  return fr;
}

std::string ImageResultToJson(const ImageResult& r, const std::string& image_path,
                              const std::string& config_hash, const std::string& input_stamp) {
  json j;
  j["format"] = "suitcap.image-result";
  j["version"] = 1;
  j["camera"] = r.camera;
  j["frame"] = r.frame;
  j["image"] = image_path;
  j["input_stamp"] = input_stamp;
  j["config_hash"] = config_hash;
  j["width"] = r.width;
  j["height"] = r.height;
  json corners = json::array();
  for (const Corner& c : r.corners) corners.push_back({c.x, c.y, c.score});
  j["corners"] = std::move(corners);
  if (!r.corner_axes.empty()) {
    json axes = json::array();
    for (float a : r.corner_axes) axes.push_back(std::isnan(a) ? json(nullptr) : json(Round(a, 1e4)));
    j["corner_axes"] = std::move(axes);
  }
  json quads = json::array();
  for (const AcceptedQuad& q : r.labeling.quads) {
    quads.push_back({{"code", q.code},
                     {"corners", q.corners},
                     {"confidence", q.confidence},
                     {"source", QuadSourceName(q.source)}});
  }
  j["quads"] = std::move(quads);
  json unsure = json::array();
  for (const AcceptedQuad& q : r.labeling.unsure)
    unsure.push_back({{"code", q.code}, {"corners", q.corners}, {"confidence", q.confidence}});
  j["unsure_quads"] = std::move(unsure);
  json labels = json::array();
  for (const auto& [det, id] : r.labeling.labels) labels.push_back({det, id});
  j["labels"] = std::move(labels);
  const LabelingCounts& lc = r.labeling.counts;
  j["counts"] = {{"corners", r.corners.size()},
                 {"candidate_combinations", r.candidate_counts.combinations},
                 {"candidate_convex", r.candidate_counts.convex},
                 {"candidate_geometric", r.candidate_counts.geometric},
                 {"candidates", r.num_candidates},
                 {"accepted_quads", r.labeling.quads.size()},
                 {"labels", r.labeling.labels.size()},
                 {"confirmed_labels", lc.confirmed},
                 {"unknown_code", lc.unknown_code},
                 {"duplicate_code", lc.duplicate_code},
                 {"conflicting_detection", lc.conflicting_detection},
                 {"conflicting_id", lc.conflicting_id},
                 {"confirmed_reads", lc.confirmed_reads},
                 {"unconfirmed_reads", lc.unconfirmed_reads},
                 {"inferred_squares", lc.inferred_squares},
                 {"misread_squares", lc.misread_squares},
                 {"skewed_dropped", lc.skewed_dropped},
                 {"completed", lc.completed},
                 {"asymmetric_dropped", lc.asymmetric_dropped},
                 {"misaligned_dropped", lc.misaligned_dropped}};
  j["timings_ms"] = {{"read", r.timings.read_ms},
                     {"corners", r.timings.corners_ms},
                     {"quads", r.timings.quads_ms},
                     {"classify", r.timings.classify_ms},
                     {"label", r.timings.label_ms}};
  return j.dump(1) + "\n";
}

ImageResult ImageResultFromJson(const std::string& text, const std::string& src) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {
    ThrowInputError(src, "", std::string("malformed image result: ") + e.what());
  }
  try {
    ImageResult r;
    r.camera = j.at("camera").get<std::string>();
    r.frame = j.at("frame").get<int>();
    r.width = j.at("width").get<int>();
    r.height = j.at("height").get<int>();
    for (const auto& c : j.at("corners")) r.corners.push_back({c.at(0), c.at(1), c.at(2)});
    if (j.contains("corner_axes")) {
      const json& axes = j.at("corner_axes");
      if (!axes.is_array() || axes.size() != r.corners.size()) {
        ThrowInputError(src, "corner_axes", "one angle (or null) per detection in 'corners'");
      }
      for (const json& a : axes) {
        if (!a.is_null() && !a.is_number())
          ThrowInputError(src, "corner_axes", "an angle in radians or null");
        r.corner_axes.push_back(a.is_null() ? std::numeric_limits<float>::quiet_NaN() : a.get<float>());
      }
    }
    for (const auto& q : j.at("quads")) {
      AcceptedQuad a;
      a.code = q.at("code").get<std::string>();
      a.corners = q.at("corners").get<std::array<int, 4>>();
      a.confidence = q.at("confidence").get<double>();
      const std::string source = q.value("source", std::string("read"));
      if (source == "read") {
        a.source = QuadSource::kRead;
      } else if (source == "confirmed") {
        a.source = QuadSource::kConfirmed;
      } else if (source == "inferred") {
        a.source = QuadSource::kInferred;
      } else {
        ThrowInputError(src, "quads[].source", "'" + source + "' is not read, confirmed or inferred");
      }
      r.labeling.quads.push_back(a);
    }
    if (j.contains("unsure_quads")) {
      for (const auto& q : j.at("unsure_quads")) {
        AcceptedQuad a;
        a.code = q.at("code").get<std::string>();
        a.corners = q.at("corners").get<std::array<int, 4>>();
        a.confidence = q.at("confidence").get<double>();
        for (int d : a.corners) {
          if (d < 0 || d >= static_cast<int>(r.corners.size())) {
            ThrowInputError(src, "unsure_quads[].corners",
                            "detection index " + std::to_string(d) + " out of range");
          }
        }
        r.labeling.unsure.push_back(a);
      }
    }
    for (const auto& l : j.at("labels")) {
      const int det = l.at(0), id = l.at(1);
      if (det < 0 || det >= static_cast<int>(r.corners.size())) {
        ThrowInputError(src, "labels", "detection index " + std::to_string(det) + " out of range");
      }
      r.labeling.labels.emplace_back(det, id);
    }
    const json& c = j.at("counts");
    r.num_candidates = c.at("candidates");
    r.labeling.counts.confirmed = c.value("confirmed_labels", 0);
    r.labeling.counts.confirmed_reads = c.value("confirmed_reads", 0);
    r.labeling.counts.unconfirmed_reads = c.value("unconfirmed_reads", 0);
    r.labeling.counts.inferred_squares = c.value("inferred_squares", 0);
    r.labeling.counts.misread_squares = c.value("misread_squares", 0);
    r.labeling.counts.skewed_dropped = c.value("skewed_dropped", 0);
    r.labeling.counts.completed = c.value("completed", 0);
    r.labeling.counts.asymmetric_dropped = c.value("asymmetric_dropped", 0);
    r.labeling.counts.misaligned_dropped = c.value("misaligned_dropped", 0);
    return r;
  } catch (const json::exception& e) {
    ThrowInputError(src, "", std::string("image result lacks a field: ") + e.what());
  }
}

std::string FrameResultToJson(const FrameResult& r, const Rig& rig, const std::string& config_hash) {
  json j;
  j["format"] = r.temporal ? "suitcap.temporal-result" : "suitcap.frame-result";
  j["version"] = 1;
  j["frame"] = r.frame;
  j["config_hash"] = config_hash;
  j["num_observations"] = r.num_observations;
  j["triangulate_ms"] = r.triangulate_ms;
  json pts = json::array();
  for (const Point3& p : r.points) {
    json cams = json::array(), rej = json::array(), res = json::object();
    for (size_t k = 0; k < p.cameras.size(); ++k) {
      cams.push_back(rig[p.cameras[k]].name());
      res[rig[p.cameras[k]].name()] = Round(p.residuals_px[k], 1e4);
    }
    for (int k : p.rejected_cameras) rej.push_back(rig[k].name());
    pts.push_back({{"id", p.corner_id},
                   {"xyz_mm", {Round(p.xyz_mm.x(), 1e4), Round(p.xyz_mm.y(), 1e4), Round(p.xyz_mm.z(), 1e4)}},
                   {"mean_reproj_px", Round(p.mean_reproj_px, 1e4)},
                   {"cameras", cams},
                   {"residuals_px", res},
                   {"rejected_cameras", rej}});
  }
  j["points"] = std::move(pts);
  if (r.multiview) {
    json labels = json::object();
    for (const auto& [cam, ls] : r.view_labels) {
      json l = json::array();
      for (const auto& [det, id] : ls) l.push_back({det, id});
      labels[rig[cam].name()] = std::move(l);
    }
    j["labels"] = std::move(labels);
    const MultiviewCounts& c = r.multiview_counts;
    j["multiview"] = {{"added", c.added},
                      {"dropped_rejected", c.dropped_rejected},
                      {"dropped_far", c.dropped_far},
                      {"dropped_occluded", c.dropped_occluded},
                      {"dropped_contradicted", c.dropped_contradicted},
                      {"dropped_unverified", c.dropped_unverified},
                      {"dropped_overruled", c.dropped_overruled},
                      {"dropped_misaligned", c.dropped_misaligned},
                      {"completed_points", c.completed_points},
                      {"completed_labels", c.completed_labels},
                      {"read_codes", c.read_codes},
                      {"read_labels", c.read_labels},
                      {"read_split", c.read_split},
                      {"read_refused", c.read_refused},
                      {"read_unread", c.read_unread},
                      {"read_unfit", c.read_unfit},
                      {"relabel_reads", c.relabel_reads},
                      {"relabel_squares", c.relabel_squares},
                      {"relabel_labels", c.relabel_labels},
                      {"ms", Round(r.multiview_ms, 1e3)}};
  }
  if (r.temporal) {
    const TemporalCounts& c = r.temporal_counts;
    j["temporal"] = {{"sources", r.temporal_sources},  {"predicted", c.predicted},
                     {"few_support", c.few_support},   {"bad_fit", c.bad_fit},
                     {"proposed", c.proposed},         {"points_added", c.points_added},
                     {"labels_added", c.labels_added}, {"check_added", c.check_added},
                     {"seen_added", c.seen_added},     {"misaligned_dropped", c.misaligned_dropped},
                     {"ms", Round(r.temporal_ms, 1e3)}};
  }
  return j.dump(1) + "\n";
}

void WriteC3d(const std::filesystem::path& path, const InpaintResult& result, double fps) {
  ezc3d::c3d c3d;
  ezc3d::ParametersNS::GroupNS::Parameter rate("RATE");
  rate.set(std::vector<double>{fps});
  c3d.parameter("POINT", rate);
  // POINT:UNITS is ezc3d's default "mm" (setting it again corrupts files
  // with more than 255 points in ezc3d 1.7.2: the LABELS2 split).
  std::vector<std::string> names;
  names.reserve(result.num_vertices);
  for (int v = 0; v < result.num_vertices; ++v) names.push_back(Suit::CornerName(v));
  c3d.point(names);
  std::vector<ezc3d::DataNS::Frame> frames;
  for (int f = 0; f < result.num_frames; ++f) {
    ezc3d::DataNS::Points3dNS::Points pts(result.num_vertices);
    for (int v = 0; v < result.num_vertices; ++v) {
      const size_t i = static_cast<size_t>(f) * result.num_vertices + v;
      ezc3d::DataNS::Points3dNS::Point p;
      if (result.state[i] == VertexState::kMissing) {
        p.set(NAN, NAN, NAN, -1);
      } else {
        // Residual: 0 for observed, 1 for filled (the state survives a
        // round trip through any C3D reader).
        p.set(result.xyz[3 * i], result.xyz[3 * i + 1], result.xyz[3 * i + 2],
              result.state[i] == VertexState::kObserved ? 0.0 : 1.0);
      }
      pts.point(p, v);
    }
    ezc3d::DataNS::Frame frame;
    frame.add(pts);
    frames.push_back(std::move(frame));
  }
  for (auto& f : frames) c3d.frame(f);
  WriteFileAtomicWith(path, [&](const std::filesystem::path& tmp) { c3d.write(tmp.string()); });
}

cv::Mat DrawOverlay(const cv::Mat& grey, const ImageResult& r) {
  cv::Mat bgr;
  cv::cvtColor(grey, bgr, cv::COLOR_GRAY2BGR);
  std::vector<bool> labeled(r.corners.size(), false);
  for (const auto& [det, id] : r.labeling.labels) labeled[det] = true;
  for (const AcceptedQuad& q : r.labeling.quads) {
    std::vector<cv::Point> poly;
    for (int k : q.corners) poly.emplace_back(cvRound(r.corners[k].x), cvRound(r.corners[k].y));
    cv::polylines(bgr, poly, true, cv::Scalar(0, 200, 0), 1, cv::LINE_AA);
    cv::circle(bgr, poly[0], 3, cv::Scalar(255, 0, 255), -1, cv::LINE_AA);  // code's top-left
    cv::Point c(0, 0);
    for (const auto& p : poly) c += p;
    cv::putText(bgr, q.code, c / 4 + cv::Point(-8, 5), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 128, 255),
                1, cv::LINE_AA);
  }
  for (size_t i = 0; i < r.corners.size(); ++i) {
    const cv::Point p(cvRound(r.corners[i].x), cvRound(r.corners[i].y));
    cv::circle(bgr, p, 2, labeled[i] ? cv::Scalar(0, 255, 0) : cv::Scalar(0, 0, 255), 1, cv::LINE_AA);
  }
  return bgr;
}

RunSummary RunCapture(const Pipeline& pipeline, const Capture& capture, const RunOptions& opt) {
  namespace fs = std::filesystem;
  const auto start = Clock::now();
  const fs::path out = opt.out_dir;
  const std::string hash = pipeline.config().Hash();
  const Rig& rig = capture.rig();

  std::error_code ec;
  if (fs::exists(out) && !fs::is_empty(out, ec)) {
    if (!opt.resume && !opt.overwrite) {
      ThrowInputError(out.string(), "",
                      "output directory is not empty; pass --resume to continue an interrupted run "
                      "or --overwrite to replace its results");
    }
    if (opt.overwrite) {
      for (const char* sub : {"images", "frames", "temporal", "overlays"}) fs::remove_all(out / sub, ec);
      for (const char* f : {"summary.json", "trajectories.c3d", "config.yaml"}) fs::remove(out / f, ec);
    }
  }
  fs::create_directories(out, ec);
  if (ec) ThrowInputError(out.string(), "", "cannot create output directory: " + ec.message());
  // The summary marks a complete run: remove it first so an interrupted run
  // never looks complete.
  fs::remove(out / "summary.json", ec);
  const TemporalOptions& temporal = pipeline.config().temporal;
  if (!temporal.enabled) fs::remove_all(out / "temporal", ec);  // a resumed run without the stage: none stale
  WriteFileAtomic(out / "config.yaml", pipeline.config().CanonicalYaml());

  struct Task {
    int camera, frame;
  };
  const std::vector<int>& frames = capture.frames();
  std::vector<Task> tasks;
  for (int f : frames)
    for (size_t k = 0; k < rig.size(); ++k)
      if (!capture.ImagePath(static_cast<int>(k), f).empty()) tasks.push_back({static_cast<int>(k), f});

  std::map<int, size_t> frame_index;
  for (size_t i = 0; i < frames.size(); ++i) frame_index[frames[i]] = i;
  std::vector<std::vector<ImageResult>> image_results(frames.size());
  for (size_t i = 0; i < frames.size(); ++i) image_results[i].resize(rig.size());
  std::vector<int> remaining(frames.size(), 0);
  for (const Task& t : tasks) ++remaining[frame_index[t.frame]];
  std::vector<FrameResult> frame_results(frames.size());

  const Suit& suit = capture.suit();
  const std::string overlays = pipeline.config().run.overlays;
  int threads = pipeline.config().run.threads;
  if (threads == 0) threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  threads = std::min<int>(threads, std::max<size_t>(1, tasks.size()));

  // Temporal tasks (frame f from the frame results of f and of the frames within the window, nearest first,
  // the earlier one first at equal distance; never from their temporal results, so the order does not matter)
  // run as soon as those frame results exist, on the thread that completed the last of them: an online mode
  // gets frame f's temporal result once frame f + window is done.
  std::vector<std::vector<size_t>> sources_of(frames.size());
  std::vector<std::vector<size_t>> needed_by(frames.size());  // i -> the temporal tasks that read frame i
  for (size_t i = 0; temporal.enabled && i < frames.size(); ++i) {
    for (int d = 1; d <= temporal.window; ++d) {
      for (const int g : {frames[i] - d, frames[i] + d}) {
        const auto it = frame_index.find(g);
        if (it != frame_index.end()) sources_of[i].push_back(it->second);
      }
    }
    needed_by[i].push_back(i);
    for (size_t j : sources_of[i]) needed_by[j].push_back(i);
  }
  std::vector<char> frame_done(frames.size(), 0), temporal_claimed(frames.size(), 0);
  std::vector<FrameResult> temporal_results(temporal.enabled ? frames.size() : 0);
  Progress progress("images", tasks.size(), opt.quiet);
  std::unique_ptr<Progress> tprogress;
  if (temporal.enabled) tprogress = std::make_unique<Progress>("temporal", frames.size(), opt.quiet);
  auto run_temporal = [&](size_t j, Triangulator& triangulator) {
    std::vector<const FrameResult*> sources;
    for (size_t k : sources_of[j]) sources.push_back(&frame_results[k]);
    std::vector<const ImageResult*> imgs;
    for (const ImageResult& ir : image_results[j])
      if (ir.camera_index >= 0) imgs.push_back(&ir);
    FrameResult tr = pipeline.PropagateFrame(triangulator, rig, frame_results[j], imgs, sources, suit);
    WriteFileAtomic(out / "temporal" / (FrameName(frames[j]) + ".json"), FrameResultToJson(tr, rig, hash));
    temporal_results[j] = std::move(tr);
    tprogress->Advance();
  };
  std::atomic<size_t> next{0};
  std::atomic<int> reused{0};
  std::mutex mutex;
  std::exception_ptr failure;
  std::atomic<bool> failed{false};

  auto work = [&]() {
    try {
      Worker w = pipeline.CreateWorker();
      while (!failed) {
        const size_t i = next++;
        if (i >= tasks.size()) break;
        const Task t = tasks[i];
        const size_t fi = frame_index[t.frame];
        const fs::path image_path = capture.ImagePath(t.camera, t.frame);
        const fs::path result_path = out / "images" / rig[t.camera].name() / (FrameName(t.frame) + ".json");
        const std::string stamp = InputStamp(image_path);
        ImageResult r;
        bool have = false;
        if (opt.resume && fs::exists(result_path)) {
          const std::string text = ReadFile(result_path);
          const json j = json::parse(text, nullptr, false);
          if (!j.is_discarded() && j.value("config_hash", "") == hash &&
              j.value("input_stamp", "") == stamp) {
            r = ImageResultFromJson(text, result_path.string());
            have = true;
            ++reused;
          }
        }
        if (!have) {
          const auto t0 = Clock::now();
          const cv::Mat grey = ReadGreyImage(image_path, pipeline.config().image);
          const Camera& cam = rig[t.camera];
          if (grey.cols != cam.width() || grey.rows != cam.height()) {
            ThrowInputError(image_path.string(), "",
                            "image is " + std::to_string(grey.cols) + "x" + std::to_string(grey.rows) +
                                " but camera model " + cam.name() + " says " + std::to_string(cam.width()) +
                                "x" + std::to_string(cam.height()));
          }
          const double read_ms = Ms(t0, Clock::now());
          r = pipeline.ProcessImage(w, grey, suit);
          r.timings.read_ms = read_ms;
          r.camera = cam.name();
          r.frame = t.frame;
          WriteFileAtomic(result_path, ImageResultToJson(r, image_path.string(), hash, stamp));
          if (overlays == "all" || (overlays == "first" && fi == 0)) {
            const fs::path ov = out / "overlays" / cam.name() / (FrameName(t.frame) + ".png");
            const cv::Mat img = DrawOverlay(grey, r);
            std::vector<uchar> buf;
            if (!cv::imencode(".png", img, buf)) throw Error(ov.string() + ": cannot encode overlay");
            WriteFileAtomic(ov, std::string_view(reinterpret_cast<const char*>(buf.data()), buf.size()));
          }
        }
        r.camera_index = t.camera;
        bool frame_ready = false;
        {
          std::lock_guard<std::mutex> lock(mutex);
          image_results[fi][t.camera] = std::move(r);
          frame_ready = --remaining[fi] == 0;
        }
        progress.Advance();
        if (frame_ready) {
          std::vector<const ImageResult*> imgs;
          for (const ImageResult& ir : image_results[fi])
            if (ir.camera_index >= 0) imgs.push_back(&ir);
          FrameResult fr = pipeline.ProcessFrame(w, rig, t.frame, imgs, &suit);
          WriteFileAtomic(out / "frames" / (FrameName(t.frame) + ".json"), FrameResultToJson(fr, rig, hash));
          std::vector<size_t> ready;  // temporal tasks whose inputs are all there now
          {
            std::lock_guard<std::mutex> lock(mutex);
            frame_results[fi] = std::move(fr);
            frame_done[fi] = 1;
            for (size_t j : needed_by[fi]) {  // empty without the temporal stage
              if (temporal_claimed[j] || !frame_done[j]) continue;
              bool all = true;
              for (size_t k : sources_of[j]) all = all && frame_done[k];
              if (!all) continue;
              temporal_claimed[j] = 1;
              ready.push_back(j);
            }
          }
          for (size_t j : ready) run_temporal(j, *w.triangulator);
        }
      }
    } catch (...) {
      std::lock_guard<std::mutex> lock(mutex);
      if (!failure) failure = std::current_exception();
      failed = true;
    }
  };
  std::vector<std::thread> pool;
  for (int i = 0; i < threads; ++i) pool.emplace_back(work);
  for (auto& th : pool) th.join();
  if (failure) std::rethrow_exception(failure);
  progress.Finish();

  // Temporal tasks no frame task completed the inputs of (a frame without images): their inputs are final
  // now.
  std::unique_ptr<Triangulator> sweep_triangulator;
  for (size_t j = 0; j < temporal_results.size(); ++j) {
    if (temporal_claimed[j]) continue;
    if (!sweep_triangulator) sweep_triangulator = pipeline.CreateTriangulator();
    run_temporal(j, *sweep_triangulator);
  }
  if (tprogress) tprogress->Finish();
  const std::vector<FrameResult>& final_results = temporal.enabled ? temporal_results : frame_results;

  // Sequence stage.
  InpaintInput in;
  in.num_vertices = suit.num_corners();
  in.frame_numbers = frames;
  for (const FrameResult& fr : final_results) in.points.push_back(fr.points);
  for (const SuitCode& c : suit.codes()) in.quads.push_back(c.corners);
  const auto ti = Clock::now();
  const InpaintResult completed = pipeline.CreateInpainter()->Inpaint(in);
  const double inpaint_ms = Ms(ti, Clock::now());
  const auto tc = Clock::now();
  WriteC3d(out / "trajectories.c3d", completed, pipeline.config().run.fps);
  const double c3d_ms = Ms(tc, Clock::now());

  RunSummary s;
  s.images = static_cast<int>(tasks.size());
  s.frames = static_cast<int>(frames.size());
  s.reused_images = reused;
  std::vector<double> per_image_ms;
  json timing = json::object();
  double sums[5] = {0, 0, 0, 0, 0};
  for (const auto& fr : image_results) {
    for (const ImageResult& r : fr) {
      if (r.camera_index < 0) continue;
      s.corners += r.corners.size();
      s.candidates += r.num_candidates;
      s.accepted_quads += r.labeling.quads.size();
      s.labels += r.labeling.labels.size();
      const ImageTimings& t = r.timings;
      sums[0] += t.read_ms;
      sums[1] += t.corners_ms;
      sums[2] += t.quads_ms;
      sums[3] += t.classify_ms;
      sums[4] += t.label_ms;
      per_image_ms.push_back(t.read_ms + t.corners_ms + t.quads_ms + t.classify_ms + t.label_ms);
    }
  }
  double tri_ms = 0, temporal_ms = 0;
  for (const FrameResult& fr : temporal_results) {
    temporal_ms += fr.temporal_ms;
    for (const auto& [cam, ls] : fr.view_labels) s.temporal_labels += ls.size();
    s.temporal_points_added += fr.temporal_counts.points_added;
    s.temporal_labels_added +=
        fr.temporal_counts.labels_added + fr.temporal_counts.check_added + fr.temporal_counts.seen_added;
  }
  for (const FrameResult& fr : final_results) s.points += fr.points.size();
  for (const FrameResult& fr : frame_results) {
    tri_ms += fr.triangulate_ms + fr.multiview_ms;
    for (const auto& [cam, ls] : fr.view_labels) s.multiview_labels += ls.size();
    s.multiview_added += fr.multiview_counts.added;
  }
  s.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  std::sort(per_image_ms.begin(), per_image_ms.end());
  const double n = std::max<size_t>(1, per_image_ms.size());
  json j;
  j["format"] = "suitcap.run-summary";
  j["version"] = 1;
  j["config"] = pipeline.config().source.string();
  j["config_hash"] = hash;
  j["plugins"] = {{"corner_detector", pipeline.config().corner_detector.plugin},
                  {"quad_classifier", pipeline.config().quad_classifier.plugin},
                  {"triangulator", pipeline.config().triangulator.plugin},
                  {"inpainter", pipeline.config().inpainter.plugin}};
  j["cameras"] = rig.size();
  j["frames"] = s.frames;
  j["images"] = s.images;
  j["reused_images"] = s.reused_images;
  j["threads"] = threads;
  j["counts"] = {{"corners", s.corners}, {"candidates", s.candidates}, {"accepted_quads", s.accepted_quads},
                 {"labels", s.labels},   {"points", s.points},         {"suit_corners", suit.num_corners()}};
  if (pipeline.config().multiview.enabled) {
    j["counts"]["multiview_labels"] = s.multiview_labels;
    j["counts"]["multiview_added"] = s.multiview_added;
  }
  if (temporal.enabled) {
    j["counts"]["temporal_labels"] = s.temporal_labels;
    j["counts"]["temporal_points_added"] = s.temporal_points_added;
    j["counts"]["temporal_labels_added"] = s.temporal_labels_added;
  }
  j["timings_ms"] = {
      {"per_image_mean",
       {{"read", sums[0] / n},
        {"corners", sums[1] / n},
        {"quads", sums[2] / n},
        {"classify", sums[3] / n},
        {"label", sums[4] / n}}},
      {"per_image_total_median", per_image_ms.empty() ? 0.0 : per_image_ms[per_image_ms.size() / 2]},
      {"triangulate_per_frame_mean", tri_ms / std::max(1, s.frames)},
      {"temporal_per_frame_mean", temporal_ms / std::max(1, s.frames)},
      {"inpaint", inpaint_ms},
      {"c3d", c3d_ms},
      {"wall", s.seconds * 1000}};
  j["outputs"] = {{"images", "images/{camera}/{frame:06d}.json"},
                  {"frames", "frames/{frame:06d}.json"},
                  {"temporal", temporal.enabled ? "temporal/{frame:06d}.json" : ""},
                  {"c3d", "trajectories.c3d"},
                  {"overlays", overlays == "none" ? "" : "overlays/{camera}/{frame:06d}.png"}};
  WriteFileAtomic(out / "summary.json", j.dump(2) + "\n");
  return s;
}

}  // namespace suitcap
