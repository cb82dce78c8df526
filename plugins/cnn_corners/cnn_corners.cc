// CornerdetNet corner detector (paper §3.1, appendix A.1) on libtorch: the
// TorchScript model exported by suitcap.cnn.train_cornerdet run fully
// convolutionally, with the same post-processing as
// suitcap.cnn.cornerdet.detect (docs/cnn.md), step for step, so the two agree
// to float rounding:
//
//   1. optional pre-filter (min_contrast > 0; off by default, it saves no time
//      on 4K frames): cells whose 20x20 window has a grey range below
//      min_contrast are skipped; tiles of tile_cells^2 cells without a live
//      cell never reach the network;
//   2. cells with sigmoid(logit) > threshold;
//   3. clustering: of two corners closer than cluster_px the lower logit goes;
//   4. refinement: 8 re-crops perturbed around each corner, the positions of
//      those with a positive logit averaged, then clustering once more;
//   5. corners closer than border_px to the image border are dropped;
//   6. optional verifier (verify_threshold > 0): CornerVerifyNet reads a 32x32
//      (or, with its context branch, 64x64: the file's signature says which)
//      patch around each corner scored below verify_below
//      (suitcap.cnn.verifier) and the corner stays iff sigmoid(logit) >=
//      verify_threshold.
//
// The model is pinned: its SHA-256 (option sha256) and its signature (the
// file's suitcap.json extra file and a dry run) are checked at load. libtorch
// stays inside this library (hidden symbols, dlopen'ed RTLD_LOCAL).
#include <ATen/Parallel.h>
#include <torch/script.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <optional>
#include <sstream>

#include "cnn_common/model_file.h"
#include "stages/plugin_sdk.h"

namespace suitcap {
namespace {

constexpr int kCell = 8;     // paper A.1: 8x8 cells
constexpr int kMargin = 6;   // paper A.1: 6 px margin per side
constexpr int kWindow = 20;  // 8 + 2 * 6: the network's input crop
constexpr float kSkippedLogit = -30.0f;

using cnn_plugin::LoadPinned;

// CornerVerifyNet inputs (suitcap.cnn.verifier.PATCHES): 32x32, or 64x64 with
// the context branch.
constexpr int kPatch = 32, kContextPatch = 64;
// The refinement re-crops may start this far outside the padded image (as
// suitcap.cnn.cornerdet.refine), whatever the buffer's padding.
constexpr int kRefineExtra = 16;

// The shipped models: <this library's directory>/../models/<name>.
std::filesystem::path DefaultModel(const char* name) {
  const std::filesystem::path dir = cnn_plugin::ShippedModelDir();
  return dir.empty() ? dir : dir / name;
}

class CnnCornerDetector : public CornerDetector {
 public:
  struct Options {
    // TorchScript CornerdetNet; absolute, or relative to the working
    // directory; "" = the shipped model (lib/suitcap/models/cornerdet.pt).
    std::string model = "";
    // Expected SHA-256 of the model file (hex); "" = not checked.
    std::string sha256 = "";
    // A cell holds a corner if sigmoid(logit) > threshold (chosen on the
    // validation captures, recall first: docs/cnn.md).
    double threshold = 0.2;
    // Paper A.1 clustering distance (px).
    double cluster_px = 3.0;
    // Paper A.1 perturbed re-crop refinement.
    bool refine = true;
    // Pre-filter: windows with a smaller grey range (0..1) are skipped; 0 =
    // off, the default: on 4K frames it saves no time (docs/cnn.md).
    double min_contrast = 0.0;
    // Pre-filter granularity (cells per tile side).
    int tile_cells = 16;
    // Corners closer than this to the image border are dropped (px).
    double border_px = 3.0;
    // libtorch intra-op threads (process-wide setting); 0 = leave as is.
    int threads = 1;
    // torch::jit::optimize_for_inference at load (oneDNN convolutions);
    // false runs the graph as saved.
    bool optimize = true;
    // CornerVerifyNet: a corner stays iff sigmoid(logit) >= this; 0 = no
    // verifier (configs/cnn.yaml: the shipped verifier's threshold).
    double verify_threshold = 0.0;
    // TorchScript CornerVerifyNet; "" = the shipped one
    // (lib/suitcap/models/cornerverify.pt).
    std::string verifier_model = "";
    // Expected SHA-256 of the verifier file; "" = not checked.
    std::string verifier_sha256 = "";
    // Only corners CornerdetNet scores below this are verified (the surer
    // ones are nearly all true: on the held-out test, verifying 41 % of the
    // detections removes as many false positives as verifying all).
    double verify_below = 0.95;

    bool Check(std::string* error) const {
      auto fail = [&](const std::string& m) {
        *error = m;
        return false;
      };
      if (!(threshold > 0 && threshold < 1)) return fail("'threshold': must be in (0, 1)");
      if (!(cluster_px >= 0)) return fail("'cluster_px': must be >= 0");
      if (!(min_contrast >= 0 && min_contrast < 1)) return fail("'min_contrast': must be in [0, 1)");
      if (tile_cells < 1 || tile_cells > 512) return fail("'tile_cells': must be in [1, 512]");
      if (!(border_px >= 0)) return fail("'border_px': must be >= 0");
      if (threads < 0) return fail("'threads': must be >= 0");
      if (!(verify_threshold >= 0 && verify_threshold < 1))
        return fail("'verify_threshold': must be in [0, 1)");
      if (!(verify_below > 0 && verify_below <= 1)) return fail("'verify_below': must be in (0, 1]");
      for (const auto& [name, hash] : {std::pair<const char*, const std::string*>{"sha256", &sha256},
                                       {"verifier_sha256", &verifier_sha256}}) {
        if (!hash->empty() &&
            (hash->size() != 64 || hash->find_first_not_of("0123456789abcdefABCDEF") != std::string::npos)) {
          return fail(std::string("'") + name + "': must be 64 hex digits");
        }
      }
      return true;
    }
  };

  static OptionBinder<Options> Binder() {
    OptionBinder<Options> b;
    b.Add("model", &Options::model, "TorchScript CornerdetNet file (\"\": the shipped model)")
        .Add("sha256", &Options::sha256, "expected SHA-256 of the model file (\"\": unchecked)")
        .Add("threshold", &Options::threshold, "corner if sigmoid(logit) > threshold")
        .Add("cluster_px", &Options::cluster_px,
             "paper A.1: drop the weaker of two corners closer than this (px)")
        .Add("refine", &Options::refine, "paper A.1: perturbed re-crop refinement")
        .Add("min_contrast", &Options::min_contrast,
             "pre-filter: skip windows with a smaller grey range (0..1)")
        .Add("tile_cells", &Options::tile_cells, "pre-filter tile size (cells)")
        .Add("border_px", &Options::border_px, "drop corners closer than this to the border (px)")
        .Add("threads", &Options::threads, "libtorch intra-op threads (process-wide; 0 = unchanged)")
        .Add("optimize", &Options::optimize,
             "torch::jit::optimize_for_inference at load (oneDNN kernels; false: the graph as saved)")
        .Add("verify_threshold", &Options::verify_threshold,
             "CornerVerifyNet: keep a corner iff sigmoid(logit) >= this (0: no verifier)")
        .Add("verifier_model", &Options::verifier_model,
             "TorchScript CornerVerifyNet file (\"\": the shipped verifier)")
        .Add("verifier_sha256", &Options::verifier_sha256,
             "expected SHA-256 of the verifier file (\"\": unchecked)")
        .Add("verify_below", &Options::verify_below, "only corners scored below this are verified (1: all)");
    return b;
  }

  explicit CnnCornerDetector(const Options& o) : o_(o) {
    path_ = o_.model.empty() ? DefaultModel("cornerdet.pt") : std::filesystem::path(o_.model);
    const std::string where = "model '" + path_.string() + "'";
    if (o_.threads > 0) at::set_num_threads(o_.threads);
    nlohmann::json meta;
    module_ = LoadPinned(path_, o_.sha256, where, &meta, o_.optimize);
    if (meta.value("format", "") != "suitcap.cornerdet" || meta.value("version", 0) != 1 ||
        meta.value("cell", 0) != kCell || meta.value("margin", 0) != kMargin) {
      throw Error(where + ": signature " + meta.dump() + ", expected suitcap.cornerdet v1, cell 8, margin 6");
    }
    // Dry run: a 28x20 input must give 2x1 cells of logits and offsets.
    auto [lg, of] = Run(torch::zeros({1, 1, kWindow + kCell, kWindow}));
    if (lg.sizes() != torch::IntArrayRef({1, 1, 2, 1}) || of.sizes() != torch::IntArrayRef({1, 2, 2, 1})) {
      throw Error(where + ": outputs must be (logits [N,1,h,w], offsets [N,2,h,w])");
    }
    if (o_.verify_threshold > 0) {
      const std::filesystem::path vp = o_.verifier_model.empty() ? DefaultModel("cornerverify.pt")
                                                                 : std::filesystem::path(o_.verifier_model);
      const std::string vwhere = "verifier_model '" + vp.string() + "'";
      nlohmann::json vmeta;
      verifier_ = LoadPinned(vp, o_.verifier_sha256, vwhere, &vmeta, o_.optimize);
      const int patch = vmeta.value("patch", 0);
      if (vmeta.value("format", "") != "suitcap.cornerverify" || vmeta.value("version", 0) != 1 ||
          (patch != kPatch && patch != kContextPatch)) {
        throw Error(vwhere + ": signature " + vmeta.dump() +
                    ", expected suitcap.cornerverify v1, patch 32 or 64");
      }
      patch_ = patch;
      // The buffer's padding beyond the margin: a whole number of cells that
      // holds every patch whole (the centre is clamped to 2 px outside).
      extra_ = std::max(kRefineExtra, (patch_ / 2 + 2 - kMargin + kCell - 1) / kCell * kCell);
      const torch::Tensor out = verifier_->forward({torch::zeros({2, 1, patch_, patch_})}).toTensor();
      if (out.sizes() != torch::IntArrayRef({2})) throw Error(vwhere + ": output must be logits [N]");
    }
  }

  std::vector<Corner> Detect(const cv::Mat& image) override {
    c10::InferenceMode guard;
    if (o_.threads > 0) at::set_num_threads(o_.threads);
    const int h = image.rows, w = image.cols;
    if (h < 1 || w < 1) return {};
    const int ch = (h + kCell - 1) / kCell, cw = (w + kCell - 1) / kCell;
    // Padded as suitcap.cnn.cornerdet.pad_image, plus room for the refinement
    // re-crops and whole tiles. Padded in the input's own type, then converted
    // once, into buffers kept between calls (fresh 36 MB buffers a 4K frame
    // cost ~25 ms of page faults).
    const int t = o_.tile_cells;
    const int th = (ch + t - 1) / t, tw = (cw + t - 1) / t;
    const int extra = extra_;
    const int pad_b = std::max(kMargin + ch * kCell - h, th * t * kCell + 12 - kMargin - h) + extra;
    const int pad_r = std::max(kMargin + cw * kCell - w, tw * t * kCell + 12 - kMargin - w) + extra;
    cv::copyMakeBorder(image, big_in_, kMargin + extra, pad_b, kMargin + extra, pad_r, cv::BORDER_REPLICATE);
    big_in_.convertTo(big_, CV_32F, 1.0 / 255.0);
    const cv::Mat& big = big_;
    const torch::Tensor all = torch::from_blob(big.data, {1, 1, big.rows, big.cols}, torch::kFloat32);
    // The padded image of the Python code: rows [extra, extra + 8 ch + 12).
    const torch::Tensor padded =
        all.slice(2, extra, extra + ch * kCell + 12).slice(3, extra, extra + cw * kCell + 12);

    torch::Tensor logits = torch::full({th * t, tw * t}, kSkippedLogit);
    torch::Tensor offsets = torch::zeros({2, th * t, tw * t});
    torch::Tensor live;
    if (o_.min_contrast > 0) {
      const torch::Tensor p = padded.contiguous();
      const torch::Tensor mx = torch::max_pool2d(torch::max_pool2d(p, 4, 4), 5, 2);
      const torch::Tensor mn = -torch::max_pool2d(torch::max_pool2d(-p, 4, 4), 5, 2);
      live = ((mx - mn)[0][0] >= static_cast<float>(o_.min_contrast));
      torch::Tensor lt = torch::constant_pad_nd(live.unsqueeze(0).unsqueeze(0).to(torch::kFloat32),
                                                {0, tw * t - cw, 0, th * t - ch});
      lt = torch::max_pool2d(lt, t, t)[0][0] > 0;
      const torch::Tensor idx = torch::nonzero(lt);
      const int n = static_cast<int>(idx.size(0));
      if (n > 0) {
        const int s = t * kCell;
        std::vector<torch::Tensor> crops;
        auto acc = idx.accessor<int64_t, 2>();
        const torch::Tensor tiles = all.slice(2, extra).slice(3, extra);
        for (int k = 0; k < n; ++k) {
          const int64_t i = acc[k][0], j = acc[k][1];
          crops.push_back(tiles[0].slice(1, i * s, i * s + s + 12).slice(2, j * s, j * s + s + 12));
        }
        auto [lg, of] = Run(torch::stack(crops));
        for (int k = 0; k < n; ++k) {
          const int64_t i = acc[k][0], j = acc[k][1];
          logits.slice(0, i * t, i * t + t).slice(1, j * t, j * t + t).copy_(lg[k][0]);
          offsets.slice(1, i * t, i * t + t).slice(2, j * t, j * t + t).copy_(of[k]);
        }
      }
    } else {
      // The whole buffer through the network, no copy of the padded window: it
      // starts extra = 2 cells before it, so padded cell (i, j) is cell
      // (i + 2, j + 2) here (the same 20x20 window).
      const int e = extra / kCell;  // extra_ is a whole number of cells
      auto [lg, of] = Run(all);
      logits.slice(0, 0, ch).slice(1, 0, cw).copy_(lg[0][0].slice(0, e, e + ch).slice(1, e, e + cw));
      offsets.slice(1, 0, ch).slice(2, 0, cw).copy_(of[0].slice(1, e, e + ch).slice(2, e, e + cw));
    }
    logits = logits.slice(0, 0, ch).slice(1, 0, cw).contiguous();
    offsets = offsets.slice(1, 0, ch).slice(2, 0, cw).contiguous();
    if (live.defined()) logits.masked_fill_(live.logical_not(), kSkippedLogit);

    // Threshold, cell -> pixel (pixel-centre convention), in row-major cell
    // order as torch.nonzero gives them in Python.
    const float thr = static_cast<float>(std::log(o_.threshold / (1 - o_.threshold)));
    struct Det {
      double x, y, logit;
    };
    std::vector<Det> dets;
    auto L = logits.accessor<float, 2>();
    auto O = offsets.accessor<float, 3>();
    for (int i = 0; i < ch; ++i) {
      for (int j = 0; j < cw; ++j) {
        if (!(L[i][j] > thr)) continue;
        const float x = j * kCell - 0.5f + kCell * O[0][i][j];
        const float y = i * kCell - 0.5f + kCell * O[1][i][j];
        dets.push_back({x, y, L[i][j]});
      }
    }
    dets = Cluster(dets);
    if (o_.refine && !dets.empty()) {
      Refine(all, extra, h, w, &dets);
      dets = Cluster(dets);  // two detections of one corner can converge on it
    }
    std::vector<Corner> out;
    const double b = o_.border_px;
    for (const Det& d : dets) {
      if (d.x < b || d.y < b || d.x > w - 1 - b || d.y > h - 1 - b) continue;
      out.push_back({d.x, d.y, 1.0 / (1.0 + std::exp(-d.logit))});
    }
    if (verifier_ && !out.empty()) out = Verify(all, extra, h, w, out);
    return out;
  }

 private:
  std::pair<torch::Tensor, torch::Tensor> Run(const torch::Tensor& x) {
    const auto out = module_.forward({x}).toTuple();
    return {out->elements()[0].toTensor(), out->elements()[1].toTensor()};
  }

  // The size x size window at (row, col) of the contiguous [1, 1, H, W] image
  // `all`, row by row into dst: thousands of tensor slices + torch::stack cost
  // ~25 ms a 4K frame, the copies ~1 ms. The caller keeps the window inside.
  static void CopyCrop(const torch::Tensor& all, int64_t row, int64_t col, int size, float* dst) {
    const float* src = all.data_ptr<float>();
    const int64_t stride = all.size(3);
    for (int r = 0; r < size; ++r)
      std::memcpy(dst + r * size, src + (row + r) * stride + col, size * sizeof(float));
  }

  // Strongest first (stable for ties); drop any closer than cluster_px to a
  // kept one. Returns the kept ones in their original order.
  template <class D>
  std::vector<D> Cluster(const std::vector<D>& d) const {
    std::vector<size_t> order(d.size());
    for (size_t i = 0; i < d.size(); ++i) order[i] = i;
    std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return d[a].logit > d[b].logit; });
    std::vector<bool> keep(d.size(), false);
    std::vector<size_t> kept;
    const double r = o_.cluster_px;
    for (size_t k : order) {
      bool ok = true;
      for (size_t q : kept) {
        if (std::hypot(d[q].x - d[k].x, d[q].y - d[k].y) < r) {
          ok = false;
          break;
        }
      }
      if (ok) {
        kept.push_back(k);
        keep[k] = true;
      }
    }
    std::vector<D> out;
    for (size_t i = 0; i < d.size(); ++i)
      if (keep[i]) out.push_back(d[i]);
    return out;
  }

  // Paper A.1 re-crops, as suitcap.cnn.cornerdet.refine: `all` is the image
  // padded by margin + extra on the top and left.
  template <class D>
  void Refine(const torch::Tensor& all, int extra, int h, int w, std::vector<D>* dets) {
    // As suitcap.cnn.cornerdet.REFINE_SHIFTS: 8 positions (a, b), each of a, b
    // in {2, 3, 4, 5} twice (docs/cnn.md "Post-processing").
    static const int kShift[8][2] = {{2, 2}, {3, 4}, {4, 5}, {5, 3}, {2, 4}, {3, 2}, {4, 3}, {5, 5}};
    constexpr int kCrops = 8;
    // The crops are copied into one batch (CopyCrop).
    const int64_t n = static_cast<int64_t>(dets->size()) * kCrops;
    torch::Tensor batch = torch::empty({n, 1, kWindow, kWindow});
    float* dst = batch.data_ptr<float>();
    std::vector<std::pair<double, double>> origin;
    origin.reserve(n);
    for (const D& d : *dets) {
      const int rx = static_cast<int>(std::nearbyint(d.x)), ry = static_cast<int>(std::nearbyint(d.y));
      for (const auto& [a, b] : kShift) {
        const int x0 = std::clamp(rx - kMargin - a, -kMargin - kRefineExtra, w + kRefineExtra - kWindow);
        const int y0 = std::clamp(ry - kMargin - b, -kMargin - kRefineExtra, h + kRefineExtra - kWindow);
        const int64_t py = y0 + kMargin + extra, px = x0 + kMargin + extra;
        CopyCrop(all, py, px, kWindow, dst);
        dst += kWindow * kWindow;
        origin.emplace_back(x0 + kMargin - 0.5, y0 + kMargin - 0.5);
      }
    }
    auto [lg, of] = Run(batch);
    auto L = lg.accessor<float, 4>();
    auto O = of.accessor<float, 4>();
    for (size_t k = 0; k < dets->size(); ++k) {
      double sx = 0, sy = 0;
      int n = 0;
      for (int m = 0; m < kCrops; ++m) {
        const size_t c = k * kCrops + m;
        if (!(L[c][0][0][0] > 0)) continue;
        sx += static_cast<float>(O[c][0][0][0] * kCell) + origin[c].first;
        sy += static_cast<float>(O[c][1][0][0] * kCell) + origin[c].second;
        ++n;
      }
      if (n > 0) {
        (*dets)[k].x = sx / n;
        (*dets)[k].y = sy / n;
      }
    }
  }

  // CornerVerifyNet on the patch_ x patch_ patch around each corner, as
  // suitcap.cnn.verifier.patches: centred on (floor(x + 0.5), floor(y + 0.5)),
  // the centre clamped to [-2, size + 1], edge-replicated (`all` is the image
  // padded by margin + extra >= patch_ / 2 + 2 px on every side).
  std::vector<Corner> Verify(const torch::Tensor& all, int extra, int h, int w,
                             const std::vector<Corner>& in) {
    const int pad = kMargin + extra;
    std::vector<size_t> which;  // the corners verified
    for (size_t k = 0; k < in.size(); ++k)
      if (in[k].score < o_.verify_below) which.push_back(k);
    if (which.empty()) return in;
    const int P = patch_;
    torch::Tensor batch = torch::empty({static_cast<int64_t>(which.size()), 1, P, P});
    float* dst = batch.data_ptr<float>();
    for (size_t k : which) {
      const Corner& c = in[k];
      const int cx = std::clamp(static_cast<int>(std::floor(c.x + 0.5)), -2, w + 1) + pad;
      const int cy = std::clamp(static_cast<int>(std::floor(c.y + 0.5)), -2, h + 1) + pad;
      CopyCrop(all, cy - P / 2, cx - P / 2, P, dst);
      dst += P * P;
    }
    const torch::Tensor logits = verifier_->forward({batch}).toTensor().contiguous();
    auto L = logits.accessor<float, 1>();
    const double thr = std::log(o_.verify_threshold / (1 - o_.verify_threshold));
    std::vector<char> drop(in.size(), 0);
    for (size_t m = 0; m < which.size(); ++m) drop[which[m]] = !(static_cast<double>(L[m]) >= thr);
    std::vector<Corner> out;
    for (size_t k = 0; k < in.size(); ++k)
      if (!drop[k]) out.push_back(in[k]);
    return out;
  }

  Options o_;
  std::filesystem::path path_;
  torch::jit::Module module_;
  std::optional<torch::jit::Module> verifier_;
  int patch_ = kPatch;        // the verifier's input size (its signature's "patch")
  int extra_ = kRefineExtra;  // the frame buffer's padding beyond kMargin
  cv::Mat big_in_, big_;      // the padded frame (input type, float), reused between calls
};

}  // namespace
}  // namespace suitcap

SUITCAP_CORNER_DETECTOR_PLUGIN(
    suitcap::CnnCornerDetector, "cnn", "1.0.0",
    "CornerdetNet (paper A.1) on libtorch: FCN + pre-filter + 3 px clustering + re-crops + CornerVerifyNet")
