// Model's names and parameters: rename() and set_parameter() change a clone's info, checked.
#include "nmpc/model/model.hpp"

#include <gtest/gtest.h>

namespace nmpc {
namespace {

TEST(ModelInfo, RenameChangesOnlyTheNamesAndChecksTheCounts) {
  std::unique_ptr<Model> m = make_builtin_model("cstr");
  const ModelInfo before = m->info();
  m->rename({"conc", "temp", "level"}, {"Tc", "F"});
  EXPECT_EQ(m->info().state_names, (std::vector<std::string>{"conc", "temp", "level"}));
  EXPECT_EQ(m->info().control_names, (std::vector<std::string>{"Tc", "F"}));
  EXPECT_EQ(m->info().state_units, before.state_units);
  EXPECT_EQ(m->info().parameter_values, before.parameter_values);
  // A clone keeps the names; the dynamics are unchanged.
  EXPECT_EQ(m->clone()->info().state_names, m->info().state_names);
  const std::unique_ptr<Model> original = make_builtin_model("cstr");
  Vector x(3), u(2), a(3), b(3);
  x << 0.5, 320.0, 0.6;
  u << 300.0, 0.1;
  ASSERT_TRUE(m->eval(x, u, a));
  ASSERT_TRUE(original->eval(x, u, b));
  EXPECT_EQ(a, b);

  try {
    m->rename({"a", "b"}, {"Tc", "F"});
    FAIL() << "a wrong count was accepted";
  } catch (const SetupError& e) {
    EXPECT_STREQ(e.what(), "state_names: expected 3 names, got 2");
  }
  try {
    m->rename({"a", "b", "c"}, {"Tc", ""});
    FAIL() << "an empty name was accepted";
  } catch (const SetupError& e) {
    EXPECT_STREQ(e.what(), "control_names[2]: must not be empty");
  }
  EXPECT_EQ(m->info().state_names, (std::vector<std::string>{"conc", "temp", "level"}));  // unchanged
}

}  // namespace
}  // namespace nmpc
