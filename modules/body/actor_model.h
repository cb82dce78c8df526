// The actor model (paper §5.1): a linear-blend-skinning body whose vertices
// are the suit's corners.
//
//   rest vertices  Ṽ   N x 3 (mm, the capture's world frame at rest; vertex i
//                      = suit corner i)
//   joints         J   M joints: a name, a parent (-1 for the one root) and a
//                      rest position (mm); joints carry no rest orientation:
//                      a joint's rotation is about its rest position in
//                      world-aligned rest axes (skinning.h)
//   weights        W   N x M, sparse, non-negative, every row sums to 1
//   rest mesh          the suit's squares as quads (vertex ids clockwise seen
//                      from outside), plus extra triangles (e.g. faces that
//                      close seams or the zipper; none yet), triangulated for
//                      the solvers by Triangles()
//
// The model suitcap builds has M = 16 joints (docs/body.md), but nothing here
// depends on that number. Shape parameters (Ṽ, J, W) are constant in time;
// the pose Θ (skinning.h) changes per frame.
//
// File format: docs/capture-format.md "Actor model" (JSON, `format:
// suitcap.actor-model`, version 1), written atomically. Every validation error
// names the file and the field, e.g.
//   actor.json: weights[12]: weights sum to 0.98, expected 1 (within 1e-06)
#pragma once

#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <array>
#include <filesystem>
#include <string>
#include <vector>

namespace suitcap {

struct ActorJoint {
  std::string name;
  int parent = -1;                                    // index into joints, -1 for the root
  Eigen::Vector3d rest_mm = Eigen::Vector3d::Zero();  // rest position (mm)
};

class ActorModel {
 public:
  // A row of W may deviate from 1 by at most this much (file validation).
  static constexpr double kWeightSumTolerance = 1e-6;

  // Builds and validates a model (Validate()); `source` names it in errors.
  ActorModel(Eigen::MatrixX3d rest_vertices, std::vector<ActorJoint> joints,
             Eigen::SparseMatrix<double, Eigen::RowMajor> weights, std::vector<std::array<int, 4>> quads,
             std::vector<std::array<int, 3>> triangles = {}, const std::string& source = "actor model");

  // Reads and validates a model file; throws Error naming the file and field.
  static ActorModel FromFile(const std::filesystem::path& path);
  // Same, from JSON text; `source` names it in errors.
  static ActorModel FromJson(const std::string& text, const std::string& source);
  // The JSON text of this model (doubles round-trip exactly).
  std::string ToJson() const;
  // Writes ToJson() atomically (util/atomic_file.h).
  void WriteFile(const std::filesystem::path& path) const;

  int num_vertices() const { return static_cast<int>(rest_.rows()); }
  int num_joints() const { return static_cast<int>(joints_.size()); }

  const Eigen::MatrixX3d& rest_vertices() const { return rest_; }
  const std::vector<ActorJoint>& joints() const { return joints_; }
  // N x M skinning weights (row-major: a vertex's influences are one row).
  const Eigen::SparseMatrix<double, Eigen::RowMajor>& weights() const { return weights_; }
  const std::vector<std::array<int, 4>>& quads() const { return quads_; }
  const std::vector<std::array<int, 3>>& extra_triangles() const { return triangles_; }

  // Joints ordered so every parent comes before its children (root first).
  const std::vector<int>& topological_order() const { return order_; }
  // Index of the joint called `name`, or -1.
  int JointIndex(const std::string& name) const;

  // The rest mesh as triangles for the solvers: each quad split along its
  // shorter rest diagonal (both halves keep the quad's orientation), then the
  // extra triangles.
  std::vector<std::array<int, 3>> Triangles() const;

  // Free-form provenance (e.g. {"builder": "suitcap.body.model_from_anny",
  // "phenotype": {...}}), kept as JSON text; "{}" if none.
  const std::string& provenance_json() const { return provenance_; }
  void set_provenance_json(std::string json_object_text);
  // Optional displacement modes (docs/body.md "Displacement modes"): the
  // rest-frame non-articulated displacements of the actor's training
  // sequence as a mean (N x 3) plus R modes (each N x 3, scaled so that a
  // training frame's coefficients have unit variance). The `laplacian`
  // inpainter predicts a frame's displacements from them before it fills the
  // rest. Empty when the model has none.
  const Eigen::MatrixX3d& mode_mean() const { return mode_mean_; }
  const std::vector<Eigen::MatrixX3d>& modes() const { return modes_; }
  // Sets them (mean N x 3, every mode N x 3, all finite); throws Error
  // otherwise. An empty mean clears them.
  void set_displacement_modes(Eigen::MatrixX3d mean, std::vector<Eigen::MatrixX3d> modes);

  // Name of the suit the vertices belong to ("" if unknown).
  const std::string& suit_name() const { return suit_name_; }
  void set_suit_name(std::string name) { suit_name_ = std::move(name); }

 private:
  // Checks sizes, finiteness, weights (non-negative, rows sum to 1, joint
  // indices in range), parents (one root, in range, no cycles) and face
  // indices; fills order_. Throws Error naming `source` and the field.
  void Validate(const std::string& source);

  Eigen::MatrixX3d rest_;
  Eigen::MatrixX3d mode_mean_;
  std::vector<Eigen::MatrixX3d> modes_;
  std::vector<ActorJoint> joints_;
  Eigen::SparseMatrix<double, Eigen::RowMajor> weights_;
  std::vector<std::array<int, 4>> quads_;
  std::vector<std::array<int, 3>> triangles_;
  std::vector<int> order_;
  std::string provenance_ = "{}";
  std::string suit_name_;
};

}  // namespace suitcap
