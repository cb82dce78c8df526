// Unit tests of image input: every supported file format becomes the
// expected 8-bit grey image, Bayer patterns are demosaiced with the right
// OpenCV code, and bad files give errors naming the file.
#include "image/image_io.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <string>

#include "util/error.h"
#include "util/testing.h"

namespace suitcap {
namespace {

namespace fs = std::filesystem;
using suitcap::testing::Contains;
using suitcap::testing::ErrorOf;

class ImageIoTest : public testing::ScratchDirTest {
 protected:
  fs::path Write(const std::string& name, const cv::Mat& img) {
    const fs::path p = dir() / name;
    EXPECT_TRUE(cv::imwrite(p.string(), img)) << p;
    return p;
  }
};

// A seeded 8-bit grey test image with gradients and noise (every level used).
cv::Mat GreyPattern(int w = 64, int h = 48, unsigned seed = 1) {
  cv::Mat g(h, w, CV_8UC1);
  std::mt19937 rng(seed);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) g.at<uint8_t>(y, x) = static_cast<uint8_t>((x * 4 + y * 3 + rng() % 7) % 256);
  g.at<uint8_t>(0, 0) = 0;
  g.at<uint8_t>(0, 1) = 255;
  return g;
}

int MaxAbsDiff(const cv::Mat& a, const cv::Mat& b) {
  double m = 0;
  cv::minMaxLoc(cv::abs(a - b) + cv::abs(b - a), nullptr, &m);
  return static_cast<int>(m);
}

TEST_F(ImageIoTest, Png8IsReadUnchanged) {
  const cv::Mat g = GreyPattern();
  const cv::Mat out = ReadGreyImage(Write("g8.png", g));
  ASSERT_EQ(out.type(), CV_8UC1);
  ASSERT_EQ(out.size(), g.size());
  EXPECT_EQ(cv::countNonZero(out != g), 0);
  EXPECT_TRUE(out.isContinuous());
}

TEST_F(ImageIoTest, Pgm8IsReadUnchanged) {
  const cv::Mat g = GreyPattern(33, 17, 2);
  const cv::Mat out = ReadGreyImage(Write("g8.pgm", g));
  ASSERT_EQ(out.type(), CV_8UC1);
  EXPECT_EQ(cv::countNonZero(out != g), 0);
}

// 16-bit files: grey level x 257 (docs/capture-format.md) must come back as
// exactly the 8-bit level; other values are scaled by 255/65535 and rounded.
TEST_F(ImageIoTest, Png16AndTiff16ScaleTo8Bit) {
  const cv::Mat g = GreyPattern(40, 30, 3);
  cv::Mat g16;
  g.convertTo(g16, CV_16U, 257.0);
  for (const char* name : {"g16.png", "g16.tiff"}) {
    const cv::Mat out = ReadGreyImage(Write(name, g16));
    ASSERT_EQ(out.type(), CV_8UC1) << name;
    EXPECT_EQ(cv::countNonZero(out != g), 0) << name;
  }
  cv::Mat odd(2, 3, CV_16UC1);
  odd.at<uint16_t>(0, 0) = 0;
  odd.at<uint16_t>(0, 1) = 65535;
  odd.at<uint16_t>(0, 2) = 1000;   // 3.89 -> 4
  odd.at<uint16_t>(1, 0) = 128;    // 0.498 -> 0
  odd.at<uint16_t>(1, 1) = 129;    // 0.502 -> 1
  odd.at<uint16_t>(1, 2) = 32768;  // 127.5 -> 128 (rounding of .5 + eps)
  const cv::Mat out = ReadGreyImage(Write("odd16.png", odd));
  EXPECT_EQ(out.at<uint8_t>(0, 0), 0);
  EXPECT_EQ(out.at<uint8_t>(0, 1), 255);
  EXPECT_EQ(out.at<uint8_t>(0, 2), 4);
  EXPECT_EQ(out.at<uint8_t>(1, 0), 0);
  EXPECT_EQ(out.at<uint8_t>(1, 1), 1);
  EXPECT_EQ(out.at<uint8_t>(1, 2), 128);
}

TEST_F(ImageIoTest, ColourPngIsConvertedToGrey) {
  cv::Mat colour(24, 32, CV_8UC3);
  cv::randu(colour, 0, 256);
  cv::Mat expected;
  cv::cvtColor(colour, expected, cv::COLOR_BGR2GRAY);
  const cv::Mat out = ReadGreyImage(Write("c.png", colour));
  ASSERT_EQ(out.type(), CV_8UC1);
  EXPECT_EQ(MaxAbsDiff(out, expected), 0);
  // Pure colours use the BT.601 weights (B, G, R) = (0.114, 0.587, 0.299):
  // a swapped channel order would read 29 as 76 and vice versa.
  cv::Mat pure(1, 3, CV_8UC3);
  pure.at<cv::Vec3b>(0, 0) = {255, 0, 0};  // blue
  pure.at<cv::Vec3b>(0, 1) = {0, 255, 0};  // green
  pure.at<cv::Vec3b>(0, 2) = {0, 0, 255};  // red
  const cv::Mat p = ReadGreyImage(Write("pure.png", pure));
  EXPECT_NEAR(p.at<uint8_t>(0, 0), 29, 1);
  EXPECT_NEAR(p.at<uint8_t>(0, 1), 150, 1);
  EXPECT_NEAR(p.at<uint8_t>(0, 2), 76, 1);

  cv::Mat bgra(24, 32, CV_8UC4);
  cv::randu(bgra, 0, 256);
  cv::Mat expected4;
  cv::cvtColor(bgra, expected4, cv::COLOR_BGRA2GRAY);
  EXPECT_EQ(MaxAbsDiff(ReadGreyImage(Write("c4.png", bgra)), expected4), 0);
}

TEST_F(ImageIoTest, MissingFileNamesPath) {
  const fs::path p = dir() / "nope.png";
  const std::string m = ErrorOf([&] { ReadGreyImage(p); });
  EXPECT_TRUE(Contains(m, p.string()));
  EXPECT_TRUE(Contains(m, "not found"));
}

TEST_F(ImageIoTest, CorruptFileNamesPath) {
  const fs::path p = dir() / "corrupt.png";
  {
    std::mt19937 rng(42);
    std::ofstream f(p, std::ios::binary);
    for (int i = 0; i < 4096; ++i) f.put(static_cast<char>(rng() & 0xff));
  }
  const std::string m = ErrorOf([&] { ReadGreyImage(p); });
  EXPECT_TRUE(Contains(m, p.string()));
  EXPECT_TRUE(Contains(m, "cannot decode"));

  const fs::path empty = dir() / "empty.png";
  std::ofstream(empty, std::ios::binary).close();
  EXPECT_TRUE(Contains(ErrorOf([&] { ReadGreyImage(empty); }), empty.string()));
}

TEST(ToGrey8, RejectsUnsupportedInputsNamingSource) {
  EXPECT_TRUE(Contains(ErrorOf([] { ToGrey8(cv::Mat(), {}, "src.png"); }), "src.png: empty image"));
  EXPECT_TRUE(Contains(ErrorOf([] { ToGrey8(cv::Mat(4, 4, CV_32FC1, 0.5f), {}, "f.tiff"); }),
                       "f.tiff: unsupported sample type"));
  EXPECT_TRUE(Contains(ErrorOf([] { ToGrey8(cv::Mat(4, 4, CV_8UC2, cv::Scalar(1, 2)), {}, "two.png"); }),
                       "two.png: unsupported channel count 2"));
}

TEST(ImageReadOptions, CheckAcceptsOnlyKnownPatterns) {
  std::string error;
  for (const char* ok : {"none", "RGGB", "BGGR", "GRBG", "GBRG"}) {
    ImageReadOptions o;
    o.bayer = ok;
    EXPECT_TRUE(o.Check(&error)) << ok << ": " << error;
  }
  for (const char* bad : {"XYZ", "rggb", "", "RGBG"}) {
    ImageReadOptions o;
    o.bayer = bad;
    error.clear();
    EXPECT_FALSE(o.Check(&error)) << bad;
    EXPECT_TRUE(Contains(error, "'bayer'"));
    EXPECT_TRUE(Contains(error, "got '" + std::string(bad) + "'"));
  }
}

// ---------------------------------------------------------------------------
// Bayer

// A colour (BGR) image of flat regions with strongly different R, G and B,
// so that any wrong placement of the colour filters changes the grey level
// by far more than demosaicing error on flat areas (which is ~0).
cv::Mat ColourRegions(int w, int h) {
  const cv::Vec3b colours[] = {
      {200, 40, 20},    // blue-ish
      {30, 180, 60},    // green-ish
      {20, 60, 220},    // red-ish
      {240, 240, 30},   // cyan
      {90, 10, 250},    // red-magenta
      {128, 128, 128},  // grey
  };
  cv::Mat img(h, w, CV_8UC3);
  const int cols = 3, rows = 2;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) img.at<cv::Vec3b>(y, x) = colours[(y * rows / h) * cols + x * cols / w];
  return img;
}

// Channel (0 B, 1 G, 2 R) sampled at (x, y) by a pattern named by the colours
// of the top-left 2x2 tile read row-major: pattern[2 * (y % 2) + x % 2].
int FilterChannel(const std::string& pattern, int x, int y) {
  const char c = pattern[2 * (y % 2) + (x % 2)];
  return c == 'B' ? 0 : c == 'G' ? 1 : 2;
}

cv::Mat Mosaic(const cv::Mat& bgr, const std::string& pattern) {
  cv::Mat raw(bgr.size(), CV_8UC1);
  for (int y = 0; y < bgr.rows; ++y)
    for (int x = 0; x < bgr.cols; ++x)
      raw.at<uint8_t>(y, x) = bgr.at<cv::Vec3b>(y, x)[FilterChannel(pattern, x, y)];
  return raw;
}

// Largest |grey - expected| over pixels at least `margin` px from any region
// border and from the image border (demosaicing blurs across borders).
int MaxInteriorError(const cv::Mat& grey, const cv::Mat& expected, int w, int h, int margin) {
  int worst = 0;
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const bool near_border = x < margin || y < margin || x >= w - margin || y >= h - margin ||
                               std::abs(y - h / 2) < margin || std::abs(x - w / 3) < margin ||
                               std::abs(x - 2 * w / 3) < margin;
      if (near_border) continue;
      worst = std::max(worst, std::abs(grey.at<uint8_t>(y, x) - expected.at<uint8_t>(y, x)));
    }
  }
  return worst;
}

TEST(Bayer, MosaicHelperFollowsTheDocumentedLayout) {
  // RGGB: (x0,y0)=R, (x1,y0)=G, (x0,y1)=G, (x1,y1)=B (docs/capture-format.md).
  EXPECT_EQ(FilterChannel("RGGB", 0, 0), 2);
  EXPECT_EQ(FilterChannel("RGGB", 1, 0), 1);
  EXPECT_EQ(FilterChannel("RGGB", 0, 1), 1);
  EXPECT_EQ(FilterChannel("RGGB", 1, 1), 0);
  EXPECT_EQ(FilterChannel("RGGB", 2, 2), 2);
  EXPECT_EQ(FilterChannel("GBRG", 1, 0), 0);
  EXPECT_EQ(FilterChannel("GBRG", 0, 1), 2);
}

TEST_F(ImageIoTest, BayerPatternsDemosaicToTheColourImagesGrey) {
  const int w = 96, h = 64;
  const cv::Mat colour = ColourRegions(w, h);
  cv::Mat expected;
  cv::cvtColor(colour, expected, cv::COLOR_BGR2GRAY);
  for (const std::string pattern : {"RGGB", "BGGR", "GRBG", "GBRG"}) {
    const cv::Mat raw = Mosaic(colour, pattern);
    ImageReadOptions opts;
    opts.bayer = pattern;
    for (const bool sixteen : {false, true}) {
      cv::Mat file_img = raw;
      if (sixteen) raw.convertTo(file_img, CV_16U, 257.0);
      const cv::Mat grey = ReadGreyImage(Write(pattern + (sixteen ? "-16.png" : "-8.png"), file_img), opts);
      ASSERT_EQ(grey.type(), CV_8UC1);
      ASSERT_EQ(grey.size(), colour.size());
      // 3 grey levels: rounding in OpenCV's fixed-point demosaic and grey
      // weights. A wrong pattern (R/B swapped or G on the wrong diagonal)
      // is off by > 30 levels in at least one of these regions.
      EXPECT_LE(MaxInteriorError(grey, expected, w, h, 4), 3) << pattern << (sixteen ? " 16-bit" : " 8-bit");
    }
    // The other patterns read the same mosaic must be clearly wrong, or this
    // test could not tell the codes apart.
    for (const std::string other : {"RGGB", "BGGR", "GRBG", "GBRG"}) {
      if (other == pattern) continue;
      ImageReadOptions wrong;
      wrong.bayer = other;
      EXPECT_GT(MaxInteriorError(ToGrey8(raw, wrong, "raw"), expected, w, h, 4), 20)
          << pattern << " read as " << other;
    }
  }
}

TEST_F(ImageIoTest, BayerOnColourImageIsAnError) {
  const fs::path p = Write("colour.png", ColourRegions(32, 16));
  ImageReadOptions opts;
  opts.bayer = "RGGB";
  const std::string m = ErrorOf([&] { ReadGreyImage(p, opts); });
  EXPECT_TRUE(Contains(m, p.string()));
  EXPECT_TRUE(Contains(m, "image.bayer"));
  EXPECT_TRUE(Contains(m, "3 channels"));
}

}  // namespace
}  // namespace suitcap
