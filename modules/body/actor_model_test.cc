// The actor-model file (docs/capture-format.md "Actor model"): a round trip
// keeps every number, the triangulation, and one malformed file per
// validation rule, each error naming the file and the field.
#include "body/actor_model.h"

#include <gtest/gtest.h>

#include <functional>
#include <nlohmann/json.hpp>

#include "body/test_models.h"
#include "util/testing.h"

namespace suitcap {
namespace {

using nlohmann::json;
using suitcap::testing::Contains;
using suitcap::testing::ErrorOf;

// Three vertices, one quad-less triangle, two joints.
json Small() {
  return json{{"format", "suitcap.actor-model"},
              {"version", 1},
              {"suit", "tiny"},
              {"num_vertices", 4},
              {"rest_vertices_mm", {{0, 0, 0}, {10, 0, 0}, {10, 10, 0}, {0, 10, 0.5}}},
              {"joints",
               {{{"name", "root"}, {"parent", -1}, {"rest_mm", {0, 0, 0}}},
                {{"name", "arm"}, {"parent", 0}, {"rest_mm", {5, 5, 0}}}}},
              {"weights", {{{0, 1.0}}, {{0, 0.25}, {1, 0.75}}, {{1, 1.0}}, {{0, 0.5}, {1, 0.5}}}},
              {"quads", {{0, 3, 2, 1}}},
              {"triangles", json::array()},
              {"provenance", {{"builder", "test"}}}};
}

std::string ParseError(const json& j) {
  return ErrorOf([&] { ActorModel::FromJson(j.dump(), "actor.json"); });
}

TEST(ActorModel, ReadsAValidFile) {
  const ActorModel m = ActorModel::FromJson(Small().dump(), "actor.json");
  EXPECT_EQ(m.num_vertices(), 4);
  EXPECT_EQ(m.num_joints(), 2);
  EXPECT_EQ(m.suit_name(), "tiny");
  EXPECT_EQ(m.joints()[1].name, "arm");
  EXPECT_EQ(m.JointIndex("arm"), 1);
  EXPECT_EQ(m.weights().coeff(1, 1), 0.75);
  EXPECT_EQ(m.topological_order(), (std::vector<int>{0, 1}));
  // The quad is split along its shorter diagonal: 0–2 is √200 mm, 1–3 is
  // √200.25 mm (vertex 3 is lifted by 0.5 mm).
  const auto tris = m.Triangles();
  ASSERT_EQ(tris.size(), 2u);
  EXPECT_EQ(tris[0], (std::array<int, 3>{0, 3, 2}));
  EXPECT_EQ(tris[1], (std::array<int, 3>{0, 2, 1}));
  EXPECT_EQ(json::parse(m.provenance_json())["builder"], "test");
}

TEST(ActorModel, WriteThenReadIsExact) {
  const ActorModel m = body_testing::StickActor();
  const auto dir = testing::MakeTempDir("actor-model");
  m.WriteFile(dir / "actor.json");
  const ActorModel r = ActorModel::FromFile(dir / "actor.json");
  EXPECT_EQ(r.rest_vertices(), m.rest_vertices());  // bit for bit
  ASSERT_EQ(r.num_joints(), m.num_joints());
  for (int j = 0; j < m.num_joints(); ++j) {
    EXPECT_EQ(r.joints()[j].name, m.joints()[j].name);
    EXPECT_EQ(r.joints()[j].parent, m.joints()[j].parent);
    EXPECT_EQ(r.joints()[j].rest_mm, m.joints()[j].rest_mm);
  }
  EXPECT_EQ(Eigen::MatrixXd(r.weights()), Eigen::MatrixXd(m.weights()));
  EXPECT_EQ(r.quads(), m.quads());
  EXPECT_EQ(r.Triangles(), m.Triangles());
  EXPECT_EQ(r.modes().size(), 0u);
  // Displacement modes round-trip too.
  ActorModel with = m;
  const int n = m.num_vertices();
  with.set_displacement_modes(Eigen::MatrixX3d::Constant(n, 3, 0.25),
                              {Eigen::MatrixX3d::Random(n, 3), Eigen::MatrixX3d::Random(n, 3)});
  with.WriteFile(dir / "actor-modes.json");
  const ActorModel rm = ActorModel::FromFile(dir / "actor-modes.json");
  EXPECT_EQ(rm.mode_mean(), with.mode_mean());
  ASSERT_EQ(rm.modes().size(), 2u);
  EXPECT_EQ(rm.modes()[1], with.modes()[1]);
}

TEST(ActorModel, MissingFileNamesThePath) {
  EXPECT_TRUE(Contains(ErrorOf([] { ActorModel::FromFile("/nonexistent/actor.json"); }),
                       "/nonexistent/actor.json: actor model file not found"));
}

TEST(ActorModel, BadFilesNameTheField) {
  struct Bad {
    std::function<void(json&)> edit;
    std::string message;
  };
  const std::vector<Bad> cases = {
      {[](json& j) { j["format"] = "suitcap.suit"; }, "actor.json: format: expected \"suitcap.actor-model\""},
      {[](json& j) { j["version"] = 2; }, "actor.json: version: unsupported version 2"},
      {[](json& j) { j.erase("weights"); }, "actor.json: weights: missing field"},
      {[](json& j) { j["num_vertices"] = 5; }, "actor.json: rest_vertices_mm: expected 5 entries, got 4"},
      {[](json& j) {
         j["rest_vertices_mm"][2] = {1, 2};
       },
       "actor.json: rest_vertices_mm[2]: expected 3 entries"},
      {[](json& j) { j["rest_vertices_mm"][1][2] = nullptr; },
       "actor.json: rest_vertices_mm[1][2]: expected a finite number"},
      {[](json& j) { j["joints"][1]["rest_mm"][0] = 1e308 * 10; },  // inf
       "actor.json: joints[1].rest_mm[0]: expected a finite number"},
      {[](json& j) {
         j["weights"][1] = {{0, -0.25}, {1, 1.25}};
       },
       "actor.json: weights[1] joint 0: negative weight"},
      {[](json& j) {
         j["weights"][3] = {{0, 0.5}, {1, 0.49}};
       },
       "actor.json: weights[3]: weights sum to 0.99, expected 1 (within 1e-06)"},
      {[](json& j) { j["weights"][0] = json::array(); }, "actor.json: weights[0]: weights sum to 0"},
      {[](json& j) {
         j["weights"][2] = {{2, 1.0}};
       },
       "actor.json: weights[2][0][0]: joint 2 out of range [0, 2)"},
      {[](json& j) {
         j["weights"][2] = {{1, 0.5}, {1, 0.5}};
       },
       "actor.json: weights[2][1][0]: joint 1 repeated"},
      {[](json& j) { j["weights"].erase(3); }, "actor.json: weights: expected 4 entries, got 3"},
      {[](json& j) { j["joints"][0]["parent"] = 1; }, "actor.json: joints: no root joint (parent -1)"},
      {[](json& j) { j["joints"][1]["parent"] = -1; }, "actor.json: joints[1].parent: a second root"},
      {[](json& j) { j["joints"][1]["parent"] = 7; }, "actor.json: joints[1].parent: parent 7 out of range"},
      {[](json& j) { j["joints"][1]["parent"] = 1; },
       "actor.json: joints[1].parent: a joint cannot be its own parent"},
      {[](json& j) { j["joints"][1]["name"] = "root"; },
       "actor.json: joints[1].name: duplicate joint name 'root'"},
      {[](json& j) { j["quads"][0][2] = 4; }, "actor.json: quads[0][2]: vertex 4 out of range [0, 4)"},
      {[](json& j) { j["quads"][0][2] = 0; }, "actor.json: quads[0]: vertex 0 repeated"},
      {[](json& j) {
         j["triangles"] = {{0, 1, -1}};
       },
       "actor.json: triangles[0][2]: vertex -1 out of range"},
      {[](json& j) {
         j["quads"][0] = {0, 1, 2};
       },
       "actor.json: quads[0]: expected 4 entries, got 3"},
      {[](json& j) { j["displacement_modes"] = 3; }, "actor.json: displacement_modes: expected an object"},
      {[](json& j) {
         j["displacement_modes"] = {{"modes_mm", json::array()}};
       },
       "actor.json: displacement_modes.mean_mm: missing field"},
      {[](json& j) {
         j["displacement_modes"] = {{"mean_mm", {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}}},
                                    {"modes_mm", json::array()}};
       },
       "actor.json: displacement_modes.mean_mm: expected 4 entries, got 3"},
      {[](json& j) {
         const json z = {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}, {0, 0, 0}};
         j["displacement_modes"] = {{"mean_mm", z},
                                    {"modes_mm", {z, {{0, 0, 0}, {0, 0, 0}, {0, 0}, {0, 0, 0}}}}};
       },
       "actor.json: displacement_modes.modes_mm[1][2]: expected 3 entries"},
  };
  for (const Bad& b : cases) {
    json j = Small();
    b.edit(j);
    EXPECT_TRUE(Contains(ParseError(j), b.message));
  }
  // A three-joint cycle that does not pass through the root.
  json j = Small();
  j["joints"].push_back({{"name", "a"}, {"parent", 3}, {"rest_mm", {0, 0, 0}}});
  j["joints"].push_back({{"name", "b"}, {"parent", 2}, {"rest_mm", {0, 0, 0}}});
  EXPECT_TRUE(Contains(ParseError(j), "actor.json: joints[2].parent: the parent chain has a cycle"));
  // NaN is not JSON (Python's json.dumps writes it unless allow_nan=False).
  std::string text = Small().dump();
  text.replace(text.find("[10,0,0]") + 1, 2, "NaN");
  EXPECT_TRUE(Contains(ErrorOf([&] { ActorModel::FromJson(text, "actor.json"); }),
                       "actor.json: malformed JSON (NaN and Infinity are not JSON numbers)"));
}

}  // namespace
}  // namespace suitcap
