#include "test_support.h"

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "util/atomic_file.h"

namespace suitcap::testing {

std::filesystem::path CaptureDir() { return SUITCAP_TEST_CAPTURE; }
std::filesystem::path PluginDir() { return SUITCAP_TEST_PLUGIN_DIR; }
std::filesystem::path BrokenPluginDir() { return SUITCAP_TEST_BROKEN_PLUGIN_DIR; }
std::filesystem::path SourceDir() { return SUITCAP_SOURCE_DIR; }

static std::string FrameName(int frame) {
  char buf[16];
  std::snprintf(buf, sizeof(buf), "%06d", frame);
  return buf;
}

ImageTruth ReadImageTruth(const std::string& camera, int frame) {
  const auto j = nlohmann::json::parse(
      ReadFile(CaptureDir() / "truth" / "images" / camera / (FrameName(frame) + ".json")));
  ImageTruth t;
  for (const auto& c : j.at("corners")) {
    t.corners.push_back(
        {c.at("id").get<int>(), Eigen::Vector2d(c.at("xy")[0], c.at("xy")[1]), c.at("visible").get<bool>()});
  }
  for (const auto& s : j.at("squares")) {
    t.squares.push_back({s.at("code").get<std::string>(), s.at("corners").get<std::array<int, 4>>(),
                         s.at("fully_visible").get<bool>()});
  }
  return t;
}

std::map<int, Eigen::Vector3d> ReadFrameTruth(int frame) {
  const auto j =
      nlohmann::json::parse(ReadFile(CaptureDir() / "truth" / "frames" / (FrameName(frame) + ".json")));
  std::map<int, Eigen::Vector3d> out;
  for (const auto& c : j.at("corners")) {
    out[c.at("id").get<int>()] = Eigen::Vector3d(c.at("xyz_mm")[0], c.at("xyz_mm")[1], c.at("xyz_mm")[2]);
  }
  return out;
}

cv::Mat ReadCaptureImage(const std::string& camera, int frame) {
  return cv::imread((CaptureDir() / "images" / camera / (FrameName(frame) + ".png")).string(),
                    cv::IMREAD_GRAYSCALE);
}

Rig CaptureRig() { return Rig::FromDirectory(CaptureDir() / "rig"); }
Suit CaptureSuit() { return Suit::FromFile(CaptureDir() / "suit.json"); }
PluginRegistry BuiltPlugins() { return PluginRegistry({PluginDir()}); }

}  // namespace suitcap::testing
