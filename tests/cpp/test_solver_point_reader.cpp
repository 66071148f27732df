// The solver point reader refuses what it cannot vouch for: unknown fields, keys that are not
// model keys, a key twice, and arrays whose sizes do not match (docs/bad_input.md, "Warm
// start"). Before: all were read and left to the layout check, which matched by key.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "dercoord/errors.hpp"
#include "dercoord/model_keys.hpp"
#include "dercoord/step_io.hpp"

using namespace dercoord;
using nlohmann::json;

namespace {

json valid_point() {
  return {{"format", kSolverPointFormat}, {"layout", 1u}, {"grid", 2u},
          {"x", {1.0, 2.0}}, {"z_lo", {0.0, 0.0}}, {"z_hi", {0.0, 0.0}}, {"lambda", {0.5}},
          {"var_keys", {socp_element_key(SocpElement::Pev, 1), socp_element_key(SocpElement::Ppv, 1)}},
          {"row_keys", {socp_element_key(SocpElement::BalanceP, 0)}}};
}

std::string error_of(const json& j) {
  try {
    solver_point_from_json(j);
  } catch (const InputError& e) {
    return e.what();
  }
  return "accepted";
}

}  // namespace

TEST(SolverPointReader, RefusesUnknownFieldsDuplicateAndGarbageKeysAndSizeMismatches) {
  ASSERT_EQ(error_of(valid_point()), "accepted");
  json j = valid_point();
  j["x_typo"] = json::array();
  EXPECT_EQ(error_of(j), "warm_start.x_typo: unknown field");
  j = valid_point();
  j["var_keys"][1] = j["var_keys"][0];
  EXPECT_EQ(error_of(j), "warm_start.var_keys[1]: duplicate key (also [0])");
  j = valid_point();
  j["var_keys"][0] = 12345u;  // kind byte 0
  EXPECT_EQ(error_of(j), "warm_start.var_keys[0]: is not a model key (unknown element kind)");
  j = valid_point();
  j["row_keys"][0] = std::uint64_t{0xff} << 56;
  EXPECT_EQ(error_of(j), "warm_start.row_keys[0]: is not a model key (unknown element kind)");
  j = valid_point();
  j["var_keys"].erase(1);
  EXPECT_EQ(error_of(j), "warm_start.var_keys: has 1 entries, x has 2 (one key per entry)");
  j = valid_point();
  j["z_hi"] = {0.0};
  EXPECT_EQ(error_of(j), "warm_start.z_hi: has 1 entries, x has 2");
  j = valid_point();
  j["row_keys"] = json::array();
  EXPECT_EQ(error_of(j), "warm_start.row_keys: has 0 entries, lambda has 1 (one key per entry)");
}
