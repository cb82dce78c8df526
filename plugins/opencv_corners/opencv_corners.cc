// Classic corner detectors (paper §6.2 baselines): OpenCV's Harris or
// Shi-Tomasi response, non-maximum suppression with a minimum distance (as
// cv::goodFeaturesToTrack does), cv::cornerSubPix refinement, then the
// paper's clustering: of two detections closer than `cluster_px`, the weaker
// is dropped (appendix A.1).
//
// Built twice: SUITCAP_HARRIS selects the Harris response.
#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "stages/plugin_sdk.h"

namespace suitcap {
namespace {

class OpenCvCornerDetector : public CornerDetector {
 public:
  struct Options {
    // Neighbourhood of the structure tensor (px), OpenCV blockSize.
    int block_size = 5;
    // Sobel aperture, OpenCV ksize (1, 3, 5 or 7).
    int aperture = 3;
    // Harris free parameter k (Harris only).
    double harris_k = 0.04;
    // Keep maxima above quality_level * (strongest response), OpenCV
    // qualityLevel.
    double quality_level = 0.01;
    // Minimum distance between maxima before refinement (px).
    double min_distance_px = 4;
    // Upper bound on detections per image (strongest first).
    int max_corners = 50000;
    // cornerSubPix half window (px): the search window is 2w+1 square.
    int subpix_half_window = 4;
    int subpix_max_iterations = 40;
    double subpix_epsilon = 0.001;
    // Paper A.1 clustering: drop the weaker of two detections closer than
    // this after refinement (px).
    double cluster_px = 3.0;

    bool Check(std::string* error) const {
      auto fail = [&](const std::string& m) {
        *error = m;
        return false;
      };
      if (block_size < 2 || block_size > 31) return fail("'block_size': must be in [2, 31]");
      if (aperture != 1 && aperture != 3 && aperture != 5 && aperture != 7) {
        return fail("'aperture': must be 1, 3, 5 or 7");
      }
      if (!(quality_level > 0 && quality_level < 1)) return fail("'quality_level': must be in (0, 1)");
      if (!(min_distance_px >= 0)) return fail("'min_distance_px': must be >= 0");
      if (max_corners < 1) return fail("'max_corners': must be >= 1");
      if (subpix_half_window < 1 || subpix_half_window > 20) {
        return fail("'subpix_half_window': must be in [1, 20]");
      }
      if (subpix_max_iterations < 0) return fail("'subpix_max_iterations': must be >= 0");
      if (!(subpix_epsilon > 0)) return fail("'subpix_epsilon': must be > 0");
      if (!(cluster_px >= 0)) return fail("'cluster_px': must be >= 0");
      return true;
    }
  };

  static OptionBinder<Options> Binder() {
    OptionBinder<Options> b;
    b.Add("block_size", &Options::block_size, "structure tensor neighbourhood (px), OpenCV blockSize")
        .Add("aperture", &Options::aperture, "Sobel aperture, OpenCV ksize");
#ifdef SUITCAP_HARRIS
    b.Add("harris_k", &Options::harris_k, "Harris free parameter k");
#endif
    b.Add("quality_level", &Options::quality_level, "keep maxima above this fraction of the strongest")
        .Add("min_distance_px", &Options::min_distance_px, "least distance between maxima (px)")
        .Add("max_corners", &Options::max_corners, "most detections per image")
        .Add("subpix_half_window", &Options::subpix_half_window, "cornerSubPix half window (px)")
        .Add("subpix_max_iterations", &Options::subpix_max_iterations, "cornerSubPix iterations")
        .Add("subpix_epsilon", &Options::subpix_epsilon, "cornerSubPix convergence (px)")
        .Add("cluster_px", &Options::cluster_px,
             "paper A.1: drop the weaker of two corners closer than this (px)");
    return b;
  }

  explicit OpenCvCornerDetector(const Options& o) : o_(o) {}

  std::vector<Corner> Detect(const cv::Mat& image) override {
    cv::Mat response;
#ifdef SUITCAP_HARRIS
    cv::cornerHarris(image, response, o_.block_size, o_.aperture, o_.harris_k);
#else
    cv::cornerMinEigenVal(image, response, o_.block_size, o_.aperture);
#endif
    double max_response = 0;
    cv::minMaxLoc(response, nullptr, &max_response);
    if (!(max_response > 0)) return {};
    const float threshold = static_cast<float>(o_.quality_level * max_response);
    cv::Mat dilated;
    cv::dilate(response, dilated, cv::Mat());

    struct Candidate {
      float r;
      int x, y;
    };
    std::vector<Candidate> cands;
    for (int y = 1; y + 1 < response.rows; ++y) {
      const float* r = response.ptr<float>(y);
      const float* d = dilated.ptr<float>(y);
      for (int x = 1; x + 1 < response.cols; ++x) {
        if (r[x] > threshold && r[x] == d[x]) cands.push_back({r[x], x, y});
      }
    }
    std::sort(cands.begin(), cands.end(), [](const Candidate& a, const Candidate& b) { return a.r > b.r; });

    std::vector<cv::Point2f> points;
    std::vector<float> scores;
    KeepSeparated(cands, o_.min_distance_px, image.size(), &points, &scores);

    if (!points.empty() && o_.subpix_max_iterations > 0) {
      cv::cornerSubPix(image, points, cv::Size(o_.subpix_half_window, o_.subpix_half_window),
                       cv::Size(-1, -1),
                       cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS,
                                        o_.subpix_max_iterations, o_.subpix_epsilon));
    }
    // Clustering after refinement: points are still sorted strongest first.
    std::vector<cv::Point2f> kept;
    std::vector<float> kept_scores;
    Cluster(points, scores, o_.cluster_px, image.size(), &kept, &kept_scores);
    std::vector<Corner> out;
    out.reserve(kept.size());
    for (size_t i = 0; i < kept.size(); ++i) {
      if (kept[i].x < 0 || kept[i].y < 0 || kept[i].x > image.cols - 1 || kept[i].y > image.rows - 1)
        continue;
      out.push_back({kept[i].x, kept[i].y, kept_scores[i]});
    }
    return out;
  }

 private:
  // Greedy minimum-distance selection on a grid, strongest first (what
  // cv::goodFeaturesToTrack does), capped at max_corners.
  template <class C>
  void KeepSeparated(const std::vector<C>& cands, double min_dist, cv::Size size,
                     std::vector<cv::Point2f>* points, std::vector<float>* scores) const {
    const double cell = std::max(1.0, min_dist);
    const int gw = static_cast<int>(size.width / cell) + 1;
    const int gh = static_cast<int>(size.height / cell) + 1;
    std::vector<std::vector<cv::Point2f>> grid(static_cast<size_t>(gw) * gh);
    const double d2 = min_dist * min_dist;
    for (const C& c : cands) {
      if (static_cast<int>(points->size()) >= o_.max_corners) break;
      const int gx = static_cast<int>(c.x / cell), gy = static_cast<int>(c.y / cell);
      bool ok = true;
      for (int yy = std::max(0, gy - 1); ok && yy <= std::min(gh - 1, gy + 1); ++yy) {
        for (int xx = std::max(0, gx - 1); ok && xx <= std::min(gw - 1, gx + 1); ++xx) {
          for (const cv::Point2f& p : grid[yy * gw + xx]) {
            const double dx = p.x - c.x, dy = p.y - c.y;
            if (dx * dx + dy * dy < d2) {
              ok = false;
              break;
            }
          }
        }
      }
      if (!ok) continue;
      grid[gy * gw + gx].push_back(cv::Point2f(static_cast<float>(c.x), static_cast<float>(c.y)));
      points->push_back(cv::Point2f(static_cast<float>(c.x), static_cast<float>(c.y)));
      scores->push_back(c.r);
    }
  }

  static void Cluster(const std::vector<cv::Point2f>& pts, const std::vector<float>& scores, double radius,
                      cv::Size size, std::vector<cv::Point2f>* kept, std::vector<float>* kept_scores) {
    struct P {
      float r;
      float x, y;
    };
    std::vector<P> order;
    for (size_t i = 0; i < pts.size(); ++i) order.push_back({scores[i], pts[i].x, pts[i].y});
    std::stable_sort(order.begin(), order.end(), [](const P& a, const P& b) { return a.r > b.r; });
    const double cell = std::max(1.0, radius);
    const int gw = static_cast<int>(size.width / cell) + 2;
    const int gh = static_cast<int>(size.height / cell) + 2;
    std::vector<std::vector<cv::Point2f>> grid(static_cast<size_t>(gw) * gh);
    const double r2 = radius * radius;
    for (const P& p : order) {
      const int gx = std::clamp(static_cast<int>(p.x / cell), 0, gw - 1);
      const int gy = std::clamp(static_cast<int>(p.y / cell), 0, gh - 1);
      bool ok = true;
      for (int yy = std::max(0, gy - 1); ok && yy <= std::min(gh - 1, gy + 1); ++yy) {
        for (int xx = std::max(0, gx - 1); ok && xx <= std::min(gw - 1, gx + 1); ++xx) {
          for (const cv::Point2f& q : grid[yy * gw + xx]) {
            const double dx = q.x - p.x, dy = q.y - p.y;
            if (dx * dx + dy * dy < r2) {
              ok = false;
              break;
            }
          }
        }
      }
      if (!ok) continue;
      grid[gy * gw + gx].push_back({p.x, p.y});
      kept->push_back({p.x, p.y});
      kept_scores->push_back(p.r);
    }
  }

  Options o_;
};

}  // namespace
}  // namespace suitcap

#ifdef SUITCAP_HARRIS
SUITCAP_CORNER_DETECTOR_PLUGIN(suitcap::OpenCvCornerDetector, "harris", "1.0.0",
                               "OpenCV Harris response + NMS + cornerSubPix + 3 px clustering")
#else
SUITCAP_CORNER_DETECTOR_PLUGIN(suitcap::OpenCvCornerDetector, "shitomasi", "1.0.0",
                               "OpenCV Shi-Tomasi (min eigenvalue) + NMS + cornerSubPix + 3 px clustering")
#endif
