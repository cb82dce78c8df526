#include "image/image_io.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "util/error.h"

namespace suitcap {
namespace {

// Maps our Bayer names (colour of the top-left 2x2 block) to OpenCV codes.
// OpenCV names its Bayer codes by the second row's 2nd and 3rd pixels, so
// e.g. an RGGB sensor is COLOR_BayerBG2BGR (see OpenCV's demosaicing docs).
int BayerCode(const std::string& pattern) {
  if (pattern == "RGGB") return cv::COLOR_BayerBG2GRAY;
  if (pattern == "BGGR") return cv::COLOR_BayerRG2GRAY;
  if (pattern == "GRBG") return cv::COLOR_BayerGB2GRAY;
  if (pattern == "GBRG") return cv::COLOR_BayerGR2GRAY;
  return -1;
}

}  // namespace

bool ImageReadOptions::Check(std::string* error) const {
  if (bayer == "none" || BayerCode(bayer) >= 0) return true;
  *error = "'bayer': expected none, RGGB, BGGR, GRBG or GBRG, got '" + bayer + "'";
  return false;
}

cv::Mat ToGrey8(const cv::Mat& image, const ImageReadOptions& options, const std::string& source) {
  if (image.empty()) ThrowInputError(source, "", "empty image");
  if (image.depth() != CV_8U && image.depth() != CV_16U) {
    ThrowInputError(source, "", "unsupported sample type (expected 8- or 16-bit integers)");
  }
  cv::Mat grey;
  if (options.bayer != "none") {
    if (image.channels() != 1) {
      ThrowInputError(source, "image.bayer",
                      "Bayer demosaic requested but the image has " + std::to_string(image.channels()) +
                          " channels (expected a raw mosaic)");
    }
    cv::demosaicing(image, grey, BayerCode(options.bayer));
  } else if (image.channels() == 1) {
    grey = image;
  } else if (image.channels() == 3) {
    cv::cvtColor(image, grey, cv::COLOR_BGR2GRAY);
  } else if (image.channels() == 4) {
    cv::cvtColor(image, grey, cv::COLOR_BGRA2GRAY);
  } else {
    ThrowInputError(source, "", "unsupported channel count " + std::to_string(image.channels()));
  }
  if (grey.depth() == CV_16U) {
    cv::Mat out;
    grey.convertTo(out, CV_8U, 255.0 / 65535.0);
    return out;
  }
  return grey.isContinuous() ? grey : grey.clone();
}

cv::Mat ReadGreyImage(const std::filesystem::path& path, const ImageReadOptions& options) {
  if (!std::filesystem::exists(path)) ThrowInputError(path.string(), "", "image not found");
  cv::Mat raw = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  if (raw.empty()) {
    ThrowInputError(path.string(), "", "cannot decode image (corrupt or unsupported format)");
  }
  return ToGrey8(raw, options, path.string());
}

}  // namespace suitcap
