#include "pipeline/capture.h"

#include <algorithm>
#include <regex>
#include <set>

#include "util/error.h"

namespace suitcap {
namespace {

std::string ReplaceAll(std::string s, const std::string& from, const std::string& to) {
  for (size_t pos = 0; (pos = s.find(from, pos)) != std::string::npos; pos += to.size()) {
    s.replace(pos, from.size(), to);
  }
  return s;
}

std::string RegexEscape(const std::string& s) {
  static const std::regex special(R"([.^$|()\[\]{}*+?\\])");
  return std::regex_replace(s, special, R"(\$&)");
}

}  // namespace

Capture Capture::Open(const std::filesystem::path& rig_dir, const std::filesystem::path& suit_file,
                      const std::string& pattern, bool allow_missing) {
  Capture c;
  c.rig_ = Rig::FromDirectory(rig_dir);
  c.suit_ = Suit::FromFile(suit_file);
  c.pattern_ = pattern;
  if (pattern.find("{frame}") == std::string::npos) {
    ThrowInputError("--images", pattern, "pattern must contain {frame}");
  }
  if (pattern.find("{camera}") == std::string::npos && c.rig_.size() > 1) {
    ThrowInputError("--images", pattern, "pattern must contain {camera} for a rig of several cameras");
  }
  std::set<int> all_frames;
  c.images_.resize(c.rig_.size());
  for (size_t k = 0; k < c.rig_.size(); ++k) {
    const std::filesystem::path p(ReplaceAll(pattern, "{camera}", c.rig_[k].name()));
    const std::string file_pattern = p.filename().string();
    if (p.parent_path().string().find("{frame}") != std::string::npos) {
      ThrowInputError("--images", pattern, "{frame} may only appear in the file name");
    }
    const size_t at = file_pattern.find("{frame}");
    const std::regex re(RegexEscape(file_pattern.substr(0, at)) + "([0-9]+)" +
                        RegexEscape(file_pattern.substr(at + 7)));
    const std::filesystem::path dir = p.parent_path().empty() ? "." : p.parent_path();
    if (!std::filesystem::is_directory(dir)) {
      ThrowInputError(dir.string(), "", "image directory of camera " + c.rig_[k].name() + " not found");
    }
    for (const auto& e : std::filesystem::directory_iterator(dir)) {
      std::smatch m;
      const std::string fn = e.path().filename().string();
      if (!std::regex_match(fn, m, re)) continue;
      const int frame = std::stoi(m[1].str());
      if (c.images_[k].count(frame)) {
        ThrowInputError(e.path().string(), "",
                        "frame " + std::to_string(frame) + " of camera " + c.rig_[k].name() +
                            " matches two files (" + c.images_[k][frame].string() + ")");
      }
      c.images_[k][frame] = e.path();
      all_frames.insert(frame);
    }
  }
  if (all_frames.empty()) ThrowInputError("--images", pattern, "no image matches the pattern");
  c.frames_.assign(all_frames.begin(), all_frames.end());
  if (!allow_missing) {
    for (size_t k = 0; k < c.rig_.size(); ++k) {
      for (int f : c.frames_) {
        if (!c.images_[k].count(f)) {
          std::string expected = ReplaceAll(pattern, "{camera}", c.rig_[k].name());
          char num[32];
          std::snprintf(num, sizeof(num), "%06d", f);
          expected = ReplaceAll(expected, "{frame}", num);
          ThrowInputError(expected, "",
                          "missing image: camera " + c.rig_[k].name() + " has no frame " + std::to_string(f) +
                              " (pass --allow-missing-images to skip it)");
        }
      }
    }
  }
  return c;
}

std::filesystem::path Capture::ImagePath(int camera, int frame) const {
  const auto& m = images_.at(camera);
  auto it = m.find(frame);
  return it == m.end() ? std::filesystem::path() : it->second;
}

}  // namespace suitcap
