#include "labeling/labeling.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <map>
#include <opencv2/imgproc.hpp>
#include <set>

#include "util/error.h"

namespace suitcap {

bool LabelingOptions::Check(std::string* error) const {
  if (!(min_confidence >= 0 && min_confidence <= 1)) {
    *error = "'min_confidence': must be in [0, 1]";
    return false;
  }
  if (!(seed_confidence >= 0 && seed_confidence <= 1)) {
    *error = "'seed_confidence': must be in [0, 1]";
    return false;
  }
  if (!(solo_confidence >= 0 && solo_confidence <= 1)) {
    *error = "'solo_confidence': must be in [0, 1]";
    return false;
  }
  if (min_support < 1 || min_support > 4) {
    *error = "'min_support': must be in [1, 4]";
    return false;
  }
  if (!(max_skew >= 0)) {
    *error = "'max_skew': must be >= 0 (0: off)";
    return false;
  }
  if (!(complete_tolerance >= 0 && complete_tolerance < 0.5)) {
    *error = "'complete_tolerance': must be in [0, 0.5) (0: off)";
    return false;
  }
  if (!(complete_isolation >= complete_tolerance && complete_isolation <= 1)) {
    *error = "'complete_isolation': must be in [complete_tolerance, 1]";
    return false;
  }
  if (!(complete_min_score >= 0 && complete_min_score <= 1)) {
    *error = "'complete_min_score': must be in [0, 1]";
    return false;
  }
  if (!(min_symmetry >= -1 && min_symmetry <= 1)) {
    *error = "'min_symmetry': must be in [-1, 1] (-1: off)";
    return false;
  }
  if (!(max_axis_deg >= 0 && max_axis_deg <= 90)) {
    *error = "'max_axis_deg': must be in [0, 90] (0: off)";
    return false;
  }
  return true;
}

OptionBinder<LabelingOptions> LabelingOptions::Binder() {
  OptionBinder<LabelingOptions> b;
  b.Add("min_confidence", &LabelingOptions::min_confidence,
        "least classifier confidence for a quad to be considered at all")
      .Add("seed_confidence", &LabelingOptions::seed_confidence,
           "reads below this label only when a labeled neighbour confirms them (0: all reads label)")
      .Add("solo_confidence", &LabelingOptions::solo_confidence,
           "seeds below this confidence must agree with another read at a shared corner (0: off)")
      .Add("infer_unread", &LabelingOptions::infer_unread,
           "label valid squares the classifier could not read from their labeled corners")
      .Add("min_support", &LabelingOptions::min_support,
           "labeled corners that must agree on an unread square's code and orientation (1-4; with one, "
           "the classifier's orientation must agree up to a half turn)")
      .Add("require_two_quads", &LabelingOptions::require_two_quads,
           "keep only labels confirmed by both codes next to a corner")
      .Add("max_skew", &LabelingOptions::max_skew,
           "drop the labels a quad alone gave when |c0 + c2 - c1 - c3| exceeds this part of its mean side "
           "(0: off)")
      .Add("complete_tolerance", &LabelingOptions::complete_tolerance,
           "label the fourth corner of a square (white or black) whose other three are labeled: the "
           "detection within this part of the side of c_prev + c_next - c_opposite (0: off)")
      .Add("complete_isolation", &LabelingOptions::complete_isolation,
           "... and the only detection within this part of the side")
      .Add("complete_min_score", &LabelingOptions::complete_min_score, "... and scoring at least this")
      .Add("min_symmetry", &LabelingOptions::min_symmetry,
           "drop the labels one quad alone (or square completion) gave where the image is less point "
           "symmetric about the corner than this (the correlation of rings around it with their half turn; "
           "-1: off)")
      .Add("max_axis_deg", &LabelingOptions::max_axis_deg,
           "drop a label where every labeling quad through its detection turns more than this from the "
           "image's white diagonal there (degrees; 0: off)")
      .Add("infer_unknown_codes", &LabelingOptions::infer_unknown_codes,
           "with infer_unread, treat a read whose code the suit does not have as an unread square (false: "
           "drop it)");
  return b;
}

const char* QuadSourceName(QuadSource s) {
  switch (s) {
    case QuadSource::kRead:
      return "read";
    case QuadSource::kConfirmed:
      return "confirmed";
    case QuadSource::kInferred:
      return "inferred";
  }
  return "?";
}

namespace {

// A quad waiting for the topology: a weak read (code known) or an unread square.
// A read the labels contradict may still be a valid square that RecogNet
// misread: it goes on as an unread one.
struct Pending {
  Pending(const QuadResult* r, bool is_read) : result(r), read(is_read), was_read(is_read) {}
  const QuadResult* result;
  bool read;  // still tried as a read (false: as an unread square)
  bool alive = true;
  bool taken = false;
  bool was_read;
};

struct Proposal {
  size_t pending;
  AcceptedQuad quad;
  std::array<int, 4> ids;
  bool single_corner = false;  // an unread square named by one labeled corner
};

// Square completion (LabelingOptions::complete_tolerance): (detection, id) for the fourth corners of
// squares with three labeled corners. Conflicting detections and ids and the detections of skewed quads
// take no part.
std::vector<std::pair<int, int>> CompleteSquares(const Suit& suit, const std::vector<Corner>& corners,
                                                 const std::vector<std::pair<int, int>>& labels,
                                                 const LabelingOptions& options, const std::set<int>& blocked,
                                                 const std::set<int>& blocked_ids,
                                                 const std::set<int>& skewed,
                                                 std::map<int, double>* side_of) {
  std::map<int, int> det_of, id_of;
  for (const auto& [det, id] : labels) {
    det_of[id] = det;
    id_of[det] = id;
  }
  std::map<int, std::set<int>> ids_proposed;   // detection -> ids
  std::map<int, std::set<int>> dets_proposed;  // id -> detections
  std::map<int, double> proposed_side;         // detection -> side of the square proposing it
  for (const std::array<CornerId, 4>& sq : suit.squares()) {
    int missing = -1, known = 0;
    std::array<int, 4> det{};
    for (int i = 0; i < 4; ++i) {
      const auto it = det_of.find(sq[i]);
      if (it == det_of.end()) {
        missing = i;
      } else {
        det[i] = it->second;
        ++known;
      }
    }
    if (known != 3 || blocked_ids.count(sq[missing])) continue;
    const Corner& prev = corners[det[(missing + 3) % 4]];
    const Corner& opposite = corners[det[(missing + 2) % 4]];
    const Corner& next = corners[det[(missing + 1) % 4]];
    const double px = prev.x + next.x - opposite.x, py = prev.y + next.y - opposite.y;
    const double side = (std::hypot(prev.x - opposite.x, prev.y - opposite.y) +
                         std::hypot(next.x - opposite.x, next.y - opposite.y)) /
                        2;
    if (!(side > 0)) continue;
    // The nearest detection and whether another lies within the isolation radius.
    int nearest = -1, within = 0;
    double best = INFINITY;
    const double r_iso = options.complete_isolation * side;
    for (size_t k = 0; k < corners.size(); ++k) {
      const double d = std::hypot(corners[k].x - px, corners[k].y - py);
      if (d <= r_iso) ++within;
      if (d < best) {
        best = d;
        nearest = static_cast<int>(k);
      }
    }
    if (nearest < 0 || within != 1 || best > options.complete_tolerance * side) continue;
    if (id_of.count(nearest) || blocked.count(nearest) || skewed.count(nearest)) continue;
    if (corners[nearest].score < options.complete_min_score) continue;
    ids_proposed[nearest].insert(sq[missing]);
    dets_proposed[sq[missing]].insert(nearest);
    proposed_side.emplace(nearest, side);  // the first square's, when two propose the same
  }
  std::vector<std::pair<int, int>> out;
  for (const auto& [det, ids] : ids_proposed) {
    if (ids.size() != 1) continue;
    const int id = *ids.begin();
    if (dets_proposed[id].size() != 1) continue;
    out.emplace_back(det, id);
    (*side_of)[det] = proposed_side.at(det);
  }
  return out;
}

double MeanSide(const std::vector<Corner>& corners, const std::array<int, 4>& q) {
  double side = 0;
  for (int i = 0; i < 4; ++i) {
    const Corner& a = corners[q[i]];
    const Corner& b = corners[q[(i + 1) % 4]];
    side += std::hypot(a.x - b.x, a.y - b.y) / 4;
  }
  return side;
}

}  // namespace

double QuadSkew(const std::vector<Corner>& corners, const std::array<int, 4>& q) {
  const double side = MeanSide(corners, q);
  const double dx = corners[q[0]].x + corners[q[2]].x - corners[q[1]].x - corners[q[3]].x;
  const double dy = corners[q[0]].y + corners[q[2]].y - corners[q[1]].y - corners[q[3]].y;
  return side > 0 ? std::hypot(dx, dy) / side : INFINITY;
}

LabelingResult LabelCorners(const Suit& suit, const std::vector<std::array<int, 4>>& candidates,
                            const std::vector<QuadResult>& accepted, const LabelingOptions& options,
                            const std::vector<Corner>& corners) {
  LabelingResult out;
  const bool check_skew = options.max_skew > 0 && !corners.empty();
  if (check_skew || (options.complete_tolerance > 0 && !corners.empty())) {
    for (const auto& c : candidates)
      for (int d : c)
        SUITCAP_CHECK(d >= 0 && d < static_cast<int>(corners.size()))
            << "candidate refers to detection " << d;
  }
  std::map<std::string, std::vector<AcceptedQuad>> by_code;
  std::vector<Pending> pending;
  auto corners_of = [&](int candidate, int orientation) {
    std::array<int, 4> c;
    for (int i = 0; i < 4; ++i) c[i] = candidates[candidate][(orientation + i) % 4];
    return c;
  };
  for (const QuadResult& r : accepted) {
    SUITCAP_CHECK(r.candidate >= 0 && r.candidate < static_cast<int>(candidates.size()))
        << "quad result refers to candidate " << r.candidate;
  }
  // Detection -> (code, id) of every read that would label it, for the seeds'
  // agreement check.
  std::map<int, std::vector<std::pair<std::string, int>>> reads_at;
  if (options.solo_confidence > 0) {
    for (const QuadResult& r : accepted) {
      if (r.code.empty() || r.confidence < options.min_confidence || suit.CodeIndex(r.code) < 0) continue;
      const std::array<int, 4> dets = corners_of(r.candidate, r.orientation);
      for (int i = 0; i < 4; ++i) reads_at[dets[i]].emplace_back(r.code, suit.Label(r.code, i));
    }
  }
  auto agrees_with_another_read = [&](const std::string& code, const std::array<int, 4>& dets) {
    for (int i = 0; i < 4; ++i) {
      const auto at = reads_at.find(dets[i]);
      if (at == reads_at.end()) continue;
      const int id = suit.Label(code, i);
      for (const auto& [other, other_id] : at->second)
        if (other != code && other_id == id) return true;
    }
    return false;
  };
  for (const QuadResult& r : accepted) {
    if (r.confidence < options.min_confidence) continue;
    if (r.code.empty()) {
      if (options.infer_unread) pending.emplace_back(&r, false);
      continue;
    }
    if (suit.CodeIndex(r.code) < 0) {
      ++out.counts.unknown_code;
      if (options.infer_unread && options.infer_unknown_codes) pending.emplace_back(&r, false);
      continue;
    }
    if (r.confidence < options.seed_confidence) {
      pending.emplace_back(&r, true);
      continue;
    }
    AcceptedQuad q;
    q.code = r.code;
    q.confidence = r.confidence;
    q.candidate = r.candidate;
    q.corners = corners_of(r.candidate, r.orientation);
    if (r.confidence < options.solo_confidence && !agrees_with_another_read(r.code, q.corners)) {
      pending.emplace_back(&r, true);  // may still be confirmed by the labels
      continue;
    }
    by_code[r.code].push_back(q);
  }

  // 1. The seeds: detection -> ids claimed, id -> detections claiming, and
  //    support counts; codes read twice are dropped and banned.
  std::set<std::string> used_codes;
  std::map<int, std::set<int>> ids_of_detection;
  std::map<int, std::set<int>> detections_of_id;
  std::map<std::pair<int, int>, int> support;
  for (auto& [code, quads] : by_code) {
    used_codes.insert(code);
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
  std::map<int, int> id_of;   // consistent labels: detection -> id
  std::map<int, int> det_of;  // ... and id -> detection
  std::set<int> blocked_detections, blocked_ids;
  for (const auto& [id, dets] : detections_of_id) {
    if (dets.size() > 1) {
      ++out.counts.conflicting_id;
      blocked_ids.insert(id);
    }
  }
  for (const auto& [det, ids] : ids_of_detection) {
    if (ids.size() > 1) {
      ++out.counts.conflicting_detection;
      blocked_detections.insert(det);
      continue;
    }
    const int id = *ids.begin();
    if (blocked_ids.count(id)) continue;
    id_of[det] = id;
    det_of[id] = det;
  }

  // 2. Spread through the topology: confirmed reads and inferred squares.
  std::vector<std::vector<std::pair<int, int>>> squares_at;  // id -> (code index, i_q)
  if (!pending.empty()) {
    squares_at.resize(suit.num_corners());
    for (size_t c = 0; c < suit.codes().size(); ++c)
      for (int i = 0; i < 4; ++i) squares_at[suit.codes()[c].corners[i]].emplace_back(static_cast<int>(c), i);
  }
  // 0: consistent with the labels so far, n = how many corners they share; -1: contradicts them.
  auto agreement = [&](const std::array<int, 4>& dets, const std::array<int, 4>& ids) {
    int n = 0;
    for (int i = 0; i < 4; ++i) {
      if (blocked_detections.count(dets[i]) || blocked_ids.count(ids[i])) return -1;
      const auto a = id_of.find(dets[i]);
      const auto b = det_of.find(ids[i]);
      if ((a != id_of.end() && a->second != ids[i]) || (b != det_of.end() && b->second != dets[i])) return -1;
      if (a != id_of.end()) ++n;
    }
    return n;
  };
  // Detections labeled by a square that a single corner named: they may name
  // squares only together with another corner, so one wrong label cannot run
  // on through a chain of unread squares.
  std::set<int> single_corner_labels;
  for (bool changed = !pending.empty(); changed;) {
    changed = false;
    std::vector<Proposal> round;
    for (size_t k = 0; k < pending.size(); ++k) {
      Pending& p = pending[k];
      if (!p.alive) continue;
      const QuadResult& r = *p.result;
      Proposal prop{k, {}, {}};
      prop.quad.candidate = r.candidate;
      prop.quad.confidence = r.confidence;
      if (p.read) {
        if (used_codes.count(r.code)) {
          p.read = false;  // another square holds the code: try it as unread next round
          changed = true;
          continue;
        }
        prop.quad.code = r.code;
        prop.quad.corners = corners_of(r.candidate, r.orientation);
        prop.quad.source = QuadSource::kConfirmed;
      } else {
        // Each labeled corner votes for the squares (other than those already
        // labeled) that hold its id, in the orientation that puts it there.
        std::map<std::pair<int, int>, std::pair<int, int>> votes;  // (code index, orientation) -> (all, firm)
        for (int c = 0; c < 4; ++c) {
          const int det = candidates[r.candidate][c];
          const auto a = id_of.find(det);
          if (a == id_of.end()) continue;
          for (const auto& [code, i] : squares_at[a->second]) {
            if (used_codes.count(suit.codes()[code].code)) continue;
            auto& v = votes[{code, (c - i + 4) % 4}];
            ++v.first;
            v.second += !single_corner_labels.count(det);
          }
        }
        int winners = 0;
        std::pair<int, int> best{-1, -1};
        for (const auto& [h, n] : votes) {
          // A single corner names the square and its orientation; then the
          // classifier's orientation must agree with it up to a half turn, and
          // the corner's own label must not come from a single corner.
          if (n.first >= options.min_support &&
              (n.first >= 2 || (n.second == 1 && (h.second - r.orientation) % 2 == 0))) {
            ++winners;
            best = h;
            prop.single_corner = n.first == 1;
          }
        }
        if (winners == 0) continue;
        if (winners > 1) {
          p.alive = false;
          continue;
        }
        prop.quad.code = suit.codes()[best.first].code;
        prop.quad.corners = corners_of(r.candidate, best.second);
        prop.quad.source = QuadSource::kInferred;
      }
      for (int i = 0; i < 4; ++i) prop.ids[i] = suit.Label(prop.quad.code, i);
      const int agree = agreement(prop.quad.corners, prop.ids);
      if (agree < 0) {
        if (p.read && options.infer_unread) {
          p.read = false;
          changed = true;
        } else {
          p.alive = false;
        }
      } else if (agree >= (p.read ? 1 : options.min_support)) {
        round.push_back(prop);
      }
    }
    // Proposals of one round that disagree with each other are all dropped.
    std::map<int, std::set<int>> round_ids;
    std::map<int, std::set<int>> round_dets;
    std::map<std::string, int> round_codes;
    for (const Proposal& prop : round) {
      ++round_codes[prop.quad.code];
      for (int i = 0; i < 4; ++i) {
        round_ids[prop.quad.corners[i]].insert(prop.ids[i]);
        round_dets[prop.ids[i]].insert(prop.quad.corners[i]);
      }
    }
    for (const Proposal& prop : round) {
      Pending& p = pending[prop.pending];
      p.alive = false;
      bool clash = round_codes[prop.quad.code] > 1;
      for (int i = 0; i < 4 && !clash; ++i)
        clash = round_ids[prop.quad.corners[i]].size() > 1 || round_dets[prop.ids[i]].size() > 1;
      if (clash) continue;
      p.taken = true;
      used_codes.insert(prop.quad.code);
      for (int i = 0; i < 4; ++i) {
        if (prop.single_corner && !id_of.count(prop.quad.corners[i]))
          single_corner_labels.insert(prop.quad.corners[i]);
        id_of[prop.quad.corners[i]] = prop.ids[i];
        det_of[prop.ids[i]] = prop.quad.corners[i];
        ++support[{prop.quad.corners[i], prop.ids[i]}];
      }
      ++(p.read ? out.counts.confirmed_reads : out.counts.inferred_squares);
      out.quads.push_back(prop.quad);
      changed = true;
    }
  }
  for (const Pending& p : pending) {
    out.counts.unconfirmed_reads += p.was_read && !p.taken;
    out.counts.misread_squares += p.was_read && p.taken && !p.read;
    if (p.taken) continue;
    AcceptedQuad q;
    q.code = p.was_read ? p.result->code : std::string();
    q.confidence = p.result->confidence;
    q.candidate = p.result->candidate;
    q.corners = corners_of(p.result->candidate, p.result->orientation);
    out.unsure.push_back(q);
  }

  std::set<int> skewed;  // detections labeled by one skewed quad alone
  if (check_skew) {
    for (const AcceptedQuad& q : out.quads) {
      if (QuadSkew(corners, q.corners) <= options.max_skew) continue;
      for (int d : q.corners) {
        const auto it = id_of.find(d);
        if (it != id_of.end() && support[{d, it->second}] < 2) skewed.insert(d);
      }
    }
  }
  for (const auto& [det, id] : id_of) {
    const int s = support[{det, id}];
    if (s >= 2) ++out.counts.confirmed;
    if (options.require_two_quads && s < 2) continue;
    if (skewed.count(det)) {
      ++out.counts.skewed_dropped;
      continue;
    }
    out.labels.emplace_back(det, id);
  }
  if (options.complete_tolerance > 0 && !corners.empty()) {
    const std::vector<std::pair<int, int>> completed = CompleteSquares(
        suit, corners, out.labels, options, blocked_detections, blocked_ids, skewed, &out.completed_side);
    out.counts.completed = static_cast<int>(completed.size());
    out.labels.insert(out.labels.end(), completed.begin(), completed.end());
  }
  std::sort(out.labels.begin(), out.labels.end());
  std::sort(out.quads.begin(), out.quads.end(),
            [](const AcceptedQuad& a, const AcceptedQuad& b) { return a.candidate < b.candidate; });
  return out;
}

double CornerSymmetry(const cv::Mat& grey, double x, double y, double side) {
  CV_Assert(grey.type() == CV_8UC1 && !grey.empty());
  constexpr int kAngles = 32;
  constexpr double kRadii[3] = {0.15, 0.22, 0.3};
  constexpr double kPi = 3.14159265358979323846;
  const auto sample = [&](double sx, double sy) {
    sx = std::clamp(sx, 0.0, grey.cols - 1.0);
    sy = std::clamp(sy, 0.0, grey.rows - 1.0);
    const int x0 = static_cast<int>(sx), y0 = static_cast<int>(sy);
    const int x1 = std::min(x0 + 1, grey.cols - 1), y1 = std::min(y0 + 1, grey.rows - 1);
    const double fx = sx - x0, fy = sy - y0;
    const uint8_t* r0 = grey.ptr<uint8_t>(y0);
    const uint8_t* r1 = grey.ptr<uint8_t>(y1);
    return (1 - fy) * ((1 - fx) * r0[x0] + fx * r0[x1]) + fy * ((1 - fx) * r1[x0] + fx * r1[x1]);
  };
  double num = 0, den_a = 0, den_b = 0;
  for (double rr : kRadii) {
    std::array<double, kAngles> ring;
    double mean = 0;
    for (int k = 0; k < kAngles; ++k) {
      const double a = 2 * kPi * k / kAngles;
      ring[k] = sample(x + rr * side * std::cos(a), y + rr * side * std::sin(a));
      mean += ring[k] / kAngles;
    }
    for (int k = 0; k < kAngles; ++k) {
      const double u = ring[k] - mean, v = ring[(k + kAngles / 2) % kAngles] - mean;
      num += u * v;
      den_a += u * u;
      den_b += v * v;
    }
  }
  const double den = std::sqrt(den_a * den_b);
  return den > 1e-9 ? num / den : 0.0;
}

void DropAsymmetricLabels(const cv::Mat& grey, const std::vector<Corner>& corners,
                          const LabelingOptions& options, LabelingResult* result) {
  if (options.min_symmetry <= -1 || result->labels.empty()) return;
  std::map<int, std::vector<int>> quads_of;  // detection -> labeling quads containing it
  for (int k = 0; k < static_cast<int>(result->quads.size()); ++k) {
    for (int d : result->quads[k].corners) quads_of[d].push_back(k);
  }
  std::vector<std::pair<int, int>> kept;
  kept.reserve(result->labels.size());
  for (const auto& [det, id] : result->labels) {
    double side = 0;  // 0: not checked
    const auto it = quads_of.find(det);
    if (it != quads_of.end() && it->second.size() == 1) {
      side = MeanSide(corners, result->quads[it->second[0]].corners);
    } else if (it == quads_of.end()) {
      const auto c = result->completed_side.find(det);
      if (c != result->completed_side.end()) side = c->second;
    }
    if (side > 0 && CornerSymmetry(grey, corners[det].x, corners[det].y, side) < options.min_symmetry) {
      ++result->counts.asymmetric_dropped;
      continue;
    }
    kept.emplace_back(det, id);
  }
  result->labels = std::move(kept);
}

namespace {

// The 15-tap kernels of cv::GaussianBlur on a float image (sigma 1.5: 13 taps) followed by the 3-tap Sobel
// kernels, as correlations: smooth ([1 2 1]), first ([-1 0 1]) and second ([1 -2 1]) derivative.
struct AxisKernels {
  static constexpr int kR = 7;
  std::array<double, 2 * kR + 1> smooth{}, d1{}, d2{};
  AxisKernels() {
    const cv::Mat g = cv::getGaussianKernel(13, 1.5, CV_64F);
    const auto gauss = [&](int u) { return std::abs(u) <= 6 ? g.at<double>(u + 6) : 0.0; };
    for (int u = -kR; u <= kR; ++u) {
      // K(u) = sum_s S(s) g(u - s)
      smooth[u + kR] = gauss(u + 1) + 2 * gauss(u) + gauss(u - 1);
      d1[u + kR] = -gauss(u + 1) + gauss(u - 1);
      d2[u + kR] = gauss(u + 1) - 2 * gauss(u) + gauss(u - 1);
    }
  }
};

}  // namespace

double CornerAxis(const cv::Mat& grey, double x, double y) {
  CV_Assert(grey.type() == CV_8UC1 && !grey.empty());
  static const AxisKernels k;
  constexpr int kR = AxisKernels::kR;
  cv::Mat patch;  // (2 kR + 1)^2 around the point, bilinear, borders replicated
  cv::getRectSubPix(grey, cv::Size(2 * kR + 1, 2 * kR + 1),
                    cv::Point2f(static_cast<float>(x), static_cast<float>(y)), patch, CV_32F);
  double hxx = 0, hyy = 0, hxy = 0;
  for (int r = 0; r <= 2 * kR; ++r) {
    const float* row = patch.ptr<float>(r);
    double sm = 0, d1 = 0, d2 = 0;  // the row against each x kernel
    for (int c = 0; c <= 2 * kR; ++c) {
      sm += k.smooth[c] * row[c];
      d1 += k.d1[c] * row[c];
      d2 += k.d2[c] * row[c];
    }
    hxx += k.smooth[r] * d2;
    hyy += k.d2[r] * sm;
    hxy += k.d1[r] * d1;
  }
  const double tr = 0.5 * (hxx + hyy);
  const double dd = std::sqrt(0.25 * (hxx - hyy) * (hxx - hyy) + hxy * hxy);
  // Flat (rounding only; a junction's eigenvalues are grey levels per px^2) or not a saddle: no axis.
  if (dd < 1e-3 || !(tr + dd > 0 && tr - dd < 0)) return std::numeric_limits<double>::quiet_NaN();
  return 0.5 * std::atan2(2 * hxy, hxx - hyy);
}

double LineAngleDeg(double a, double b) {
  constexpr double kPi = 3.14159265358979323846;
  double d = std::fmod(std::abs(a - b), kPi);  // lines: modulo a half turn
  if (d > kPi / 2) d = kPi - d;
  return d * 180.0 / kPi;
}

double QuadCornerAxisDeviation(const cv::Mat& grey, const std::vector<Corner>& corners,
                               const std::array<int, 4>& q, int t) {
  const Corner& c = corners[q[t]];
  const Corner& next = corners[q[(t + 1) % 4]];
  const Corner& prev = corners[q[(t + 3) % 4]];
  const double ux = next.x - c.x, uy = next.y - c.y, vx = prev.x - c.x, vy = prev.y - c.y;
  const double lu = std::hypot(ux, uy), lv = std::hypot(vx, vy);
  const double axis = CornerAxis(grey, c.x, c.y);
  if (!(lu > 0 && lv > 0) || std::isnan(axis)) return 90.0;
  return LineAngleDeg(std::atan2(uy / lu + vy / lv, ux / lu + vx / lv), axis);
}

void DropMisalignedLabels(const cv::Mat& grey, const std::vector<Corner>& corners,
                          const LabelingOptions& options, LabelingResult* result) {
  if (options.max_axis_deg <= 0 || result->labels.empty()) return;
  std::map<int, std::vector<std::pair<int, int>>> quads_of;  // detection -> (labeling quad, its corner)
  for (int k = 0; k < static_cast<int>(result->quads.size()); ++k) {
    for (int t = 0; t < 4; ++t) quads_of[result->quads[k].corners[t]].emplace_back(k, t);
  }
  std::vector<std::pair<int, int>> kept;
  kept.reserve(result->labels.size());
  for (const auto& [det, id] : result->labels) {
    const auto it = quads_of.find(det);
    bool aligned = it == quads_of.end();  // completed labels: no quad to compare with
    if (!aligned) {
      for (const auto& [k, t] : it->second) {
        if (QuadCornerAxisDeviation(grey, corners, result->quads[k].corners, t) <= options.max_axis_deg) {
          aligned = true;
          break;
        }
      }
    }
    if (!aligned) {
      ++result->counts.misaligned_dropped;
      continue;
    }
    kept.emplace_back(det, id);
  }
  result->labels = std::move(kept);
}

}  // namespace suitcap
