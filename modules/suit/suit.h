// The suit definition: which two-letter code sits in which white square and
// which corner ids bound it. File format: docs/file-formats.md#suit.
//
// Corner order (paper Fig. 5b): the four corners of a white square are listed
// clockwise as seen from outside the body, starting at the top-left of the
// upright code: i_q = 0 top-left, 1 top-right, 2 bottom-right, 3 bottom-left.
// (The paper numbers them 1..4; suitcap uses 0..3 everywhere.)
#pragma once

#include <Eigen/Core>
#include <array>
#include <filesystem>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

namespace suitcap {

// Corner id: an index in [0, num_corners).
using CornerId = int;

struct SuitCode {
  std::string code;                 // two characters from the alphabet
  std::array<CornerId, 4> corners;  // clockwise from the code's top-left
};

class Suit {
 public:
  // Reads and validates a suit file; throws Error naming the file and field
  // (e.g. "suit.json: codes[12].corners[2]: corner id 900 out of range").
  static Suit FromFile(const std::filesystem::path& path);
  // Same, from JSON text; `source` names it in errors.
  static Suit FromJson(const std::string& text, const std::string& source);

  const std::string& name() const { return name_; }
  const std::string& alphabet() const { return alphabet_; }
  int num_corners() const { return num_corners_; }
  const std::vector<SuitCode>& codes() const { return codes_; }
  const std::vector<std::array<int, 2>>& adjacent() const { return adjacent_; }
  // Every square of the checkerboard, four corner ids in cyclic order: the white (code) squares
  // first, in codes() order and corner order, then the black ones. A black square is a 4-cycle of
  // corners whose four edges are edges of four different white squares (derived at load, so a
  // suit file lists only the codes).
  const std::vector<std::array<CornerId, 4>>& squares() const { return squares_; }
  double square_size_mm() const { return square_size_mm_; }
  // Rest positions (mm) if the file gives them for every corner.
  const std::optional<std::vector<Eigen::Vector3d>>& rest_positions() const { return rest_; }

  // Index of `code` in codes(), or -1 if the suit has no such code.
  int CodeIndex(const std::string& code) const;

  // The paper's labeling function l(code, i_q): the id of corner i_q
  // (0..3, clockwise from the code's top-left) of the square carrying `code`,
  // or -1 if the suit has no such code. Throws if i_q is out of range.
  CornerId Label(const std::string& code, int i_q) const;

  // True if every character of `code` is in the alphabet and it has two.
  bool IsWellFormedCode(const std::string& code) const;

  // Corner names for trajectories ("C0123"), stable for a suit.
  static std::string CornerName(CornerId id);

 private:
  void DeriveSquares();

  std::string name_;
  std::string alphabet_;
  int num_corners_ = 0;
  double square_size_mm_ = 0;
  std::vector<SuitCode> codes_;
  std::vector<std::array<int, 2>> adjacent_;
  std::vector<std::array<CornerId, 4>> squares_;
  std::optional<std::vector<Eigen::Vector3d>> rest_;
  std::unordered_map<std::string, int> code_index_;
};

}  // namespace suitcap
