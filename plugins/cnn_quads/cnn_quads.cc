// RejectorNet + RecogNet quad classifier (paper §3.2, appendix A.2) on
// libtorch: two TorchScript models exported by suitcap.cnn.quadnets, run
// exactly as suitcap.cnn.quadnets.classify does (docs/cnn.md), so the two
// agree to float rounding.
//
// Input: N candidates x 4 orientations of rectified grey images, S x S with
// S = rectified_inner + 2 * rectified_margin = 64 + 2 * 20 = 104 (paper A.2);
// image (i, o) is QuadBatchView::Image(i, o), an exact 90-degree rotation of
// image (i, 0) (candidate_quads). Network input x = float32(byte) / 255,
// [n, 1, S, S].
//
//   1. RejectorNet -> p[i][o] = sigmoid(logit) = P(orientation o of candidate
//        i is a valid white square with an upright, legible code and
//        correctly placed corners). The model's dry run tells which of the
//        two RejectorNet signatures it has:
//          [n] logits:    one per image, run on all 4N images (i, o);
//          [n, 4] logits: logit o for orientation o, run on the N images
//                         (i, 0) (suitcap.cnn.quadnets: a quarter the cost);
//        in chunks of `batch` images either way.
//   2. Per candidate: o* = argmax_o p[i][o] (ties -> lowest o), second =
//        max p[i][o] over o != o* (with half_turn, over the perpendicular
//        o* +- 1 only). It goes on to be read iff p[i][o*] >= min_upright and
//        second < max_other (an ambiguous orientation is rejected: a missing
//        label is cheaper than a wrong one).
//   3. RecogNet on the images (i, o*) — with half_turn also (i, o* + 2) —
//        (chunks of `batch`) -> logits [n, 2, A]; softmax over A per head;
//        c_k = argmax (first index on ties), conf_k = its probability; code =
//        alphabet[c_0] alphabet[c_1]; read confidence = min(conf_0, conf_1).
//   4. With half_turn the surer of the two reads wins (o* on ties) and the
//        other read's confidence must be < max_flipped (RecogNet is trained
//        to be unsure on turned squares: a half-turned read that is also
//        confident is ambiguous). Kept iff the read confidence >=
//        min_code_confidence; result {candidate i, orientation, code,
//        confidence = p[i][o*] * read confidence}, in candidate order.
//   5. With report_unread, a candidate that passed step 2 but whose read
//        failed step 4 is returned too, with an empty code, orientation o*
//        and confidence p[i][o*]: a valid square the labeling stage may
//        still label from its neighbours (modules/labeling).
//
// The networks run in float32; sigmoid, softmax, the products and the
// comparisons with the options are computed in double from the float32
// logits, as the Python reference does with numpy. An empty batch returns
// nothing and never calls torch.
//
// Both models are pinned like the `cnn` corner detector's: SHA-256 (options
// rejector_sha256 / recognet_sha256), the suitcap.json extra file (format,
// version, size / inner / margin = the rectified layout, RecogNet's alphabet)
// and a dry run checking output shapes. libtorch stays inside this library
// (hidden symbols, dlopen'ed RTLD_LOCAL).
#include <ATen/Parallel.h>
#include <torch/script.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "cnn_common/model_file.h"
#include "stages/plugin_sdk.h"

namespace suitcap {
namespace {

bool IsSha256(const std::string& s) {
  return s.size() == 64 && s.find_first_not_of("0123456789abcdefABCDEF") == std::string::npos;
}

// A loaded, checked TorchScript model and its suitcap.json signature.
struct LoadedModel {
  torch::jit::Module module;
  nlohmann::json meta;
  std::string where;  // "rejector_model '<path>'", the prefix of every error about it
};

// Reads `path` (option `option`), checks the SHA-256 if `sha256` is set,
// loads it as TorchScript and checks the signature fields every quad network
// shares: format, version, size, inner, margin.
LoadedModel LoadModel(const std::string& option, const std::filesystem::path& path, const std::string& sha256,
                      const std::string& format, int inner, int margin, bool optimize) {
  LoadedModel m;
  m.where = option + " '" + path.string() + "'";
  m.module = cnn_plugin::LoadPinned(path, sha256, m.where, &m.meta, optimize);
  if (!m.meta.is_object()) throw Error(m.where + ": suitcap.json is not a JSON object");
  auto field = [&](const char* name) {
    if (!m.meta.contains(name)) throw Error(m.where + ": suitcap.json field '" + name + "' is missing");
    return m.meta[name];
  };
  auto want_int = [&](const char* name, int expected, const std::string& why) {
    const nlohmann::json v = field(name);
    if (!v.is_number_integer() || v.get<int64_t>() != expected) {
      throw Error(m.where + ": suitcap.json field '" + name + "' is " + v.dump() + ", expected " +
                  std::to_string(expected) + why);
    }
  };
  const nlohmann::json fmt = field("format");
  if (!fmt.is_string() || fmt.get<std::string>() != format) {
    throw Error(m.where + ": suitcap.json field 'format' is " + fmt.dump() + ", expected \"" + format + "\"");
  }
  want_int("version", 1, "");
  want_int("size", inner + 2 * margin, " (rectified_inner + 2 * rectified_margin)");
  want_int("inner", inner, " (option rectified_inner)");
  want_int("margin", margin, " (option rectified_margin)");
  return m;
}

torch::Tensor Forward(LoadedModel& m, const torch::Tensor& x) {
  const c10::IValue out = m.module.forward({x});
  if (!out.isTensor()) throw Error(m.where + ": forward must return one tensor");
  return out.toTensor();
}

class CnnQuadClassifier : public QuadClassifier {
 public:
  struct Options {
    // TorchScript RejectorNet; absolute, or relative to the working
    // directory; "" = the shipped model (lib/suitcap/models/rejector.pt).
    std::string rejector_model = "";
    // Expected SHA-256 of the RejectorNet file (hex); "" = not checked.
    std::string rejector_sha256 = "";
    // TorchScript RecogNet; "" = the shipped lib/suitcap/models/recognet.pt.
    std::string recognet_model = "";
    // Expected SHA-256 of the RecogNet file (hex); "" = not checked.
    std::string recognet_sha256 = "";
    // Least RejectorNet probability of the best orientation (step 2).
    double min_upright = 0.5;
    // The other orientations' probabilities must stay below this (with
    // half_turn: the two perpendicular ones).
    double max_other = 0.5;
    // RecogNet decides between o* and its half turn o* + 2 (RejectorNet's
    // likeliest mistake): it reads both, the surer read wins and the other
    // one's confidence must stay below max_flipped.
    bool half_turn = true;
    double max_flipped = 0.5;
    // Least per-character RecogNet probability (the weaker head; step 4).
    double min_code_confidence = 0.9;
    // Step 5: also return valid squares whose code was not read (empty code).
    bool report_unread = false;
    // Images per network call (memory: batch * S^2 * 4 bytes of input).
    int batch = 512;
    // libtorch intra-op threads (process-wide setting); 0 = leave as is.
    int threads = 1;
    // torch::jit::optimize_for_inference at load (oneDNN convolutions: RejectorNet
    // 2.6x, RecogNet 2.4x faster at 1 thread); false runs the graphs as saved.
    bool optimize = true;
    // Rectified layout (must match candidate_quads and the models' files):
    // the paper's 64 px inner square with a 20 px margin (104 = 64 + 2 * 20).
    int rectified_inner = 64;
    int rectified_margin = 20;

    bool Check(std::string* error) const {
      auto fail = [&](const std::string& m) {
        *error = m;
        return false;
      };
      if (!rejector_sha256.empty() && !IsSha256(rejector_sha256))
        return fail("'rejector_sha256': must be 64 hex digits");
      if (!recognet_sha256.empty() && !IsSha256(recognet_sha256))
        return fail("'recognet_sha256': must be 64 hex digits");
      if (!(min_upright >= 0 && min_upright <= 1)) return fail("'min_upright': must be in [0, 1]");
      if (!(max_other > 0 && max_other <= 1)) return fail("'max_other': must be in (0, 1]");
      if (!(min_code_confidence >= 0 && min_code_confidence <= 1))
        return fail("'min_code_confidence': must be in [0, 1]");
      if (!(max_flipped > 0 && max_flipped <= 1)) return fail("'max_flipped': must be in (0, 1]");
      if (batch < 1 || batch > 65536) return fail("'batch': must be in [1, 65536]");
      if (threads < 0) return fail("'threads': must be >= 0");
      if (rectified_inner < 8 || rectified_inner > 1024)
        return fail("'rectified_inner': must be in [8, 1024]");
      if (rectified_margin < 0 || rectified_margin > 1024)
        return fail("'rectified_margin': must be in [0, 1024]");
      return true;
    }
  };

  static OptionBinder<Options> Binder() {
    OptionBinder<Options> b;
    b.Add("rejector_model", &Options::rejector_model,
          "TorchScript RejectorNet file (\"\": the shipped model)")
        .Add("rejector_sha256", &Options::rejector_sha256,
             "expected SHA-256 of the RejectorNet file (\"\": unchecked)")
        .Add("recognet_model", &Options::recognet_model,
             "TorchScript RecogNet file (\"\": the shipped model)")
        .Add("recognet_sha256", &Options::recognet_sha256,
             "expected SHA-256 of the RecogNet file (\"\": unchecked)")
        .Add("min_upright", &Options::min_upright,
             "read a candidate if its best orientation's RejectorNet probability is >= this")
        .Add("max_other", &Options::max_other,
             "... and the other orientations' (half_turn: the perpendicular ones') probabilities < this")
        .Add("half_turn", &Options::half_turn,
             "RecogNet reads o* and its half turn; the surer read wins, the other must be unsure")
        .Add("max_flipped", &Options::max_flipped, "half_turn: the other read's confidence must be < this")
        .Add("min_code_confidence", &Options::min_code_confidence,
             "keep a code if both RecogNet characters have probability >= this")
        .Add("report_unread", &Options::report_unread,
             "also return valid squares whose code was not read, with an empty code")
        .Add("batch", &Options::batch, "images per network call")
        .Add("threads", &Options::threads, "libtorch intra-op threads (process-wide; 0 = unchanged)")
        .Add("optimize", &Options::optimize,
             "torch::jit::optimize_for_inference at load (oneDNN kernels; false: the graphs as saved)")
        .Add("rectified_inner", &Options::rectified_inner, "rectified square (px), as candidate_quads")
        .Add("rectified_margin", &Options::rectified_margin, "rectified margin (px), as candidate_quads");
    return b;
  }

  explicit CnnQuadClassifier(const Options& o) : o_(o), size_(o.rectified_inner + 2 * o.rectified_margin) {
    if (o_.threads > 0) at::set_num_threads(o_.threads);
    const std::filesystem::path dir = cnn_plugin::ShippedModelDir();
    rejector_ = LoadModel(
        "rejector_model",
        o_.rejector_model.empty() ? dir / "rejector.pt" : std::filesystem::path(o_.rejector_model),
        o_.rejector_sha256, "suitcap.rejector", o_.rectified_inner, o_.rectified_margin, o_.optimize);
    recognet_ = LoadModel(
        "recognet_model",
        o_.recognet_model.empty() ? dir / "recognet.pt" : std::filesystem::path(o_.recognet_model),
        o_.recognet_sha256, "suitcap.recognet", o_.rectified_inner, o_.rectified_margin, o_.optimize);
    const nlohmann::json a = recognet_.meta.value("alphabet", nlohmann::json());
    if (!a.is_string() || a.get<std::string>().empty()) {
      throw Error(recognet_.where + ": suitcap.json field 'alphabet' is " + a.dump() +
                  ", expected a non-empty string");
    }
    alphabet_ = a.get<std::string>();
    for (unsigned char c : alphabet_) {
      if (c < 0x21 || c > 0x7e) {
        throw Error(recognet_.where + ": suitcap.json field 'alphabet' must be printable ASCII characters");
      }
      if (std::count(alphabet_.begin(), alphabet_.end(), c) > 1) {
        throw Error(recognet_.where + ": suitcap.json field 'alphabet' repeats '" + std::string(1, c) + "'");
      }
    }

    // Dry runs: two images in, the documented shapes out.
    c10::InferenceMode guard;
    const torch::Tensor x = torch::zeros({2, 1, size_, size_});
    const torch::Tensor r = Forward(rejector_, x);
    if (r.scalar_type() == torch::kFloat32 && r.sizes() == torch::IntArrayRef({2})) {
      four_logits_ = false;
    } else if (r.scalar_type() == torch::kFloat32 && r.sizes() == torch::IntArrayRef({2, 4})) {
      four_logits_ = true;
    } else {
      throw Error(rejector_.where + ": dry run output is " + Shape(r) +
                  ", expected float32 logits [N] (one per image) or [N, 4] (one per orientation)");
    }
    const torch::Tensor g = Forward(recognet_, x);
    const int64_t n_chars = static_cast<int64_t>(alphabet_.size());
    if (g.dim() == 3 && g.size(0) == 2 && g.size(1) == 2 && g.size(2) != n_chars) {
      throw Error(recognet_.where + ": dry run output is " + Shape(g) +
                  " but suitcap.json field 'alphabet' has " + std::to_string(n_chars) + " characters");
    }
    if (g.sizes() != torch::IntArrayRef({2, 2, n_chars}) || g.scalar_type() != torch::kFloat32) {
      throw Error(recognet_.where + ": dry run output is " + Shape(g) + ", expected float32 [N, 2, " +
                  std::to_string(n_chars) + "] logits");
    }
    for (int b = 0; b < 256; ++b) grey_[b] = static_cast<float>(b) / 255.0f;
  }

  std::vector<QuadResult> Classify(const QuadBatchView& batch) override {
    if (batch.size != size_) {
      throw Error("batch images are " + std::to_string(batch.size) + " px but options say " +
                  std::to_string(size_) + " (rectified_inner + 2 * rectified_margin)");
    }
    if (batch.count <= 0) return {};
    c10::InferenceMode guard;
    if (o_.threads > 0) at::set_num_threads(o_.threads);
    const int n = batch.count;
    auto image = [&](int i, int o) {
      return batch.pixels + (4 * static_cast<size_t>(i) + o) * size_ * size_;
    };

    // 1. RejectorNet: p[4 i + o].
    std::vector<double> p(4 * static_cast<size_t>(n));
    std::vector<const uint8_t*> images;
    if (four_logits_) {
      for (int i = 0; i < n; ++i) images.push_back(image(i, 0));
    } else {
      for (int i = 0; i < n; ++i)
        for (int o = 0; o < 4; ++o) images.push_back(image(i, o));
    }
    const int64_t per_image = four_logits_ ? 4 : 1;
    for (size_t k0 = 0; k0 < images.size(); k0 += o_.batch) {
      const size_t m = std::min<size_t>(o_.batch, images.size() - k0);
      const torch::Tensor logits = Forward(rejector_, Input(images.data() + k0, m)).contiguous();
      if (logits.numel() != static_cast<int64_t>(m) * per_image) {
        throw Error(rejector_.where + ": output is " + Shape(logits) + " for " + std::to_string(m) +
                    " images");
      }
      const float* l = logits.data_ptr<float>();
      for (size_t j = 0; j < m * per_image; ++j) {
        p[k0 * per_image + j] = 1.0 / (1.0 + std::exp(-static_cast<double>(l[j])));
      }
    }

    // 2. The upright orientation, unambiguous (with half_turn, only the
    //    perpendicular orientations count against it).
    std::vector<int> cand, orient;
    for (int i = 0; i < n; ++i) {
      const double* q = p.data() + 4 * static_cast<size_t>(i);
      int best = 0;
      for (int o = 1; o < 4; ++o)
        if (q[o] > q[best]) best = o;
      double second = -1;
      for (int o = 0; o < 4; ++o)
        if (o != best && !(o_.half_turn && o == (best + 2) % 4)) second = std::max(second, q[o]);
      if (q[best] >= o_.min_upright && second < o_.max_other) {
        cand.push_back(i);
        orient.push_back(best);
      }
    }

    // 3. RecogNet reads o* (and, with half_turn, o* + 2).
    std::vector<const uint8_t*> reads;
    for (size_t j = 0; j < cand.size(); ++j) reads.push_back(image(cand[j], orient[j]));
    if (o_.half_turn)
      for (size_t j = 0; j < cand.size(); ++j) reads.push_back(image(cand[j], (orient[j] + 2) % 4));
    const std::vector<Read> r = ReadCodes(reads);

    // 4. The surer read (o* on ties), the other one unsure; confident enough.
    std::vector<QuadResult> out;
    for (size_t j = 0; j < cand.size(); ++j) {
      const int i = cand[j];
      int o = orient[j];
      const double upright = p[4 * static_cast<size_t>(i) + orient[j]];
      Read best = r[j];
      bool read = true;
      if (o_.half_turn) {
        const Read& turned = r[cand.size() + j];
        double flipped = turned.confidence;
        if (turned.confidence > best.confidence) {
          flipped = best.confidence;
          best = turned;
          o = (o + 2) % 4;
        }
        read = flipped < o_.max_flipped;
      }
      read = read && best.confidence >= o_.min_code_confidence;
      if (read) {
        out.push_back({i, o, best.code, upright * best.confidence});
      } else if (o_.report_unread) {
        out.push_back({i, orient[j], "", upright});
      }
    }
    return out;
  }

 private:
  struct Read {
    std::string code;
    double confidence = 0;  // the weaker head's softmax probability
  };

  // RecogNet on `images` in chunks of `batch`: per image the two argmax
  // characters (first index on ties) and the weaker head's probability.
  std::vector<Read> ReadCodes(const std::vector<const uint8_t*>& images) {
    std::vector<Read> out;
    out.reserve(images.size());
    const int64_t n_chars = static_cast<int64_t>(alphabet_.size());
    std::vector<double> prob(n_chars);
    for (size_t j0 = 0; j0 < images.size(); j0 += o_.batch) {
      const size_t m = std::min<size_t>(o_.batch, images.size() - j0);
      const torch::Tensor logits = Forward(recognet_, Input(images.data() + j0, m)).contiguous();
      if (logits.sizes() != torch::IntArrayRef({static_cast<int64_t>(m), 2, n_chars})) {
        throw Error(recognet_.where + ": output is " + Shape(logits) + ", expected [N, 2, " +
                    std::to_string(n_chars) + "]");
      }
      const float* l = logits.data_ptr<float>();
      for (size_t j = 0; j < m; ++j) {
        Read rd{"", 1.0};
        for (int h = 0; h < 2; ++h) {
          const float* lh = l + (2 * j + h) * n_chars;
          const double top = *std::max_element(lh, lh + n_chars);
          double sum = 0;
          for (int64_t a = 0; a < n_chars; ++a) sum += prob[a] = std::exp(lh[a] - top);
          int64_t c = 0;
          for (int64_t a = 0; a < n_chars; ++a) {
            prob[a] /= sum;
            if (prob[a] > prob[c]) c = a;
          }
          rd.code += alphabet_[c];
          rd.confidence = std::min(rd.confidence, prob[c]);
        }
        out.push_back(std::move(rd));
      }
    }
    return out;
  }

  // Network input [m, 1, S, S]: float32(byte) / 255 (a float division, as
  // numpy's in the Python reference, so both feed the same floats).
  torch::Tensor Input(const uint8_t* const* images, size_t m) const {
    torch::Tensor x = torch::empty({static_cast<int64_t>(m), 1, size_, size_}, torch::kFloat32);
    float* dst = x.data_ptr<float>();
    const size_t px = static_cast<size_t>(size_) * size_;
    for (size_t j = 0; j < m; ++j)
      for (size_t k = 0; k < px; ++k) dst[j * px + k] = grey_[images[j][k]];
    return x;
  }

  static std::string Shape(const torch::Tensor& t) {
    std::ostringstream s;
    s << c10::toString(t.scalar_type()) << " " << t.sizes();
    return s.str();
  }

  Options o_;
  int size_;
  LoadedModel rejector_, recognet_;
  bool four_logits_ = false;  // RejectorNet signature: [N, 4] from (i, 0), else [N] per image
  std::string alphabet_;
  float grey_[256];
};

}  // namespace
}  // namespace suitcap

SUITCAP_QUAD_CLASSIFIER_PLUGIN(
    suitcap::CnnQuadClassifier, "cnn", "1.0.0",
    "RejectorNet + RecogNet (paper A.2) on libtorch: upright test, two-character read")
