#include "labeling/labeling.h"

#include <algorithm>
#include <map>
#include <set>

#include "util/error.h"

namespace suitcap {

bool LabelingOptions::Check(std::string* error) const {
  if (!(min_confidence >= 0 && min_confidence <= 1)) {
    *error = "'min_confidence': must be in [0, 1]";
    return false;
  }
  return true;
}

OptionBinder<LabelingOptions> LabelingOptions::Binder() {
  OptionBinder<LabelingOptions> b;
  b.Add("min_confidence", &LabelingOptions::min_confidence,
        "least classifier confidence for a quad to label corners")
      .Add("require_two_quads", &LabelingOptions::require_two_quads,
           "keep only labels confirmed by both codes next to a corner");
  return b;
}

LabelingResult LabelCorners(const Suit& suit, const std::vector<std::array<int, 4>>& candidates,
                            const std::vector<QuadResult>& accepted, const LabelingOptions& options) {
  LabelingResult out;
  std::map<std::string, std::vector<AcceptedQuad>> by_code;
  for (const QuadResult& r : accepted) {
    SUITCAP_CHECK(r.candidate >= 0 && r.candidate < static_cast<int>(candidates.size()))
        << "quad result refers to candidate " << r.candidate;
    if (r.confidence < options.min_confidence) continue;
    if (suit.CodeIndex(r.code) < 0) {
      ++out.counts.unknown_code;
      continue;
    }
    AcceptedQuad q;
    q.code = r.code;
    q.confidence = r.confidence;
    q.candidate = r.candidate;
    for (int i = 0; i < 4; ++i) q.corners[i] = candidates[r.candidate][(r.orientation + i) % 4];
    by_code[r.code].push_back(q);
  }

  // detection -> ids claimed, id -> detections claiming, and support counts.
  std::map<int, std::set<int>> ids_of_detection;
  std::map<int, std::set<int>> detections_of_id;
  std::map<std::pair<int, int>, int> support;
  for (auto& [code, quads] : by_code) {
    if (quads.size() > 1) {
      out.counts.duplicate_code += static_cast<int>(quads.size());
      continue;
    }
    const AcceptedQuad& q = quads.front();
    for (int i = 0; i < 4; ++i) {
      const int id = suit.Label(code, i);
      ids_of_detection[q.corners[i]].insert(id);
      detections_of_id[id].insert(q.corners[i]);
      ++support[{q.corners[i], id}];
    }
    out.quads.push_back(q);
  }
  for (const auto& [det, ids] : ids_of_detection) {
    if (ids.size() > 1) {
      ++out.counts.conflicting_detection;
      continue;
    }
    const int id = *ids.begin();
    if (detections_of_id[id].size() > 1) continue;
    const int s = support[{det, id}];
    if (s >= 2) ++out.counts.confirmed;
    if (options.require_two_quads && s < 2) continue;
    out.labels.emplace_back(det, id);
  }
  for (const auto& [id, dets] : detections_of_id) {
    if (dets.size() > 1) ++out.counts.conflicting_id;
  }
  std::sort(out.labels.begin(), out.labels.end());
  std::sort(out.quads.begin(), out.quads.end(),
            [](const AcceptedQuad& a, const AcceptedQuad& b) { return a.candidate < b.candidate; });
  return out;
}

}  // namespace suitcap
