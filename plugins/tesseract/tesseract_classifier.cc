// Quad classifier on real libtesseract (the paper's Table 7 baseline).
//
// For each candidate the four orientations' inner squares are read with
// Tesseract (LSTM engine, one "word", characters whitelisted to the suit
// alphabet, dictionaries off). An orientation counts only if it reads exactly
// two whitelisted characters; its confidence is the weaker character's. The
// candidate is accepted in its most confident orientation if that confidence
// reaches `min_confidence` and beats the runner-up orientation by
// `min_margin` (an upright-ambiguous read is rejected: prefer missing labels
// to wrong ones).
//
// A cheap ink test first skips candidates whose inner square is blank or
// mostly dark, so Tesseract only sees plausible white squares with a code.
#include <tesseract/baseapi.h>
#include <tesseract/resultiterator.h>

#include <algorithm>
#include <array>
#include <cstdlib>
#include <memory>
#include <opencv2/imgproc.hpp>

#include "stages/plugin_sdk.h"

namespace suitcap {
namespace {

constexpr const char* kDefaultAlphabet = "1234567ABCDEFGJKLMPQRTUVY";

class TesseractClassifier : public QuadClassifier {
 public:
  struct Options {
    // Characters Tesseract may output (the suit alphabet).
    std::string alphabet = kDefaultAlphabet;
    // Tesseract language and data directory ("" = $TESSDATA_PREFIX or the
    // system default, /usr/share/tesseract-ocr/5/tessdata on Debian).
    std::string language = "eng";
    std::string tessdata = "";
    // Tesseract page segmentation mode (7 = single line, 8 = single word,
    // 13 = raw line).
    int psm = 7;
    // Least per-character confidence (0..100) for an orientation to count.
    double min_confidence = 70;
    // Least lead of the best orientation over the second best (0..100).
    double min_margin = 10;
    // Reject when the half-turned square also reads as a code with at least
    // this confidence (0..100; 100 = never reject).
    double max_flipped_confidence = 70;
    // Pixels trimmed off each side of the rectified inner square before OCR
    // (the blurred black neighbours bleed a few pixels in).
    int inset_px = 6;
    // Binarize the crop (Otsu) before OCR.
    bool binarize = true;
    // Upscale factor of the crop before OCR.
    double scale = 1.0;
    // Ink test on the inner square: fraction of pixels darker than the Otsu
    // threshold must lie in [min_ink, max_ink].
    double min_ink = 0.03;
    double max_ink = 0.45;
    // Rectified layout (must match candidate_quads).
    int rectified_margin = 20;
    int rectified_inner = 64;

    bool Check(std::string* error) const {
      auto fail = [&](const std::string& m) {
        *error = m;
        return false;
      };
      if (alphabet.empty()) return fail("'alphabet': must not be empty");
      if (psm < 0 || psm > 13) return fail("'psm': must be a Tesseract page segmentation mode 0..13");
      if (!(min_confidence >= 0 && min_confidence <= 100))
        return fail("'min_confidence': must be in [0, 100]");
      if (!(min_margin >= 0 && min_margin <= 100)) return fail("'min_margin': must be in [0, 100]");
      if (!(max_flipped_confidence >= 0 && max_flipped_confidence <= 100)) {
        return fail("'max_flipped_confidence': must be in [0, 100]");
      }
      if (inset_px < 0 || 2 * inset_px >= rectified_inner - 8) {
        return fail("'inset_px': must be in [0, rectified_inner / 2 - 4)");
      }
      if (!(scale >= 0.5 && scale <= 8)) return fail("'scale': must be in [0.5, 8]");
      if (!(min_ink >= 0 && max_ink <= 1 && min_ink < max_ink))
        return fail("'max_ink': need 0 <= min_ink < max_ink <= 1");
      return true;
    }
  };

  static OptionBinder<Options> Binder() {
    OptionBinder<Options> b;
    b.Add("alphabet", &Options::alphabet, "characters Tesseract may output")
        .Add("language", &Options::language, "Tesseract language")
        .Add("tessdata", &Options::tessdata, "Tesseract data directory (empty: default)")
        .Add("psm", &Options::psm, "Tesseract page segmentation mode")
        .Add("min_confidence", &Options::min_confidence, "least per-character confidence (0..100)")
        .Add("min_margin", &Options::min_margin, "least lead over the second-best orientation")
        .Add("max_flipped_confidence", &Options::max_flipped_confidence,
             "reject if the half-turned square reads with this confidence (100 = off)")
        .Add("inset_px", &Options::inset_px, "pixels trimmed off each side of the inner square before OCR")
        .Add("binarize", &Options::binarize, "Otsu-binarize the crop before OCR")
        .Add("scale", &Options::scale, "upscale factor before OCR")
        .Add("min_ink", &Options::min_ink, "least dark-pixel fraction inside the square")
        .Add("max_ink", &Options::max_ink, "most dark-pixel fraction inside the square")
        .Add("rectified_margin", &Options::rectified_margin, "rectified margin (px), as candidate_quads")
        .Add("rectified_inner", &Options::rectified_inner, "rectified square (px), as candidate_quads");
    return b;
  }

  explicit TesseractClassifier(const Options& o) : o_(o), api_(new tesseract::TessBaseAPI) {
    std::vector<std::string> vars = {"load_system_dawg", "load_freq_dawg",    "load_punc_dawg",
                                     "load_number_dawg", "load_unambig_dawg", "load_bigram_dawg"};
    std::vector<std::string> values(vars.size(), "0");
    const char* datapath = o_.tessdata.empty() ? nullptr : o_.tessdata.c_str();
    if (api_->Init(datapath, o_.language.c_str(), tesseract::OEM_LSTM_ONLY, nullptr, 0, &vars, &values,
                   false) != 0) {
      throw Error("cannot initialise Tesseract for language '" + o_.language +
                  "' (tessdata: " + (o_.tessdata.empty() ? std::string("default") : o_.tessdata) +
                  "); install tesseract-ocr-" + o_.language);
    }
    api_->SetPageSegMode(static_cast<tesseract::PageSegMode>(o_.psm));
    api_->SetVariable("tessedit_char_whitelist", o_.alphabet.c_str());
    api_->SetVariable("debug_file", "/dev/null");
  }
  ~TesseractClassifier() override { api_->End(); }

  std::vector<QuadResult> Classify(const QuadBatchView& batch) override {
    std::vector<QuadResult> out;
    const int size = o_.rectified_inner + 2 * o_.rectified_margin;
    if (batch.size != size) {
      throw Error("batch images are " + std::to_string(batch.size) + " px but options say " +
                  std::to_string(size) + " (rectified_inner + 2 * rectified_margin)");
    }
    const int m = o_.rectified_margin + o_.inset_px;
    const cv::Rect crop(m, m, size - 2 * m, size - 2 * m);
    const cv::Rect inner(o_.rectified_margin, o_.rectified_margin, o_.rectified_inner, o_.rectified_inner);
    for (int i = 0; i < batch.count; ++i) {
      if (!HasInk(batch.Image(i, 0)(inner))) continue;
      Read best, second;
      int best_o = -1;
      std::array<Read, 4> reads;
      for (int orient = 0; orient < 4; ++orient) {
        const Read r = ReadCode(batch.Image(i, orient)(crop));
        reads[orient] = r;
        if (r.code.empty()) continue;
        if (r.confidence > best.confidence) {
          second = best;
          best = r;
          best_o = orient;
        } else if (r.confidence > second.confidence) {
          second = r;
        }
      }
      if (best_o < 0 || best.confidence < o_.min_confidence) continue;
      if (best.confidence - second.confidence < o_.min_margin) continue;
      // Tesseract reads many upside-down pairs as other valid codes (VY as
      // AA, L1 as T1): if the half-turned square also reads, the upright
      // orientation is not trustworthy.
      const Read& flipped = reads[(best_o + 2) % 4];
      if (!flipped.code.empty() && flipped.confidence >= o_.max_flipped_confidence) continue;
      out.push_back({i, best_o, best.code, best.confidence / 100.0});
    }
    return out;
  }

 private:
  struct Read {
    std::string code;
    double confidence = -1;
  };

  bool HasInk(const cv::Mat& inner) const {
    cv::Mat bin;
    cv::threshold(inner, bin, 0, 255, cv::THRESH_BINARY_INV | cv::THRESH_OTSU);
    const double ink = cv::countNonZero(bin) / static_cast<double>(inner.total());
    return ink >= o_.min_ink && ink <= o_.max_ink;
  }

  Read ReadCode(const cv::Mat& crop) {
    cv::Mat img;
    if (o_.scale != 1.0) {
      cv::resize(crop, img, cv::Size(), o_.scale, o_.scale, cv::INTER_CUBIC);
    } else {
      img = crop.clone();
    }
    if (o_.binarize) cv::threshold(img, img, 0, 255, cv::THRESH_BINARY | cv::THRESH_OTSU);
    // Tesseract wants dark text on a light page with some white around it.
    cv::Mat page;
    const int pad = std::max(8, img.cols / 4);
    cv::copyMakeBorder(img, page, pad, pad, pad, pad, cv::BORDER_CONSTANT, cv::Scalar(255));
    api_->SetImage(page.data, page.cols, page.rows, 1, static_cast<int>(page.step[0]));
    Read r;
    if (api_->Recognize(nullptr) != 0) return r;
    std::unique_ptr<tesseract::ResultIterator> it(api_->GetIterator());
    if (!it) return r;
    std::string code;
    double conf = 100;
    do {
      std::unique_ptr<char[]> sym(it->GetUTF8Text(tesseract::RIL_SYMBOL));
      if (!sym) continue;
      const std::string s(sym.get());
      if (s.size() != 1 || o_.alphabet.find(s[0]) == std::string::npos) return r;
      code += s;
      conf = std::min(conf, static_cast<double>(it->Confidence(tesseract::RIL_SYMBOL)));
    } while (it->Next(tesseract::RIL_SYMBOL));
    if (code.size() != 2) return r;
    r.code = code;
    r.confidence = conf;
    return r;
  }

  Options o_;
  std::unique_ptr<tesseract::TessBaseAPI> api_;
};

}  // namespace
}  // namespace suitcap

SUITCAP_QUAD_CLASSIFIER_PLUGIN(suitcap::TesseractClassifier, "tesseract", "1.0.0",
                               "libtesseract OCR of the two-letter code in 4 orientations")
