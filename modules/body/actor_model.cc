#include "body/actor_model.h"

#include <cmath>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "util/atomic_file.h"
#include "util/error.h"

namespace suitcap {
namespace {

using nlohmann::json;

constexpr const char* kFormat = "suitcap.actor-model";
constexpr int kVersion = 1;

const json& Require(const json& obj, const char* key, const std::string& src,
                    const std::string& prefix = "") {
  if (!obj.is_object() || !obj.contains(key)) ThrowInputError(src, prefix + key, "missing field");
  return obj.at(key);
}

const json& RequireArray(const json& v, const std::string& src, const std::string& field, size_t size = 0) {
  if (!v.is_array()) ThrowInputError(src, field, "expected an array");
  if (size > 0 && v.size() != size) {
    ThrowInputError(src, field,
                    "expected " + std::to_string(size) + " entries, got " + std::to_string(v.size()));
  }
  return v;
}

int RequireInt(const json& v, const std::string& src, const std::string& field) {
  if (!v.is_number_integer()) ThrowInputError(src, field, "expected an integer");
  return v.get<int>();
}

double RequireFinite(const json& v, const std::string& src, const std::string& field) {
  if (!v.is_number()) ThrowInputError(src, field, "expected a finite number");
  const double x = v.get<double>();
  if (!std::isfinite(x)) ThrowInputError(src, field, "expected a finite number");
  return x;
}

Eigen::Vector3d RequireVec3(const json& v, const std::string& src, const std::string& field) {
  RequireArray(v, src, field, 3);
  Eigen::Vector3d out;
  for (int k = 0; k < 3; ++k) out[k] = RequireFinite(v[k], src, field + "[" + std::to_string(k) + "]");
  return out;
}

template <size_t K>
std::array<int, K> RequireFace(const json& v, const std::string& src, const std::string& field) {
  RequireArray(v, src, field, K);
  std::array<int, K> out;
  for (size_t k = 0; k < K; ++k) out[k] = RequireInt(v[k], src, field + "[" + std::to_string(k) + "]");
  return out;
}

std::string Field(const std::string& name, size_t i) { return name + "[" + std::to_string(i) + "]"; }

std::string Num(double x) {
  std::ostringstream s;
  s.precision(10);
  s << x;
  return s.str();
}

}  // namespace

ActorModel::ActorModel(Eigen::MatrixX3d rest_vertices, std::vector<ActorJoint> joints,
                       Eigen::SparseMatrix<double, Eigen::RowMajor> weights,
                       std::vector<std::array<int, 4>> quads, std::vector<std::array<int, 3>> triangles,
                       const std::string& source)
    : rest_(std::move(rest_vertices)),
      joints_(std::move(joints)),
      weights_(std::move(weights)),
      quads_(std::move(quads)),
      triangles_(std::move(triangles)) {
  weights_.makeCompressed();
  Validate(source);
}

void ActorModel::Validate(const std::string& src) {
  const int n = num_vertices();
  const int m = num_joints();
  if (n <= 0) ThrowInputError(src, "rest_vertices_mm", "the model has no vertices");
  if (m <= 0) ThrowInputError(src, "joints", "the model has no joints");
  for (int i = 0; i < n; ++i) {
    if (!rest_.row(i).allFinite()) ThrowInputError(src, Field("rest_vertices_mm", i), "not finite");
  }
  // Joints: finite positions, parents in range, exactly one root, no cycles.
  int root = -1;
  std::set<std::string> names;
  for (int j = 0; j < m; ++j) {
    const ActorJoint& jt = joints_[j];
    const std::string f = Field("joints", j);
    if (jt.name.empty()) ThrowInputError(src, f + ".name", "empty joint name");
    if (!names.insert(jt.name).second)
      ThrowInputError(src, f + ".name", "duplicate joint name '" + jt.name + "'");
    if (!jt.rest_mm.allFinite()) ThrowInputError(src, f + ".rest_mm", "not finite");
    if (jt.parent == -1) {
      if (root >= 0) {
        ThrowInputError(src, f + ".parent",
                        "a second root (joint " + std::to_string(root) + " is already the root)");
      }
      root = j;
    } else if (jt.parent < 0 || jt.parent >= m) {
      ThrowInputError(
          src, f + ".parent",
          "parent " + std::to_string(jt.parent) + " out of range [-1, " + std::to_string(m) + ")");
    } else if (jt.parent == j) {
      ThrowInputError(src, f + ".parent", "a joint cannot be its own parent");
    }
  }
  if (root < 0) ThrowInputError(src, "joints", "no root joint (parent -1)");
  for (int j = 0; j < m; ++j) {
    int k = j;
    for (int steps = 0; k != -1; ++steps) {
      if (steps > m) ThrowInputError(src, Field("joints", j) + ".parent", "the parent chain has a cycle");
      k = joints_[k].parent;
    }
  }
  // Topological order: breadth-first from the root.
  order_.assign(1, root);
  for (size_t q = 0; q < order_.size(); ++q) {
    for (int j = 0; j < m; ++j)
      if (joints_[j].parent == order_[q]) order_.push_back(j);
  }
  // Weights.
  if (weights_.rows() != n || weights_.cols() != m) {
    ThrowInputError(src, "weights",
                    "expected " + std::to_string(n) + " x " + std::to_string(m) + " weights, got " +
                        std::to_string(weights_.rows()) + " x " + std::to_string(weights_.cols()));
  }
  for (int i = 0; i < n; ++i) {
    double sum = 0;
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(weights_, i); it; ++it) {
      const std::string f = Field("weights", i) + " joint " + std::to_string(it.col());
      if (!std::isfinite(it.value())) ThrowInputError(src, f, "weight not finite");
      if (it.value() < 0) ThrowInputError(src, f, "negative weight " + Num(it.value()));
      sum += it.value();
    }
    if (!(std::abs(sum - 1.0) <= kWeightSumTolerance)) {
      ThrowInputError(
          src, Field("weights", i),
          "weights sum to " + Num(sum) + ", expected 1 (within " + Num(kWeightSumTolerance) + ")");
    }
  }
  // Faces.
  auto check_face = [&](const auto& face, const std::string& f) {
    for (size_t k = 0; k < face.size(); ++k) {
      if (face[k] < 0 || face[k] >= n) {
        ThrowInputError(src, f + "[" + std::to_string(k) + "]",
                        "vertex " + std::to_string(face[k]) + " out of range [0, " + std::to_string(n) + ")");
      }
      for (size_t l = 0; l < k; ++l) {
        if (face[l] == face[k]) ThrowInputError(src, f, "vertex " + std::to_string(face[k]) + " repeated");
      }
    }
  };
  for (size_t q = 0; q < quads_.size(); ++q) check_face(quads_[q], Field("quads", q));
  for (size_t t = 0; t < triangles_.size(); ++t) check_face(triangles_[t], Field("triangles", t));
}

int ActorModel::JointIndex(const std::string& name) const {
  for (int j = 0; j < num_joints(); ++j)
    if (joints_[j].name == name) return j;
  return -1;
}

std::vector<std::array<int, 3>> ActorModel::Triangles() const {
  std::vector<std::array<int, 3>> out;
  out.reserve(2 * quads_.size() + triangles_.size());
  for (const auto& q : quads_) {
    const double d02 = (rest_.row(q[0]) - rest_.row(q[2])).squaredNorm();
    const double d13 = (rest_.row(q[1]) - rest_.row(q[3])).squaredNorm();
    if (d02 <= d13) {
      out.push_back({q[0], q[1], q[2]});
      out.push_back({q[0], q[2], q[3]});
    } else {
      out.push_back({q[0], q[1], q[3]});
      out.push_back({q[1], q[2], q[3]});
    }
  }
  out.insert(out.end(), triangles_.begin(), triangles_.end());
  return out;
}

void ActorModel::set_provenance_json(std::string text) {
  json doc;
  try {
    doc = json::parse(text);
  } catch (const json::parse_error& e) {
    throw Error(std::string("actor model provenance: malformed JSON: ") + e.what());
  }
  if (!doc.is_object()) throw Error("actor model provenance: expected a JSON object");
  provenance_ = doc.dump();
}

ActorModel ActorModel::FromFile(const std::filesystem::path& path) {
  if (!std::filesystem::exists(path)) ThrowInputError(path.string(), "", "actor model file not found");
  return FromJson(ReadFile(path), path.string());
}

ActorModel ActorModel::FromJson(const std::string& text, const std::string& src) {
  json doc;
  try {
    doc = json::parse(text);
  } catch (const json::parse_error& e) {
    ThrowInputError(src, "",
                    std::string("malformed JSON (NaN and Infinity are not JSON numbers): ") + e.what());
  }
  if (!doc.is_object()) ThrowInputError(src, "", "expected a JSON object");
  if (Require(doc, "format", src) != kFormat) {
    ThrowInputError(src, "format", std::string("expected \"") + kFormat + "\"");
  }
  const int version = RequireInt(Require(doc, "version", src), src, "version");
  if (version != kVersion) {
    ThrowInputError(src, "version",
                    "unsupported version " + std::to_string(version) + " (this build reads " +
                        std::to_string(kVersion) + ")");
  }
  const int n = RequireInt(Require(doc, "num_vertices", src), src, "num_vertices");
  if (n <= 0) ThrowInputError(src, "num_vertices", "must be positive");

  const json& jr = RequireArray(Require(doc, "rest_vertices_mm", src), src, "rest_vertices_mm", n);
  Eigen::MatrixX3d rest(n, 3);
  for (int i = 0; i < n; ++i) rest.row(i) = RequireVec3(jr[i], src, Field("rest_vertices_mm", i)).transpose();

  const json& jj = RequireArray(Require(doc, "joints", src), src, "joints");
  std::vector<ActorJoint> joints(jj.size());
  for (size_t j = 0; j < jj.size(); ++j) {
    const std::string f = Field("joints", j);
    if (!jj[j].is_object()) ThrowInputError(src, f, "expected an object");
    const json& name = Require(jj[j], "name", src, f + ".");
    if (!name.is_string()) ThrowInputError(src, f + ".name", "expected a string");
    joints[j].name = name.get<std::string>();
    joints[j].parent = RequireInt(Require(jj[j], "parent", src, f + "."), src, f + ".parent");
    joints[j].rest_mm = RequireVec3(Require(jj[j], "rest_mm", src, f + "."), src, f + ".rest_mm");
  }
  const int m = static_cast<int>(joints.size());

  const json& jw = RequireArray(Require(doc, "weights", src), src, "weights", n);
  std::vector<Eigen::Triplet<double>> trip;
  for (int i = 0; i < n; ++i) {
    const std::string f = Field("weights", i);
    RequireArray(jw[i], src, f);
    std::set<int> seen;
    for (size_t k = 0; k < jw[i].size(); ++k) {
      const std::string fk = f + "[" + std::to_string(k) + "]";
      RequireArray(jw[i][k], src, fk, 2);
      const int j = RequireInt(jw[i][k][0], src, fk + "[0]");
      if (j < 0 || j >= m) {
        ThrowInputError(src, fk + "[0]",
                        "joint " + std::to_string(j) + " out of range [0, " + std::to_string(m) + ")");
      }
      if (!seen.insert(j).second)
        ThrowInputError(src, fk + "[0]", "joint " + std::to_string(j) + " repeated");
      trip.emplace_back(i, j, RequireFinite(jw[i][k][1], src, fk + "[1]"));
    }
  }
  Eigen::SparseMatrix<double, Eigen::RowMajor> w(n, m);
  w.setFromTriplets(trip.begin(), trip.end());

  std::vector<std::array<int, 4>> quads;
  if (doc.contains("quads")) {
    const json& jq = RequireArray(doc.at("quads"), src, "quads");
    for (size_t q = 0; q < jq.size(); ++q) quads.push_back(RequireFace<4>(jq[q], src, Field("quads", q)));
  }
  std::vector<std::array<int, 3>> tris;
  if (doc.contains("triangles")) {
    const json& jt = RequireArray(doc.at("triangles"), src, "triangles");
    for (size_t t = 0; t < jt.size(); ++t) tris.push_back(RequireFace<3>(jt[t], src, Field("triangles", t)));
  }

  ActorModel model(std::move(rest), std::move(joints), std::move(w), std::move(quads), std::move(tris), src);
  if (doc.contains("suit")) {
    if (!doc.at("suit").is_string()) ThrowInputError(src, "suit", "expected a string");
    model.suit_name_ = doc.at("suit").get<std::string>();
  }
  if (doc.contains("provenance")) {
    if (!doc.at("provenance").is_object()) ThrowInputError(src, "provenance", "expected an object");
    model.provenance_ = doc.at("provenance").dump();
  }
  if (doc.contains("displacement_modes")) {
    const json& jd = doc.at("displacement_modes");
    if (!jd.is_object()) ThrowInputError(src, "displacement_modes", "expected an object");
    auto field = [&](const json& v, const std::string& f) {
      RequireArray(v, src, f, n);
      Eigen::MatrixX3d out(n, 3);
      for (int i = 0; i < n; ++i) out.row(i) = RequireVec3(v[i], src, Field(f, i)).transpose();
      return out;
    };
    Eigen::MatrixX3d mean =
        field(Require(jd, "mean_mm", src, "displacement_modes."), "displacement_modes.mean_mm");
    const json& jm =
        RequireArray(Require(jd, "modes_mm", src, "displacement_modes."), src, "displacement_modes.modes_mm");
    std::vector<Eigen::MatrixX3d> modes;
    for (size_t r = 0; r < jm.size(); ++r)
      modes.push_back(field(jm[r], Field("displacement_modes.modes_mm", r)));
    model.mode_mean_ = std::move(mean);
    model.modes_ = std::move(modes);
  }
  return model;
}

void ActorModel::set_displacement_modes(Eigen::MatrixX3d mean, std::vector<Eigen::MatrixX3d> modes) {
  if (mean.size() == 0) {
    mode_mean_.resize(0, 3);
    modes_.clear();
    return;
  }
  if (mean.rows() != num_vertices() || !mean.allFinite())
    throw Error("displacement modes: the mean must be " + std::to_string(num_vertices()) + " x 3 and finite");
  for (size_t r = 0; r < modes.size(); ++r) {
    if (modes[r].rows() != num_vertices() || !modes[r].allFinite()) {
      throw Error("displacement modes: mode " + std::to_string(r) + " must be " +
                  std::to_string(num_vertices()) + " x 3 and finite");
    }
  }
  mode_mean_ = std::move(mean);
  modes_ = std::move(modes);
}

std::string ActorModel::ToJson() const {
  json doc;
  doc["format"] = kFormat;
  doc["version"] = kVersion;
  doc["suit"] = suit_name_;
  doc["num_vertices"] = num_vertices();
  json rest = json::array();
  for (int i = 0; i < num_vertices(); ++i) rest.push_back({rest_(i, 0), rest_(i, 1), rest_(i, 2)});
  doc["rest_vertices_mm"] = std::move(rest);
  json joints = json::array();
  for (const ActorJoint& j : joints_) {
    joints.push_back(
        {{"name", j.name}, {"parent", j.parent}, {"rest_mm", {j.rest_mm.x(), j.rest_mm.y(), j.rest_mm.z()}}});
  }
  doc["joints"] = std::move(joints);
  json weights = json::array();
  for (int i = 0; i < num_vertices(); ++i) {
    json row = json::array();
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(weights_, i); it; ++it) {
      row.push_back({static_cast<int>(it.col()), it.value()});
    }
    weights.push_back(std::move(row));
  }
  doc["weights"] = std::move(weights);
  doc["quads"] = quads_;
  doc["triangles"] = triangles_;
  doc["provenance"] = json::parse(provenance_);
  if (mode_mean_.size() > 0) {
    auto rows = [](const Eigen::MatrixX3d& a) {
      json out = json::array();
      for (Eigen::Index i = 0; i < a.rows(); ++i) out.push_back({a(i, 0), a(i, 1), a(i, 2)});
      return out;
    };
    json modes = json::array();
    for (const Eigen::MatrixX3d& b : modes_) modes.push_back(rows(b));
    doc["displacement_modes"] = {{"mean_mm", rows(mode_mean_)}, {"modes_mm", std::move(modes)}};
  }
  return doc.dump() + "\n";
}

void ActorModel::WriteFile(const std::filesystem::path& path) const { WriteFileAtomic(path, ToJson()); }

}  // namespace suitcap
