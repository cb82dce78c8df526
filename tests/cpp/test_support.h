// Shared by the cross-module suites: the rendered test capture and its truth.
#pragma once

#include <Eigen/Core>
#include <filesystem>
#include <map>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "camera/camera.h"
#include "plugin/plugin_registry.h"
#include "suit/suit.h"

namespace suitcap::testing {

std::filesystem::path CaptureDir();
std::filesystem::path PluginDir();
std::filesystem::path BrokenPluginDir();
std::filesystem::path SourceDir();

// One image's truth (truth/images/<cam>/<frame>.json).
struct ImageTruth {
  struct TruthCorner {
    int id;
    Eigen::Vector2d xy;
    bool visible;
  };
  struct TruthSquare {
    std::string code;
    std::array<int, 4> corners;
    bool fully_visible;
  };
  std::vector<TruthCorner> corners;
  std::vector<TruthSquare> squares;
};
ImageTruth ReadImageTruth(const std::string& camera, int frame);
// truth/frames/<frame>.json: id -> xyz (mm).
std::map<int, Eigen::Vector3d> ReadFrameTruth(int frame);
cv::Mat ReadCaptureImage(const std::string& camera, int frame);
Rig CaptureRig();
Suit CaptureSuit();
PluginRegistry BuiltPlugins();

}  // namespace suitcap::testing
