// A capture on disk: the rig (one mrcal .cameramodel per camera), the suit
// definition and the image files of cameras x frames.
//
// Image name pattern: a path containing `{camera}` (replaced by each camera's
// name, the .cameramodel file stem) and `{frame}` in the file name (matching
// a decimal frame number, any zero padding), e.g.
//   captures/run1/images/{camera}/{frame}.png
//   captures/run1/{camera}_{frame}.tiff
// Frames are the union of frame numbers found over all cameras.
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "camera/camera.h"
#include "suit/suit.h"

namespace suitcap {

class Capture {
 public:
  // Loads the rig and suit and scans for images. A frame that one camera
  // lacks is an error naming the missing file unless `allow_missing_images`.
  // Throws Error naming the file for every other problem.
  static Capture Open(const std::filesystem::path& rig_dir, const std::filesystem::path& suit_file,
                      const std::string& image_pattern, bool allow_missing_images = false);

  const Rig& rig() const { return rig_; }
  const Suit& suit() const { return suit_; }
  const std::vector<int>& frames() const { return frames_; }
  const std::string& image_pattern() const { return pattern_; }
  // The image of (camera, frame), or "" if missing (allowed).
  std::filesystem::path ImagePath(int camera, int frame) const;

 private:
  Rig rig_;
  Suit suit_;
  std::string pattern_;
  std::vector<int> frames_;
  std::vector<std::map<int, std::filesystem::path>> images_;  // per camera
};

}  // namespace suitcap
