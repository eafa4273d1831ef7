// The scenario's moving reference: [[reference.changes]] (a key left out keeps its value) and
// [reference] file (a CSV table beside the scenario file, never outside its folder).
#include "nmpc/scenario/scenario.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <unistd.h>

namespace nmpc {
namespace {

namespace fs = std::filesystem;

const char* kBase = R"(
model = "van-der-pol"
Ts = 0.25
N = 10
steps = 5
x0 = [0.0, 1.0]
[cost]
Q = [1.0, 1.0]
R = [1.0]
xs = [0.1, 0.2]
us = [0.3]
)";

// A fresh folder under the build's temporary directory, removed at the end of the test.
struct Folder {
  fs::path path;
  Folder() {
    path = fs::temp_directory_path() / ("nmpc_reference_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~Folder() { fs::remove_all(path); }
  fs::path write(const std::string& name, const std::string& text) const {
    const fs::path p = path / name;
    fs::create_directories(p.parent_path());
    std::ofstream(p) << text;
    return p;
  }
};

std::string error_of(const fs::path& scenario) {
  try {
    load_scenario(scenario);
  } catch (const ScenarioError& e) {
    return e.what();
  }
  return "accepted";
}

TEST(ScenarioReference, NoReferenceTableIsConstant) {
  const Scenario s = parse_scenario(kBase, "base.toml");
  EXPECT_TRUE(s.problem.reference.empty());
}

TEST(ScenarioReference, ChangesKeepWhatTheyLeaveOut) {
  const Scenario s = parse_scenario(kBase + std::string(R"(
[[reference.changes]]
t = 1.0
xs = [0.0, 0.5]
[[reference.changes]]
t = 2.0
us = [0.5]
)"),
                                    "changes.toml");
  const ReferenceSchedule& r = s.problem.reference;
  ASSERT_EQ(r.kind(), ReferenceSchedule::Kind::Changes);
  Vector xs(2), us(1);
  r.evaluate(0.5, xs, us);
  EXPECT_EQ(xs, (Vector(2) << 0.1, 0.2).finished());  // [cost] xs, us before the first change
  EXPECT_EQ(us[0], 0.3);
  r.evaluate(1.0, xs, us);
  EXPECT_EQ(xs, (Vector(2) << 0.0, 0.5).finished());
  EXPECT_EQ(us[0], 0.3);  // us left out: kept
  r.evaluate(2.0, xs, us);
  EXPECT_EQ(xs, (Vector(2) << 0.0, 0.5).finished());  // xs left out: kept
  EXPECT_EQ(us[0], 0.5);
}

TEST(ScenarioReference, CsvTableIsReadByColumnName) {
  Folder dir;
  // Columns in another order than the model's: matched by name; blanks and CRLF tolerated.
  dir.write("data/ref.csv", "t, x2 ,u,x1\r\n0.0,0.0,0.0,0.0\r\n\r\n2.0,1.0,0.5,-1.0\r\n");
  const fs::path sc = dir.write("s.toml", kBase + std::string("[reference]\nfile = \"data/ref.csv\"\n"));
  const Scenario s = load_scenario(sc);
  const ReferenceSchedule& r = s.problem.reference;
  ASSERT_EQ(r.kind(), ReferenceSchedule::Kind::Table);
  Vector xs(2), us(1);
  r.evaluate(1.0, xs, us);
  EXPECT_DOUBLE_EQ(xs[0], -0.5);
  EXPECT_DOUBLE_EQ(xs[1], 0.5);
  EXPECT_DOUBLE_EQ(us[0], 0.25);
  r.evaluate(9.0, xs, us);
  EXPECT_EQ(xs, (Vector(2) << -1.0, 1.0).finished());
}

TEST(ScenarioReference, CsvIsPartOfTheScenariosDigest) {
  Folder dir;
  const fs::path sc = dir.write("s.toml", kBase + std::string("[reference]\nfile = \"ref.csv\"\n"));
  dir.write("ref.csv", "t,x1,x2,u\n0,0,0,0\n");
  const std::string a = load_scenario(sc).source_digest;
  dir.write("ref.csv", "t,x1,x2,u\n0,0,0.5,0\n");
  EXPECT_NE(load_scenario(sc).source_digest, a);  // a sweep resumed with another table is refused
}

TEST(ScenarioReference, CsvOutsideTheScenarioFolderIsRefused) {
  Folder dir;
  dir.write("outside.csv", "t,x1,x2,u\n0,0,0,0\n");
  const fs::path sc = dir.write("inner/s.toml", kBase + std::string("[reference]\nfile = \"../outside.csv\"\n"));
  EXPECT_NE(error_of(sc).find("must not leave the scenario file's folder"), std::string::npos) << error_of(sc);
  // A symbolic link inside the folder that points out of it is refused too.
  fs::create_symlink(dir.path / "outside.csv", dir.path / "inner" / "link.csv");
  const fs::path linked = dir.write("inner/l.toml", kBase + std::string("[reference]\nfile = \"link.csv\"\n"));
  EXPECT_NE(error_of(linked).find("leads out of the scenario file's folder"), std::string::npos) << error_of(linked);
  const fs::path absolute =
      dir.write("inner/a.toml", kBase + std::string("[reference]\nfile = \"") + (dir.path / "outside.csv").string() + "\"\n");
  EXPECT_NE(error_of(absolute).find("must be a path relative"), std::string::npos) << error_of(absolute);
}

TEST(ScenarioReference, OversizedCsvIsRefused) {
  Folder dir;
  std::string big = "t,x1,x2,u\n";
  for (int i = 0; i < 2000; ++i) big += std::to_string(i) + ",0,0,0\n";
  dir.write("big.csv", big);
  const fs::path sc = dir.write("s.toml", kBase + std::string("[reference]\nfile = \"big.csv\"\n"));
  ScenarioLimits limits;
  limits.max_file_bytes = 4096;
  try {
    load_scenario(sc, limits);
    ADD_FAILURE() << "an oversized reference file was accepted";
  } catch (const ScenarioError& e) {
    EXPECT_NE(std::string(e.what()).find("exceeds the limit of 4096"), std::string::npos) << e.what();
  }
}

TEST(ScenarioReference, ShippedSetpointChangeIsASteadyState) {
  const Scenario s = load_scenario(std::string(NMPC_SOURCE_DIR) + "/examples/cstr_setpoint_change.toml");
  ASSERT_EQ(s.problem.reference.kind(), ReferenceSchedule::Kind::Changes);
  Vector xs(3), us(2), xdot(3);
  s.problem.reference.evaluate(s.problem.reference.times().back(), xs, us);
  ASSERT_TRUE(s.problem.model->eval(xs, us, xdot));
  // c' and T' vanish to the digits written (c to 1e-12 of 1, T to 1e-9 of 300: residuals ~1e-9).
  EXPECT_LT(std::abs(xdot[0]), 1e-8);
  EXPECT_LT(std::abs(xdot[1]), 1e-6);
  EXPECT_EQ(xdot[2], 0.0);
  EXPECT_GE(us[0], s.problem.u_min[0]);
  EXPECT_LE(us[0], s.problem.u_max[0]);
}

}  // namespace
}  // namespace nmpc
