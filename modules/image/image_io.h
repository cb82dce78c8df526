// Image input for the pipeline.
//
// Reads 8- and 16-bit PNG / PGM / TIFF (anything OpenCV's imgcodecs decodes),
// grey or colour, and single-channel Bayer raw frames (demosaiced with
// OpenCV). Every image becomes one 8-bit grey cv::Mat, which is what all
// corner detectors and quad classifiers receive.
#pragma once

#include <filesystem>
#include <opencv2/core.hpp>
#include <string>

namespace suitcap {

struct ImageReadOptions {
  // Bayer mosaic of raw frames: "none", "RGGB", "BGGR", "GRBG" or "GBRG"
  // (the colour of the top-left 2x2 block, row-major). Non-"none" requires a
  // single-channel image.
  std::string bayer = "none";

  bool Check(std::string* error) const;
};

// Loads `path` as an 8-bit grey image. 16-bit samples are scaled by 255/65535.
// Throws Error naming the file for a missing, undecodable or empty image, or a
// colour image declared as Bayer raw.
cv::Mat ReadGreyImage(const std::filesystem::path& path, const ImageReadOptions& options = {});

// Converts an already-decoded image (any depth of 8/16 bits, 1/3/4 channels,
// or a Bayer mosaic) to 8-bit grey. `source` names the image in errors.
cv::Mat ToGrey8(const cv::Mat& image, const ImageReadOptions& options, const std::string& source);

}  // namespace suitcap
