// Unit tests of the suit definition (docs/capture-format.md "Suit
// definition"): a small valid suit, the labeling function l(code, i_q), and
// one malformed file per validation rule, each naming the field.
#include "suit/suit.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "util/error.h"
#include "util/testing.h"

namespace suitcap {
namespace {

using nlohmann::json;
using suitcap::testing::Contains;
using suitcap::testing::ErrorOf;

// Three coded white squares of a small checkerboard (square 30 mm), corner
// ids row-major over the grid points they use:
//
//   0 ---- 1      2 ---- 3       AB: square (0,0), upright:     [0, 1, 5, 4]
//   |  AB  |      |  FE  |       CD: square (1,1), code turned  [6, 9, 8, 5]
//   4 ---- 5 ---- 6 ---- 7           90 deg clockwise
//          |  CD  |              FE: square (2,0), code upside  [7, 6, 2, 3]
//          8 ---- 9                  down
//
// AB-CD share corner 5 and CD-FE corner 6 (diagonal neighbours).
json ValidSuit() {
  const double xy[10][2] = {{0, 0},   {30, 0},  {60, 0},  {90, 0},  {0, 30},
                            {30, 30}, {60, 30}, {90, 30}, {30, 60}, {60, 60}};
  json corners = json::array();
  for (int i = 0; i < 10; ++i) {
    corners.push_back({{"id", i}, {"rest_mm", {xy[i][0], xy[i][1], i == 9 ? 1.5 : 0.0}}});
  }
  return json{{"format", "suitcap.suit"},
              {"version", 1},
              {"name", "tiny"},
              {"alphabet", "ABCDEF"},
              {"square_size_mm", 30.0},
              {"num_corners", 10},
              {"corners", corners},
              {"codes",
               {{{"code", "AB"}, {"corners", {0, 1, 5, 4}}},
                {{"code", "CD"}, {"corners", {6, 9, 8, 5}}},
                {{"code", "FE"}, {"corners", {7, 6, 2, 3}}}}},
              {"adjacent", {{0, 1}, {1, 2}}}};
}

Suit Parse(const json& j) { return Suit::FromJson(j.dump(), "suit.json"); }
std::string ParseError(const json& j) {
  return ErrorOf([&] { Parse(j); });
}

TEST(Suit, ReadsAValidSuit) {
  const Suit s = Parse(ValidSuit());
  EXPECT_EQ(s.name(), "tiny");
  EXPECT_EQ(s.alphabet(), "ABCDEF");
  EXPECT_EQ(s.num_corners(), 10);
  EXPECT_EQ(s.square_size_mm(), 30.0);
  ASSERT_EQ(s.codes().size(), 3u);
  EXPECT_EQ(s.codes()[1].code, "CD");
  EXPECT_EQ(s.codes()[1].corners, (std::array<CornerId, 4>{6, 9, 8, 5}));
  ASSERT_EQ(s.adjacent().size(), 2u);
  EXPECT_EQ(s.adjacent()[0], (std::array<int, 2>{0, 1}));
  EXPECT_EQ(s.adjacent()[1], (std::array<int, 2>{1, 2}));
}

// A 5 x 5 checkerboard of 6 x 6 corners (id 6 r + c), white where r + c is even, each code
// starting at a different corner (the code's orientation does not matter to the squares).
TEST(Suit, DerivesTheBlackSquaresBetweenFourWhiteOnes) {
  std::string codes;
  const std::string alphabet = "ABCDEFGHIJKLM";
  int n = 0;
  for (int r = 0; r < 5; ++r) {
    for (int c = 0; c < 5; ++c) {
      if ((r + c) % 2) continue;
      const int tl = 6 * r + c;
      const std::array<int, 4> cyc{tl, tl + 1, tl + 7, tl + 6};
      std::string ids;
      for (int i = 0; i < 4; ++i) {
        if (i) ids += ',';
        ids += std::to_string(cyc[(n + i) % 4]);
      }
      const std::string code{alphabet[n / 13], alphabet[n % 13]};
      if (!codes.empty()) codes += ',';
      codes += R"({"code": ")" + code + R"(", "corners": [)" + ids + "]}";
      ++n;
    }
  }
  const Suit s = Suit::FromJson(R"({"format": "suitcap.suit", "version": 1, "name": "board", "alphabet": ")" +
                                    alphabet + R"(", "num_corners": 36, "codes": [)" + codes + "]}",
                                "board.json");
  ASSERT_EQ(s.codes().size(), 13u);
  // The white squares as listed, then the black ones with a white square on each side: cells
  // (1, 2), (2, 1), (2, 3), (3, 2); the black cells on the border have an open side.
  ASSERT_EQ(s.squares().size(), 13u + 4u);
  for (size_t q = 0; q < 13; ++q) EXPECT_EQ(s.squares()[q], s.codes()[q].corners);
  std::vector<std::array<CornerId, 4>> black(s.squares().begin() + 13, s.squares().end());
  const std::vector<std::array<CornerId, 4>> expected = {
      {8, 9, 15, 14}, {13, 14, 20, 19}, {15, 16, 22, 21}, {20, 21, 27, 26}};
  EXPECT_EQ(black, expected);
  // A suit of diagonal squares only (sharing corners, no edges) has no black square.
  EXPECT_EQ(Parse(ValidSuit()).squares().size(), Parse(ValidSuit()).codes().size());
}

TEST(Suit, LabelIsTheLabelingFunction) {
  const Suit s = Parse(ValidSuit());
  // l(code, i_q) = corners[i_q] of that code (clockwise from its top-left).
  const std::array<std::pair<const char*, std::array<int, 4>>, 3> expected = {
      {{"AB", {0, 1, 5, 4}}, {"CD", {6, 9, 8, 5}}, {"FE", {7, 6, 2, 3}}}};
  for (const auto& [code, ids] : expected) {
    for (int i_q = 0; i_q < 4; ++i_q) EXPECT_EQ(s.Label(code, i_q), ids[i_q]) << code << " " << i_q;
  }
  // A code the suit does not have (well-formed or not) has no label.
  EXPECT_EQ(s.Label("BA", 0), -1);
  EXPECT_EQ(s.Label("ZZ", 2), -1);
  EXPECT_THROW(s.Label("AB", 4), Error);
  EXPECT_THROW(s.Label("AB", -1), Error);
  EXPECT_TRUE(Contains(ErrorOf([&] { s.Label("AB", 4); }), "got 4"));
}

TEST(Suit, CodeIndexAndWellFormedCodes) {
  const Suit s = Parse(ValidSuit());
  EXPECT_EQ(s.CodeIndex("AB"), 0);
  EXPECT_EQ(s.CodeIndex("CD"), 1);
  EXPECT_EQ(s.CodeIndex("FE"), 2);
  EXPECT_EQ(s.CodeIndex("EF"), -1);  // order matters
  EXPECT_EQ(s.CodeIndex(""), -1);
  EXPECT_TRUE(s.IsWellFormedCode("EF"));
  EXPECT_TRUE(s.IsWellFormedCode("AA"));
  EXPECT_FALSE(s.IsWellFormedCode("AG"));
  EXPECT_FALSE(s.IsWellFormedCode("A"));
  EXPECT_FALSE(s.IsWellFormedCode("ABC"));
  EXPECT_FALSE(s.IsWellFormedCode("ab"));
  EXPECT_EQ(Suit::CornerName(7), "C0007");
  EXPECT_EQ(Suit::CornerName(1234), "C1234");
}

TEST(Suit, RestPositionsOnlyWhenEveryCornerHasOne) {
  const Suit s = Parse(ValidSuit());
  ASSERT_TRUE(s.rest_positions().has_value());
  ASSERT_EQ(s.rest_positions()->size(), 10u);
  EXPECT_EQ((*s.rest_positions())[6], Eigen::Vector3d(60, 30, 0));
  EXPECT_EQ((*s.rest_positions())[9], Eigen::Vector3d(60, 60, 1.5));

  json j = ValidSuit();
  j["corners"][3].erase("rest_mm");
  EXPECT_FALSE(Parse(j).rest_positions().has_value());
  j = ValidSuit();
  j["corners"].erase(9);  // corner 9 not listed
  EXPECT_FALSE(Parse(j).rest_positions().has_value());
  j = ValidSuit();
  j.erase("corners");
  EXPECT_FALSE(Parse(j).rest_positions().has_value());
  // Corners listed in any order still land at their ids.
  j = ValidSuit();
  std::swap(j["corners"][0], j["corners"][9]);
  EXPECT_EQ((*Parse(j).rest_positions())[0], Eigen::Vector3d(0, 0, 0));
  EXPECT_EQ((*Parse(j).rest_positions())[9], Eigen::Vector3d(60, 60, 1.5));
}

TEST(Suit, FromFileReadsAndNamesMissingFile) {
  const auto dir = testing::MakeTempDir("suit");
  const auto path = dir / "suit.json";
  std::ofstream(path) << ValidSuit().dump(2);
  EXPECT_EQ(Suit::FromFile(path).codes().size(), 3u);
  const auto missing = dir / "none.json";
  EXPECT_TRUE(Contains(ErrorOf([&] { Suit::FromFile(missing); }), missing.string()));
  // Errors in a file name that file.
  std::ofstream(path) << "{ not json";
  EXPECT_TRUE(Contains(ErrorOf([&] { Suit::FromFile(path); }), path.string() + ": malformed JSON"));
  std::filesystem::remove_all(dir);
}

TEST(Suit, MalformedFilesNameTheField) {
  EXPECT_TRUE(Contains(ErrorOf([] { Suit::FromJson("{\"format\": ", "s.json"); }), "s.json: malformed JSON"));
  EXPECT_TRUE(
      Contains(ErrorOf([] { Suit::FromJson("[1, 2]", "s.json"); }), "s.json: expected a JSON object"));

  json j = ValidSuit();
  j["format"] = "suitcap.capture";
  EXPECT_TRUE(Contains(ParseError(j), "suit.json: format: expected \"suitcap.suit\""));
  j = ValidSuit();
  j.erase("format");
  EXPECT_TRUE(Contains(ParseError(j), "suit.json: format: missing field"));
  j = ValidSuit();
  j["version"] = 2;
  EXPECT_TRUE(Contains(ParseError(j), "suit.json: version: unsupported version 2"));
  j = ValidSuit();
  j["version"] = "1";
  EXPECT_TRUE(Contains(ParseError(j), "version: expected an integer"));
  j = ValidSuit();
  j.erase("num_corners");
  EXPECT_TRUE(Contains(ParseError(j), "suit.json: num_corners: missing field"));
  j = ValidSuit();
  j["num_corners"] = 0;
  EXPECT_TRUE(Contains(ParseError(j), "num_corners: must be positive"));
  j = ValidSuit();
  j["alphabet"] = "ABCA";
  EXPECT_TRUE(Contains(ParseError(j), "alphabet: characters must be unique"));
  j = ValidSuit();
  j["square_size_mm"] = -1;
  EXPECT_TRUE(Contains(ParseError(j), "square_size_mm: expected a positive number"));
}

TEST(Suit, MalformedCodesNameTheEntry) {
  json j = ValidSuit();
  j["codes"][1]["code"] = "CZ";  // Z is not in the alphabet
  std::string m = ParseError(j);
  EXPECT_TRUE(Contains(m, "suit.json: codes[1].code"));
  EXPECT_TRUE(Contains(m, "'CZ'"));

  j = ValidSuit();
  j["codes"][1]["code"] = "C";  // one character
  EXPECT_TRUE(Contains(ParseError(j), "codes[1].code"));

  j = ValidSuit();
  j["codes"][2]["code"] = "AB";
  m = ParseError(j);
  EXPECT_TRUE(Contains(m, "codes[2].code"));
  EXPECT_TRUE(Contains(m, "duplicate code 'AB'"));

  j = ValidSuit();
  j["codes"][1]["corners"][2] = 10;  // num_corners = 10: ids 0..9
  m = ParseError(j);
  EXPECT_TRUE(Contains(m, "suit.json: codes[1].corners[2]"));
  EXPECT_TRUE(Contains(m, "corner id 10 out of range"));
  j = ValidSuit();
  j["codes"][0]["corners"][0] = -1;
  EXPECT_TRUE(Contains(ParseError(j), "codes[0].corners[0]"));

  j = ValidSuit();
  j["codes"][2]["corners"] = {7, 6, 7, 3};  // corner 7 twice
  m = ParseError(j);
  EXPECT_TRUE(Contains(m, "codes[2].corners"));
  EXPECT_TRUE(Contains(m, "distinct"));

  j = ValidSuit();
  j["codes"][0]["corners"] = {0, 1, 5};
  EXPECT_TRUE(Contains(ParseError(j), "codes[0].corners: expected 4 corner ids"));

  j = ValidSuit();
  j["codes"][0].erase("corners");
  EXPECT_TRUE(Contains(ParseError(j), "codes[0].corners: missing field"));

  j = ValidSuit();
  j["codes"] = json::array();
  EXPECT_TRUE(Contains(ParseError(j), "codes: expected a non-empty array"));
}

TEST(Suit, MalformedCornersAndAdjacency) {
  json j = ValidSuit();
  j["corners"][2]["id"] = 10;
  EXPECT_TRUE(Contains(ParseError(j), "corners[2].id: corner id 10 out of range"));
  j = ValidSuit();
  j["corners"][2]["id"] = 1;
  EXPECT_TRUE(Contains(ParseError(j), "corners[2].id: duplicate corner id 1"));
  j = ValidSuit();
  j["corners"][4]["rest_mm"] = {1, 2};
  EXPECT_TRUE(Contains(ParseError(j), "corners[4].rest_mm"));
  j = ValidSuit();
  j["corners"][4]["rest_mm"][1] = "x";
  EXPECT_TRUE(Contains(ParseError(j), "corners[4].rest_mm[1]: expected a finite number"));

  // AB = {0,1,5,4} and FE = {7,6,2,3} are not neighbours.
  j = ValidSuit();
  j["adjacent"] = {{0, 1}, {1, 2}, {0, 2}};
  const std::string m = ParseError(j);
  EXPECT_TRUE(Contains(m, "suit.json: adjacent[2]"));
  EXPECT_TRUE(Contains(m, "AB and FE share no corner"));

  j = ValidSuit();
  j["adjacent"] = {{0, 0}};
  EXPECT_TRUE(Contains(ParseError(j), "adjacent[0]: code indices out of range or equal"));
  j = ValidSuit();
  j["adjacent"] = {{0, 1}, {0, 3}};
  EXPECT_TRUE(Contains(ParseError(j), "adjacent[1]: code indices out of range"));
  j = ValidSuit();
  j["adjacent"] = {{0, 1, 2}};
  EXPECT_TRUE(Contains(ParseError(j), "adjacent[0]: expected [i, j]"));
}

}  // namespace
}  // namespace suitcap
