#include "labeling/crossread.h"

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <numeric>
#include <set>
#include <string>
#include <utility>

#include "util/error.h"

namespace suitcap {
namespace {

// World rays of detections, unprojected once each.
class Rays {
 public:
  Rays(const Rig& rig, const std::vector<ViewLabels>& views)
      : rig_(rig), views_(views), cache_(views.size()) {
    for (const ViewLabels& v : views) {
      const Camera& cam = rig[v.camera];
      centres_.push_back(cam.CenterInWorld());
      // Pixels per radian near the image centre: a cheap bound before the exact projection.
      const Eigen::Vector2d c(0.5 * cam.width(), 0.5 * cam.height());
      const double angle =
          std::acos(std::clamp(cam.Unproject(c).dot(cam.Unproject(c + Eigen::Vector2d(10, 0))), -1.0, 1.0));
      px_per_rad_.push_back(angle > 0 ? 10.0 / angle : 1e9);
    }
  }
  const Eigen::Vector3d& centre(int view) const { return centres_[view]; }
  double px_per_rad(int view) const { return px_per_rad_[view]; }
  const Eigen::Vector3d& Ray(int view, int det) {
    auto& c = cache_[view];
    auto it = c.find(det);
    if (it != c.end()) return it->second;
    const ViewLabels& v = views_[view];
    const Corner& d = v.corners->at(det);
    const Camera& cam = rig_[v.camera];
    const Eigen::Vector3d ray = cam.rotation().transpose() * cam.Unproject(Eigen::Vector2d(d.x, d.y));
    return c.emplace(det, ray.normalized()).first->second;
  }

 private:
  const Rig& rig_;
  const std::vector<ViewLabels>& views_;
  std::vector<std::map<int, Eigen::Vector3d>> cache_;
  std::vector<Eigen::Vector3d> centres_;
  std::vector<double> px_per_rad_;
};

// The midpoint x of the closest approach of the rays of detection da of view a and db of view b, and the
// distances along them (false for parallel rays or a point behind a camera).
struct Meeting {
  Eigen::Vector3d x;
  double half_gap = 0, s = 0, t = 0;
};
bool Meet(Rays& rays, int a, int da, int b, int db, Meeting* m) {
  const Eigen::Vector3d& ca = rays.centre(a);
  const Eigen::Vector3d& cb = rays.centre(b);
  const Eigen::Vector3d& ra = rays.Ray(a, da);
  const Eigen::Vector3d& rb = rays.Ray(b, db);
  const Eigen::Vector3d w = ca - cb;
  const double k = ra.dot(rb);
  const double den = 1 - k * k;
  if (den < 1e-8) return false;  // parallel rays: no depth
  m->s = (k * rb.dot(w) - ra.dot(w)) / den;
  m->t = (rb.dot(w) - k * ra.dot(w)) / den;
  if (!(m->s > 0 && m->t > 0)) return false;
  const Eigen::Vector3d pa = ca + m->s * ra, pb = cb + m->t * rb;
  m->x = 0.5 * (pa + pb);
  m->half_gap = 0.5 * (pa - pb).norm();
  return true;
}

// Whether detection da of view a and db of view b are one point: the rays' meeting point projects within
// max_px of both.
bool SamePoint(const Rig& rig, const std::vector<ViewLabels>& views, Rays& rays, int a, int da, int b, int db,
               double max_px) {
  Meeting m;
  if (!Meet(rays, a, da, b, db, &m)) return false;
  // Each ray misses x by half the gap; as an angle seen from its camera, in pixels, it bounds the error.
  if (m.half_gap / m.s * rays.px_per_rad(a) > 4 * max_px ||
      m.half_gap / m.t * rays.px_per_rad(b) > 4 * max_px)
    return false;
  for (const auto& [view, det] : {std::pair{a, da}, std::pair{b, db}}) {
    Eigen::Vector2d q;
    if (!rig[views[view].camera].Project(m.x, &q)) return false;
    const Corner& c = views[view].corners->at(det);
    if (std::hypot(q.x() - c.x, q.y() - c.y) > max_px) return false;
  }
  return true;
}

struct Sighting {
  int view;
  std::array<int, 4> corners;  // clockwise from the code's top-left
  bool unsure;
};

bool SameSquare(const Rig& rig, const std::vector<ViewLabels>& views, Rays& rays, const Sighting& s,
                const std::array<int, 4>& other, int other_view, double max_px) {
  if (views[s.view].camera == views[other_view].camera) return false;
  for (int i = 0; i < 4; ++i)
    if (!SamePoint(rig, views, rays, s.view, s.corners[i], other_view, other[i], max_px)) return false;
  return true;
}

int Find(std::vector<int>& parent, int i) {
  while (parent[i] != i) i = parent[i] = parent[parent[i]];
  return i;
}

// A sighting's labels, to be added to its view.
struct Proposal {
  int view;
  std::array<int, 4> corners;
  std::array<int, 4> ids;
  bool from_unread;
};

// The frame's points by id, and a coarse grid of them for the "another corner is there" test.
class PointIndex {
 public:
  PointIndex(const std::vector<Point3>& points, double cell) : cell_(cell) {
    for (const Point3& p : points) {
      by_id_[p.corner_id] = p.xyz_mm;
      grid_[Key(p.xyz_mm)].push_back(&p);
    }
  }
  const Eigen::Vector3d* Find(int id) const {
    const auto it = by_id_.find(id);
    return it == by_id_.end() ? nullptr : &it->second;
  }
  // Whether a point of an id other than `id` lies within `radius` of x.
  bool OtherWithin(const Eigen::Vector3d& x, int id, double radius) const {
    const std::array<long, 3> k = Key(x);
    const long r = std::max(1L, static_cast<long>(std::ceil(radius / cell_)));
    for (long dx = -r; dx <= r; ++dx)
      for (long dy = -r; dy <= r; ++dy)
        for (long dz = -r; dz <= r; ++dz) {
          const auto it = grid_.find({k[0] + dx, k[1] + dy, k[2] + dz});
          if (it == grid_.end()) continue;
          for (const Point3* p : it->second)
            if (p->corner_id != id && (p->xyz_mm - x).norm() <= radius) return true;
        }
    return false;
  }

 private:
  std::array<long, 3> Key(const Eigen::Vector3d& x) const {
    return {std::lround(std::floor(x.x() / cell_)), std::lround(std::floor(x.y() / cell_)),
            std::lround(std::floor(x.z() / cell_))};
  }
  double cell_;
  std::map<int, Eigen::Vector3d> by_id_;
  std::map<std::array<long, 3>, std::vector<const Point3*>> grid_;
};

// The 3D tests of a square read across cameras, its corners triangulated as `x` (ids `ids`): each corner's
// id, if it has a point, has it there; no point of another id is there; the corners' grid neighbours that
// have points lie about a side away; and at least `min_support` of them do. `side`: the suit's square size.
bool FitsThePoints(const std::array<Eigen::Vector3d, 4>& x, const std::array<int, 4>& ids, double side,
                   const std::vector<std::vector<CornerId>>& neighbours, const PointIndex& index,
                   int min_support) {
  double mean_side = 0;
  for (int i = 0; i < 4; ++i) mean_side += (x[i] - x[(i + 1) % 4]).norm() / 4;
  if (side <= 0) side = mean_side;
  if (!(mean_side >= 0.6 * side && mean_side <= 1.6 * side)) return false;
  int support = 0;
  for (int i = 0; i < 4; ++i) {
    if (const Eigen::Vector3d* p = index.Find(ids[i]); p != nullptr && (*p - x[i]).norm() > 0.25 * side)
      return false;
    if (index.OtherWithin(x[i], ids[i], 0.5 * side)) return false;
    if (ids[i] < 0 || ids[i] >= static_cast<int>(neighbours.size())) continue;
    for (CornerId n : neighbours[ids[i]]) {
      if (std::find(ids.begin(), ids.end(), n) != ids.end()) continue;
      const Eigen::Vector3d* p = index.Find(n);
      if (p == nullptr) continue;
      const double d = (*p - x[i]).norm();
      if (d < 0.5 * side || d > 1.6 * side) return false;
      ++support;
    }
  }
  return support >= min_support;
}

// The corners of sighting `s` and `other` (view `other_view`) triangulated pairwise.
bool Triangulate(Rays& rays, const Sighting& s, const std::array<int, 4>& other, int other_view,
                 std::array<Eigen::Vector3d, 4>* x) {
  for (int i = 0; i < 4; ++i) {
    Meeting m;
    if (!Meet(rays, s.view, s.corners[i], other_view, other[i], &m)) return false;
    (*x)[i] = m.x;
  }
  return true;
}

// The corner ids of a code square, clockwise from the code's top-left.
std::array<int, 4> CodeIds(const Suit& suit, const std::string& code) {
  std::array<int, 4> ids;
  for (int i = 0; i < 4; ++i) ids[i] = suit.Label(code, i);
  return ids;
}

}  // namespace

CrossReadCounts ReadAcrossViews(const Rig& rig, const Suit& suit,
                                const std::vector<std::vector<CornerId>>& neighbours,
                                const std::vector<Point3>& points, const std::vector<ViewQuads>& quads,
                                const CrossReadOptions& options, std::vector<ViewLabels>* views) {
  const double max_px = options.max_px;
  const bool unread = options.unread;
  SUITCAP_CHECK(quads.size() == views->size()) << "one ViewQuads per view";
  CrossReadCounts counts;
  Rays rays(rig, *views);

  // Code -> its sightings, at most one per view: a view's labeled read of a code wins over its unsure reads;
  // two unsure reads of one code in a view are both left out.
  std::map<std::string, std::vector<Sighting>> by_code;
  for (size_t k = 0; k < quads.size(); ++k) {
    std::map<std::string, std::vector<Sighting>> here;
    for (const AcceptedQuad& q : quads[k].read)
      here[q.code].push_back({static_cast<int>(k), q.corners, false});
    for (const AcceptedQuad& q : quads[k].unsure) {
      if (q.code.empty() || suit.CodeIndex(q.code) < 0) continue;
      auto& list = here[q.code];
      if (!list.empty() && !list.front().unsure) continue;
      list.push_back({static_cast<int>(k), q.corners, true});
    }
    for (auto& [code, list] : here)
      if (list.size() == 1) by_code[code].push_back(list.front());
  }

  const double side = suit.square_size_mm() > 0 ? suit.square_size_mm() : 24.0;
  const PointIndex index(points, 0.5 * side);
  std::vector<Proposal> proposals;
  // Code -> its labeled sightings (reads that labeled corners, and those read across cameras here).
  std::map<std::string, std::vector<Sighting>> labeled;
  for (auto& [code, sightings] : by_code) {
    const std::array<int, 4> ids = CodeIds(suit, code);
    // A code no two cameras sighted as one square keeps its labeled reads as they are.
    auto keep_labeled = [&, &code = code, &sightings = sightings]() {
      for (const Sighting& s : sightings)
        if (!s.unsure) labeled[code].push_back(s);
    };
    bool any_unsure = false;
    for (const Sighting& s : sightings) any_unsure |= s.unsure;
    if (!any_unsure || sightings.size() < 2) {
      keep_labeled();
      continue;
    }
    const int n = static_cast<int>(sightings.size());
    std::vector<int> parent(n);
    std::iota(parent.begin(), parent.end(), 0);
    std::vector<std::pair<int, int>> edges;
    for (int i = 0; i < n; ++i)
      for (int j = i + 1; j < n; ++j)
        if (Find(parent, i) != Find(parent, j) &&
            SameSquare(rig, *views, rays, sightings[i], sightings[j].corners, sightings[j].view, max_px)) {
          parent[Find(parent, i)] = Find(parent, j);
          edges.emplace_back(i, j);
        }
    std::map<int, std::vector<int>> groups;
    for (int i = 0; i < n; ++i) groups[Find(parent, i)].push_back(i);
    int confirmed = -1, num_confirmed = 0;
    for (const auto& [root, members] : groups) {
      if (members.size() >= 2) {
        confirmed = root;
        ++num_confirmed;
      }
    }
    bool labeled_outside = false;
    for (int i = 0; i < n; ++i) labeled_outside |= !sightings[i].unsure && Find(parent, i) != confirmed;
    if (num_confirmed == 0) {
      keep_labeled();
      continue;
    }
    if (num_confirmed > 1 || labeled_outside) {
      ++counts.split;
      continue;
    }
    std::array<Eigen::Vector3d, 4> x;
    bool fits = false;
    for (const auto& [i, j] : edges) {
      if (Find(parent, i) != confirmed) continue;
      fits = Triangulate(rays, sightings[i], sightings[j].corners, sightings[j].view, &x) &&
             FitsThePoints(x, ids, suit.square_size_mm(), neighbours, index, options.min_support);
      break;
    }
    if (!fits) {
      ++counts.unfit;
      continue;
    }
    ++counts.codes;
    for (int i : groups[confirmed]) {
      const Sighting& s = sightings[i];
      labeled[code].push_back(s);
      if (s.unsure) proposals.push_back({s.view, s.corners, ids, false});
    }
  }

  if (unread) {
    // Views that hold a sighting of each code (those cannot take an unread square of it).
    std::map<std::string, std::set<int>> seen_in;
    for (const auto& [code, sightings] : by_code)
      for (const Sighting& s : sightings) seen_in[code].insert(s.view);
    for (const auto& [code, sightings] : labeled) {
      const std::array<int, 4> ids = CodeIds(suit, code);
      for (size_t k = 0; k < quads.size(); ++k) {
        if (seen_in[code].count(static_cast<int>(k))) continue;
        int matches = 0;
        std::array<int, 4> match{};
        const Sighting* matched = nullptr;
        for (const AcceptedQuad& q : quads[k].unsure) {
          if (!q.code.empty()) continue;
          for (int turn = 0; turn < 4 && matches < 2; ++turn) {
            std::array<int, 4> c;
            for (int i = 0; i < 4; ++i) c[i] = q.corners[(turn + i) % 4];
            for (const Sighting& s : sightings) {
              if (SameSquare(rig, *views, rays, s, c, static_cast<int>(k), max_px)) {
                ++matches;
                match = c;
                matched = &s;
                break;
              }
            }
          }
          if (matches > 1) break;
        }
        if (matches != 1) continue;
        std::array<Eigen::Vector3d, 4> x;
        if (!Triangulate(rays, *matched, match, static_cast<int>(k), &x) ||
            !FitsThePoints(x, ids, suit.square_size_mm(), neighbours, index, options.min_support)) {
          ++counts.unfit;
          continue;
        }
        proposals.push_back({static_cast<int>(k), match, ids, true});
      }
    }
  }

  // Each view's proposals go in unless they contradict its labels or each other.
  std::vector<std::vector<const Proposal*>> per_view(views->size());
  for (const Proposal& p : proposals) per_view[p.view].push_back(&p);
  for (size_t k = 0; k < views->size(); ++k) {
    if (per_view[k].empty()) continue;
    ViewLabels& v = (*views)[k];
    std::map<int, int> id_of, det_of;
    for (const auto& [det, id] : v.labels) {
      id_of[det] = id;
      det_of[id] = det;
    }
    std::map<int, std::set<int>> claimed_ids, claimed_dets;  // det -> ids, id -> dets the proposals claim
    for (const Proposal* p : per_view[k]) {
      for (int i = 0; i < 4; ++i) {
        claimed_ids[p->corners[i]].insert(p->ids[i]);
        claimed_dets[p->ids[i]].insert(p->corners[i]);
      }
    }
    std::set<std::pair<int, int>> added;
    for (const Proposal* p : per_view[k]) {
      bool ok = true;
      for (int i = 0; i < 4 && ok; ++i) {
        const int det = p->corners[i], id = p->ids[i];
        const auto a = id_of.find(det);
        const auto b = det_of.find(id);
        ok = (a == id_of.end() || a->second == id) && (b == det_of.end() || b->second == det) &&
             claimed_ids[det].size() == 1 && claimed_dets[id].size() == 1;
      }
      if (!ok) {
        ++counts.refused;
        continue;
      }
      counts.unread += p->from_unread;
      for (int i = 0; i < 4; ++i)
        if (!id_of.count(p->corners[i])) added.emplace(p->corners[i], p->ids[i]);
    }
    for (const auto& l : added) v.labels.push_back(l);
    std::sort(v.labels.begin(), v.labels.end());
    counts.labels += static_cast<int>(added.size());
  }
  return counts;
}

RelabelCounts RelabelByTopology(const Suit& suit, const std::vector<ViewQuads>& quads, int min_support,
                                double max_skew, std::vector<ViewLabels>* views) {
  SUITCAP_CHECK(quads.size() == views->size()) << "one ViewQuads per view";
  SUITCAP_CHECK(min_support >= 1) << "min_support must be >= 1";
  RelabelCounts counts;
  // id -> (code index, corner index) of the code squares holding it.
  std::vector<std::vector<std::pair<int, int>>> squares_at(suit.num_corners());
  for (size_t c = 0; c < suit.codes().size(); ++c)
    for (int i = 0; i < 4; ++i) {
      const int id = suit.codes()[c].corners[i];
      if (id >= 0 && id < suit.num_corners()) squares_at[id].emplace_back(static_cast<int>(c), i);
    }
  for (size_t k = 0; k < views->size(); ++k) {
    ViewLabels& v = (*views)[k];
    const std::vector<AcceptedQuad>& unsure = quads[k].unsure;
    if (unsure.empty()) continue;
    std::map<int, int> id_of, det_of;
    for (const auto& [det, id] : v.labels) {
      id_of[det] = id;
      det_of[id] = det;
    }
    // 1: consistent, n = labeled corners that agree; -1: contradicts the labels.
    auto agreement = [&](const std::array<int, 4>& dets, const std::array<int, 4>& ids) {
      int n = 0;
      for (int i = 0; i < 4; ++i) {
        const auto a = id_of.find(dets[i]);
        const auto b = det_of.find(ids[i]);
        if ((a != id_of.end() && a->second != ids[i]) || (b != det_of.end() && b->second != dets[i]))
          return -1;
        n += a != id_of.end();
      }
      return n;
    };
    std::vector<bool> open(unsure.size(), true);
    for (size_t q = 0; q < unsure.size(); ++q) {
      for (int d : unsure[q].corners) SUITCAP_CHECK(d >= 0 && d < static_cast<int>(v.corners->size()));
      if (max_skew > 0 && QuadSkew(*v.corners, unsure[q].corners) > max_skew) open[q] = false;
    }
    struct Prop {
      size_t quad;
      std::array<int, 4> dets, ids;
      bool read;
    };
    for (bool changed = true; changed;) {
      changed = false;
      std::vector<Prop> round;
      for (size_t q = 0; q < unsure.size(); ++q) {
        if (!open[q]) continue;
        const AcceptedQuad& u = unsure[q];
        if (!u.code.empty() && suit.CodeIndex(u.code) >= 0) {
          const std::array<int, 4> ids = CodeIds(suit, u.code);
          const int a = agreement(u.corners, ids);
          if (a >= 1) {
            round.push_back({q, u.corners, ids, true});
            continue;
          }
          if (a == 0) continue;  // nothing around it labeled yet
        }
        // As an unread square: its labeled corners vote for a code square and orientation.
        std::map<std::pair<int, int>, int> votes;
        for (int c = 0; c < 4; ++c) {
          const auto a = id_of.find(u.corners[c]);
          if (a == id_of.end() || a->second < 0 || a->second >= suit.num_corners()) continue;
          for (const auto& [code, i] : squares_at[a->second]) ++votes[{code, (c - i + 4) % 4}];
        }
        // A square the labels contradict is no candidate (the one a labeled corner's own label came from,
        // most often). One labeled corner names two squares (the two white squares at a corner); then the
        // classifier's turn must agree up to a half turn, as in the image's own step.
        int winners = 0;
        std::array<int, 4> dets, ids;
        for (const auto& [h, n] : votes) {
          if (n < min_support || (n < 2 && h.second % 2 != 0)) continue;
          std::array<int, 4> d, c;
          for (int i = 0; i < 4; ++i) {
            d[i] = u.corners[(i + h.second) % 4];
            c[i] = suit.codes()[h.first].corners[i];
          }
          if (agreement(d, c) < min_support) continue;
          ++winners;
          dets = d;
          ids = c;
        }
        if (winners == 1) round.push_back({q, dets, ids, false});
      }
      std::map<int, std::set<int>> round_ids, round_dets;
      for (const Prop& p : round)
        for (int i = 0; i < 4; ++i) {
          round_ids[p.dets[i]].insert(p.ids[i]);
          round_dets[p.ids[i]].insert(p.dets[i]);
        }
      for (const Prop& p : round) {
        open[p.quad] = false;
        bool clash = false;
        for (int i = 0; i < 4 && !clash; ++i)
          clash = round_ids[p.dets[i]].size() > 1 || round_dets[p.ids[i]].size() > 1;
        if (clash) continue;
        ++(p.read ? counts.reads : counts.squares);
        for (int i = 0; i < 4; ++i) {
          if (id_of.count(p.dets[i])) continue;
          id_of[p.dets[i]] = p.ids[i];
          det_of[p.ids[i]] = p.dets[i];
          v.labels.emplace_back(p.dets[i], p.ids[i]);
          ++counts.labels;
          changed = true;
        }
      }
    }
    std::sort(v.labels.begin(), v.labels.end());
  }
  return counts;
}

}  // namespace suitcap
