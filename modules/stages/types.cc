#include "stages/types.h"

namespace suitcap {

const char* StageName(Stage stage) {
  switch (stage) {
    case Stage::kCornerDetector:
      return "corner_detector";
    case Stage::kQuadClassifier:
      return "quad_classifier";
    case Stage::kTriangulator:
      return "triangulator";
    case Stage::kInpainter:
      return "inpainter";
  }
  return "?";
}

bool StageFromName(const std::string& name, Stage* stage) {
  for (Stage s : {Stage::kCornerDetector, Stage::kQuadClassifier, Stage::kTriangulator, Stage::kInpainter}) {
    if (name == StageName(s)) {
      *stage = s;
      return true;
    }
  }
  return false;
}

}  // namespace suitcap
