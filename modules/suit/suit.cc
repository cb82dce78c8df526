#include "suit/suit.h"

#include <algorithm>
#include <map>
#include <nlohmann/json.hpp>
#include <set>

#include "util/atomic_file.h"
#include "util/error.h"

namespace suitcap {
namespace {

using nlohmann::json;

const json& Require(const json& obj, const char* key, const std::string& src,
                    const std::string& field_prefix = "") {
  if (!obj.is_object() || !obj.contains(key)) {
    ThrowInputError(src, field_prefix + key, "missing field");
  }
  return obj.at(key);
}

int RequireInt(const json& v, const std::string& src, const std::string& field) {
  if (!v.is_number_integer()) ThrowInputError(src, field, "expected an integer");
  return v.get<int>();
}

}  // namespace

Suit Suit::FromFile(const std::filesystem::path& path) {
  if (!std::filesystem::exists(path)) ThrowInputError(path.string(), "", "suit file not found");
  return FromJson(ReadFile(path), path.string());
}

Suit Suit::FromJson(const std::string& text, const std::string& src) {
  json doc;
  try {
    doc = json::parse(text);
  } catch (const json::parse_error& e) {
    ThrowInputError(src, "", std::string("malformed JSON: ") + e.what());
  }
  if (!doc.is_object()) ThrowInputError(src, "", "expected a JSON object");
  const json& format = Require(doc, "format", src);
  if (format != "suitcap.suit") {
    ThrowInputError(src, "format", "expected \"suitcap.suit\"");
  }
  const int version = RequireInt(Require(doc, "version", src), src, "version");
  if (version != 1) {
    ThrowInputError(src, "version",
                    "unsupported version " + std::to_string(version) + " (this build reads 1)");
  }

  Suit suit;
  suit.name_ = doc.value("name", std::string());
  const json& alphabet = Require(doc, "alphabet", src);
  if (!alphabet.is_string() || alphabet.get<std::string>().empty()) {
    ThrowInputError(src, "alphabet", "expected a non-empty string");
  }
  suit.alphabet_ = alphabet.get<std::string>();
  {
    std::set<char> seen(suit.alphabet_.begin(), suit.alphabet_.end());
    if (seen.size() != suit.alphabet_.size()) {
      ThrowInputError(src, "alphabet", "characters must be unique");
    }
  }
  if (doc.contains("square_size_mm")) {
    const json& s = doc.at("square_size_mm");
    if (!s.is_number() || !(s.get<double>() > 0)) {
      ThrowInputError(src, "square_size_mm", "expected a positive number");
    }
    suit.square_size_mm_ = s.get<double>();
  }
  suit.num_corners_ = RequireInt(Require(doc, "num_corners", src), src, "num_corners");
  if (suit.num_corners_ <= 0) ThrowInputError(src, "num_corners", "must be positive");

  if (doc.contains("corners")) {
    const json& corners = doc.at("corners");
    if (!corners.is_array()) ThrowInputError(src, "corners", "expected an array");
    std::vector<Eigen::Vector3d> rest(suit.num_corners_, Eigen::Vector3d::Constant(NAN));
    std::vector<bool> seen(suit.num_corners_, false);
    bool all_rest = true;
    for (size_t i = 0; i < corners.size(); ++i) {
      const std::string f = "corners[" + std::to_string(i) + "]";
      const int id = RequireInt(Require(corners[i], "id", src, f + "."), src, f + ".id");
      if (id < 0 || id >= suit.num_corners_) {
        ThrowInputError(src, f + ".id", "corner id " + std::to_string(id) + " out of range [0, num_corners)");
      }
      if (seen[id]) ThrowInputError(src, f + ".id", "duplicate corner id " + std::to_string(id));
      seen[id] = true;
      if (corners[i].contains("rest_mm")) {
        const json& r = corners[i].at("rest_mm");
        if (!r.is_array() || r.size() != 3) ThrowInputError(src, f + ".rest_mm", "expected [x, y, z]");
        for (int k = 0; k < 3; ++k) {
          if (!r[k].is_number() || !std::isfinite(r[k].get<double>())) {
            ThrowInputError(src, f + ".rest_mm[" + std::to_string(k) + "]", "expected a finite number");
          }
          rest[id][k] = r[k].get<double>();
        }
      } else {
        all_rest = false;
      }
    }
    if (all_rest && corners.size() == static_cast<size_t>(suit.num_corners_)) {
      suit.rest_ = std::move(rest);
    }
  }

  const json& codes = Require(doc, "codes", src);
  if (!codes.is_array() || codes.empty()) ThrowInputError(src, "codes", "expected a non-empty array");
  for (size_t i = 0; i < codes.size(); ++i) {
    const std::string f = "codes[" + std::to_string(i) + "]";
    const json& c = Require(codes[i], "code", src, f + ".");
    if (!c.is_string()) ThrowInputError(src, f + ".code", "expected a string");
    SuitCode sc;
    sc.code = c.get<std::string>();
    if (!suit.IsWellFormedCode(sc.code)) {
      ThrowInputError(src, f + ".code",
                      "'" + sc.code + "' is not two characters from the alphabet '" + suit.alphabet_ + "'");
    }
    if (suit.code_index_.count(sc.code)) {
      ThrowInputError(src, f + ".code", "duplicate code '" + sc.code + "'");
    }
    const json& cs = Require(codes[i], "corners", src, f + ".");
    if (!cs.is_array() || cs.size() != 4) ThrowInputError(src, f + ".corners", "expected 4 corner ids");
    for (int k = 0; k < 4; ++k) {
      const std::string fk = f + ".corners[" + std::to_string(k) + "]";
      sc.corners[k] = RequireInt(cs[k], src, fk);
      if (sc.corners[k] < 0 || sc.corners[k] >= suit.num_corners_) {
        ThrowInputError(src, fk,
                        "corner id " + std::to_string(sc.corners[k]) + " out of range [0, " +
                            std::to_string(suit.num_corners_) + ")");
      }
    }
    const std::set<int> distinct(sc.corners.begin(), sc.corners.end());
    if (distinct.size() != 4) ThrowInputError(src, f + ".corners", "corner ids must be distinct");
    suit.code_index_[sc.code] = static_cast<int>(suit.codes_.size());
    suit.codes_.push_back(sc);
  }

  if (doc.contains("adjacent")) {
    const json& adj = doc.at("adjacent");
    if (!adj.is_array()) ThrowInputError(src, "adjacent", "expected an array of [i, j] pairs");
    const int n = static_cast<int>(suit.codes_.size());
    for (size_t i = 0; i < adj.size(); ++i) {
      const std::string f = "adjacent[" + std::to_string(i) + "]";
      if (!adj[i].is_array() || adj[i].size() != 2) ThrowInputError(src, f, "expected [i, j]");
      const int a = RequireInt(adj[i][0], src, f + "[0]");
      const int b = RequireInt(adj[i][1], src, f + "[1]");
      if (a < 0 || a >= n || b < 0 || b >= n || a == b) {
        ThrowInputError(src, f, "code indices out of range or equal");
      }
      bool share = false;
      for (int x : suit.codes_[a].corners)
        for (int y : suit.codes_[b].corners) share |= (x == y);
      if (!share)
        ThrowInputError(
            src, f, "squares " + suit.codes_[a].code + " and " + suit.codes_[b].code + " share no corner");
      suit.adjacent_.push_back({a, b});
    }
  }
  suit.DeriveSquares();
  return suit;
}

void Suit::DeriveSquares() {
  squares_.clear();
  for (const SuitCode& c : codes_) squares_.push_back(c.corners);
  // Edge -> the white square it bounds; an edge of two white squares is not a checkerboard edge.
  std::map<std::pair<int, int>, int> square_of_edge;
  std::vector<std::vector<int>> neighbours(num_corners_);
  for (size_t q = 0; q < codes_.size(); ++q) {
    for (int i = 0; i < 4; ++i) {
      const int a = codes_[q].corners[i], b = codes_[q].corners[(i + 1) % 4];
      const auto [it, fresh] = square_of_edge.emplace(std::minmax(a, b), static_cast<int>(q));
      if (!fresh) {
        it->second = -1;
        continue;
      }
      neighbours[a].push_back(b);
      neighbours[b].push_back(a);
    }
  }
  auto square = [&](int a, int b) {
    const auto it = square_of_edge.find(std::minmax(a, b));
    return it == square_of_edge.end() ? -1 : it->second;
  };
  // Each 4-cycle a-b-c-d once: a is its smallest id and b < d.
  for (int a = 0; a < num_corners_; ++a) {
    for (int b : neighbours[a]) {
      if (b < a) continue;
      for (int c : neighbours[b]) {
        if (c <= a) continue;
        for (int d : neighbours[c]) {
          if (d <= b) continue;
          const std::array<int, 4> sq{square(a, b), square(b, c), square(c, d), square(d, a)};
          const std::set<int> distinct(sq.begin(), sq.end());
          // -1: d-a is no edge; fewer than four squares: not a checkerboard cell.
          if (distinct.count(-1) || distinct.size() != 4) continue;
          squares_.push_back({a, b, c, d});
        }
      }
    }
  }
}

int Suit::CodeIndex(const std::string& code) const {
  auto it = code_index_.find(code);
  return it == code_index_.end() ? -1 : it->second;
}

CornerId Suit::Label(const std::string& code, int i_q) const {
  SUITCAP_CHECK(i_q >= 0 && i_q < 4) << "corner index i_q must be in 0..3, got " << i_q;
  const int idx = CodeIndex(code);
  return idx < 0 ? -1 : codes_[idx].corners[i_q];
}

bool Suit::IsWellFormedCode(const std::string& code) const {
  return code.size() == 2 && alphabet_.find(code[0]) != std::string::npos &&
         alphabet_.find(code[1]) != std::string::npos;
}

std::string Suit::CornerName(CornerId id) {
  char buf[16];
  std::snprintf(buf, sizeof(buf), "C%04d", id);
  return buf;
}

}  // namespace suitcap
