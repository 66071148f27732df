// Tests of dercoord_cli: the hand-computed two-bus feeder, exit codes, stderr, output files.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "dercoord/case_io.hpp"

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

const std::string kCli = DERCOORD_CLI_PATH;
const std::string kData = DERCOORD_TEST_DATA_DIR;
const std::string kTwoBus = kData + "/cases/two_bus/case.json";
const std::string kThreeBus = kData + "/cases/three_bus/case.json";

std::string read_text(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

std::string quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

struct CliRun {
  int code = -1;
  std::string out, err;
};

/// A fresh directory per test, removed at the end.
class CliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (kCli.empty()) GTEST_SKIP() << "dercoord_cli is not built";
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() /
           ("dercoord_cli_test_" + std::to_string(::getpid()) + "_" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }

  /// Runs the CLI; with `piped_input`, that file reaches it through a pipe on stdin (which,
  /// unlike a file, can be read only once).
  CliRun run(const std::vector<std::string>& args, const std::string& piped_input = "") const {
    std::string cmd = piped_input.empty() ? quote(kCli) : "cat " + quote(piped_input) + " | " + quote(kCli);
    for (const auto& a : args) cmd += " " + quote(a);
    const fs::path out = dir_ / "stdout.txt", err = dir_ / "stderr.txt";
    cmd += " >" + quote(out.string()) + " 2>" + quote(err.string());
    const int status = std::system(cmd.c_str());
    CliRun r;
    r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    r.out = read_text(out);
    r.err = read_text(err);
    fs::remove(out);
    fs::remove(err);
    return r;
  }

  /// The error line: exactly one line, with the program's prefix.
  static void expect_one_error_line(const CliRun& r, const std::string& contains) {
    EXPECT_EQ(r.err.rfind("dercoord_cli: error: ", 0), 0u) << r.err;
    ASSERT_FALSE(r.err.empty());
    EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << "not one line: " << r.err;
    EXPECT_NE(r.err.find(contains), std::string::npos) << r.err;
  }

  fs::path dir_;
};

// The two-bus feeder by hand. Base 1 MVA, 0.4 kV: z_base = 0.16 ohm, so z = 0.1 / 0.16 =
// 0.625 pu (purely resistive), p = 0.01 pu at pf 1. With V0 = 1 and a real current,
// V0 = V + r p / V, i.e. V^2 - V + r p = 0: V = (1 + sqrt(1 - 4 r p)) / 2.
TEST_F(CliTest, TwoBusMatchesTheHandComputedVoltage) {
  const CliRun r = run({"--power-flow", kTwoBus});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(r.err.empty()) << r.err;
  const json j = json::parse(r.out);
  const double rpu = 0.1 / (0.4 * 0.4 / 1.0), p = 10.0 / 1000.0;
  const double v = (1.0 + std::sqrt(1.0 - 4.0 * rpu * p)) / 2.0;
  const double i_pu = p / v;
  const double i_base_a = 1000.0 / (std::sqrt(3.0) * 0.4);
  EXPECT_NEAR(j["nodes"]["1"]["vm_pu"].get<double>(), v, 1e-9);
  EXPECT_NEAR(j["nodes"]["1"]["va_deg"].get<double>(), 0.0, 1e-9);
  EXPECT_NEAR(j["nodes"]["0"]["vm_pu"].get<double>(), 1.0, 1e-12);
  const json& line = j["lines"]["0"];
  EXPECT_NEAR(line["i_from_a"].get<double>(), i_pu * i_base_a, 1e-6);
  EXPECT_NEAR(line["i_to_a"].get<double>(), i_pu * i_base_a, 1e-6);
  EXPECT_NEAR(line["loading_percent"].get<double>(), i_pu * i_base_a / 100.0 * 100.0, 1e-6);
  EXPECT_NEAR(line["p_from_kw"].get<double>(), 1000.0 * i_pu, 1e-6);   // V0 I
  EXPECT_NEAR(line["p_to_kw"].get<double>(), -10.0, 1e-6);             // delivered to the load
  const json& s = j["summary"];
  EXPECT_EQ(s["status"], "converged");
  EXPECT_NEAR(s["losses_kw"].get<double>(), 1000.0 * rpu * i_pu * i_pu, 1e-6);
  EXPECT_NEAR(s["p_slack_kw"].get<double>(), 1000.0 * i_pu, 1e-6);
  EXPECT_NEAR(s["q_slack_kvar"].get<double>(), 0.0, 1e-9);
  EXPECT_NEAR(s["min_vm_pu"].get<double>(), v, 1e-9);
  EXPECT_TRUE(s["violations"].empty());
  EXPECT_EQ(j["case"], "two_bus");
}

TEST_F(CliTest, OutputIsPrettyPrintedWithTwoSpaces) {
  const CliRun r = run({"--power-flow", kTwoBus});
  ASSERT_EQ(r.code, 0);
  EXPECT_EQ(r.out, json::parse(r.out).dump(2) + "\n");
}

TEST_F(CliTest, ViolationsStillExitZero) {
  const CliRun r = run({"--power-flow", kTwoBus, "--v-min", "0.995", "--loading-max", "10"});
  ASSERT_EQ(r.code, 0) << r.err;
  const json v = json::parse(r.out)["summary"]["violations"];
  ASSERT_EQ(v.size(), 2u);
  EXPECT_EQ(v[0]["kind"], "under_voltage");
  EXPECT_EQ(v[0]["element"], "node");
  EXPECT_EQ(v[0]["id"], 1);
  EXPECT_EQ(v[0]["limit"], 0.995);
  EXPECT_EQ(v[1]["kind"], "overloading");
  EXPECT_EQ(v[1]["element"], "line");
  EXPECT_EQ(v[1]["limit"], 10.0);
}

TEST_F(CliTest, OptionsAcceptTheEqualsForm) {
  const CliRun r = run({"--power-flow", "--v-max=0.999", kTwoBus});
  ASSERT_EQ(r.code, 0) << r.err;
  // The slack is not checked; the load node at 0.9937 is below 0.999, so nothing is over.
  EXPECT_TRUE(json::parse(r.out)["summary"]["violations"].empty());
}

TEST_F(CliTest, OutputFileHasTheSameContentAndNoTemporaryIsLeft) {
  const fs::path out = dir_ / "result.json";
  const CliRun r = run({"--power-flow", kThreeBus, "-o", out.string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(r.out.empty());
  EXPECT_EQ(read_text(out), run({"--power-flow", kThreeBus}).out);
  std::size_t files = 0;
  for ([[maybe_unused]] const auto& e : fs::directory_iterator(dir_)) ++files;
  EXPECT_EQ(files, 1u) << "a temporary file was left behind";
}

TEST_F(CliTest, NotConvergedExitsThreeAndWritesTheStatus) {
  const fs::path out = dir_ / "result.json";
  const CliRun r = run({"--power-flow", kThreeBus, "--max-iter", "1", "--tol", "1e-15", "--output", out.string()});
  EXPECT_EQ(r.code, 3) << r.err;
  const json j = json::parse(read_text(out));
  EXPECT_EQ(j["summary"]["converged"], false);
  EXPECT_EQ(j["summary"]["status"], "iteration_limit");
  EXPECT_TRUE(j["nodes"].is_null());
  EXPECT_TRUE(j["summary"]["losses_kw"].is_null());
}

TEST_F(CliTest, BadInputExitsOneWithOneLineAndWritesNoFile) {
  const json expected = json::parse(read_text(kData + "/bad_input/expected.json"))["files"];
  for (const char* name : {"malformed.json", "nan_literal.json", "unknown_device_field.json",
                           "missing_line_i_max.json", "unknown_household_node.json",
                           "ev_s_kva_zero.json"}) {
    SCOPED_TRACE(name);
    const fs::path out = dir_ / "result.json";
    const CliRun r = run({kData + "/bad_input/" + name, "-o", out.string()});
    EXPECT_EQ(r.code, 1);
    expect_one_error_line(r, expected[name]["message"].get<std::string>());
    EXPECT_FALSE(fs::exists(out));
    EXPECT_TRUE(r.out.empty());
  }
}

// The CLI's error line is the reader's first problem (the one Python's Case.load reports
// first), for every file of the bad-input corpus.
TEST_F(CliTest, BadInputLineIsTheReadersFirstProblemForEveryCorpusFile) {
  const json expected = json::parse(read_text(kData + "/bad_input/expected.json"))["files"];
  for (const auto& item : expected.items()) {
    SCOPED_TRACE(item.key());
    const std::string file = kData + "/bad_input/" + item.key();
    const auto problems = dercoord::case_problems(read_text(file), file);
    ASSERT_FALSE(problems.empty());
    const auto& first = problems.front();
    const std::string where = first.path == file ? "" : file + ": ";
    const CliRun r = run({"--power-flow", file});
    EXPECT_EQ(r.code, 1);
    EXPECT_EQ(r.err, "dercoord_cli: error: " + where + first.path + ": " + first.reason + "\n");
  }
}

TEST_F(CliTest, BadInputLeavesAnExistingOutputUntouched) {
  const fs::path out = dir_ / "result.json";
  std::ofstream(out) << "previous";
  const CliRun r = run({kData + "/bad_input/wrong_version.json", "-o", out.string()});
  EXPECT_EQ(r.code, 1);
  EXPECT_EQ(read_text(out), "previous");
}

TEST_F(CliTest, TopologyErrorIsBadInput) {
  json j = json::parse(read_text(kTwoBus));
  j["nodes"].push_back({{"id", 7}, {"vn_kv", 0.4}});  // an island
  const fs::path file = dir_ / "island.json";
  std::ofstream(file) << j.dump();
  const CliRun r = run({file.string()});
  EXPECT_EQ(r.code, 1);
  expect_one_error_line(r, "island");
}

TEST_F(CliTest, MissingCaseFileIsBadInput) {
  const CliRun r = run({(dir_ / "nope.json").string()});
  EXPECT_EQ(r.code, 1);
  expect_one_error_line(r, "cannot open file");
}

TEST_F(CliTest, UnwritableOutputIsReported) {
  const CliRun r = run({kTwoBus, "-o", (dir_ / "no_such_dir" / "out.json").string()});
  EXPECT_EQ(r.code, 1);
  expect_one_error_line(r, "out.json");
}

TEST_F(CliTest, UsageErrorsExitTwo) {
  const std::vector<std::pair<std::vector<std::string>, std::string>> cases = {
      {{}, "missing the case file"},
      {{kTwoBus, kThreeBus}, "expected one case file"},
      {{kTwoBus, "--frobnicate"}, "unknown option '--frobnicate'"},
      {{kTwoBus, "--frob=1"}, "unknown option '--frob'"},
      {{kTwoBus, "--tol"}, "--tol: missing value"},
      {{kTwoBus, "--tol", "small"}, "--tol: expected a finite number"},
      {{kTwoBus, "--v-min", "nan"}, "--v-min: expected a finite number"},
      {{kTwoBus, "--max-iter", "0"}, "--max-iter: expected a positive integer"},
      {{kTwoBus, "--max-iter", "2.5"}, "--max-iter: expected a positive integer"},
      {{kTwoBus, "--v-min", "1.2"}, "limits.v_min_pu"},
      {{kTwoBus, "--tol", "-1"}, "power_flow.tol_pu"},
      {{kTwoBus, "--max-rounds", "-1"}, "--max-rounds: expected a non-negative integer"},
      {{kTwoBus, "--linear-solver", "ma57"}, "coordination.linear_solver"},
      {{kTwoBus, "--solver-tol", "0"}, "coordination.tol"},
      {{kTwoBus, "--c-pv", "-5"}, "costs.c_pv"},
  };
  for (const auto& [args, message] : cases) {
    SCOPED_TRACE(message);
    const CliRun r = run(args);
    EXPECT_EQ(r.code, 2);
    expect_one_error_line(r, message);
    EXPECT_TRUE(r.out.empty());
  }
}

TEST_F(CliTest, HelpAndVersion) {
  const CliRun help = run({"--help"});
  EXPECT_EQ(help.code, 0);
  EXPECT_EQ(help.out.rfind("usage: dercoord_cli", 0), 0u);
  EXPECT_TRUE(help.err.empty());
  EXPECT_EQ(run({"-h"}).out, help.out);
  const CliRun version = run({"--version"});
  EXPECT_EQ(version.code, 0);
  EXPECT_EQ(version.out.rfind("dercoord_cli ", 0), 0u);
}

}  // namespace

TEST_F(CliTest, StepCurtailsTheEvExactlyToTheLineRating) {
  const CliRun r = run({"--step", kData + "/cases/two_bus_ev_overload/case.json"});
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(r.out);
  EXPECT_TRUE(j.at("coordinated").get<bool>());
  EXPECT_FALSE(j.at("before").at("violations").empty());
  EXPECT_TRUE(j.at("after").at("violations").empty());
  // Hand computation: the current at the rating, V = 1 - r I (pf 1, x = 0), p = V I.
  const double i_pu = 18.0 / (1000.0 / (std::sqrt(3.0) * 0.4));
  const double v_pu = 1.0 - 0.625 * i_pu;
  const double p_ev_kw = 1000.0 * v_pu * i_pu - 10.0;
  EXPECT_NEAR(j.at("households").at("7").at("p_ev_kw").get<double>(), p_ev_kw, 1e-3);
}

TEST_F(CliTest, CommandLineSolverAndCostOptionsReachTheStep) {
  const std::string c = kData + "/cases/two_bus_ev_overload/case.json";
  const CliRun base = run({c});
  const CliRun mumps = run({c, "--linear-solver", "mumps", "--max-rounds", "0", "--solver-tol",
                            "1e-9", "--c-loss", "50"});
  ASSERT_EQ(base.code, 0) << base.err;
  ASSERT_EQ(mumps.code, 0) << mumps.err;
  const nlohmann::json a = nlohmann::json::parse(base.out), b = nlohmann::json::parse(mumps.out);
  EXPECT_EQ(a.at("rounds").at(0).at("linear_solver"), "ldl");
  EXPECT_EQ(b.at("rounds").at(0).at("linear_solver"), "mumps");
  EXPECT_EQ(b.at("rounds").size(), 1u);
  // Same curtailment (the line rating decides it); the losses cost 50 / 32 as much.
  EXPECT_NEAR(b.at("households").at("7").at("p_ev_kw").get<double>(),
              a.at("households").at("7").at("p_ev_kw").get<double>(), 1e-4);
  EXPECT_NEAR(b.at("objective_eur_per_h").at("loss").get<double>(),
              a.at("objective_eur_per_h").at("loss").get<double>() * 50.0 / 32.0, 1e-6);
}

TEST_F(CliTest, CaseFromAPipeIsReadOnceWithItsCoordinationOptions) {
  // A case from a pipe (`dercoord_cli <(make_case)`, `... | dercoord_cli /dev/stdin`) can be
  // read only once: the case and its "coordination" object must come from that one read.
  nlohmann::json c =
      nlohmann::json::parse(read_text(kData + "/cases/two_bus_ev_overload/case.json"));
  c["coordination"] = {{"linear_solver", "mumps"}, {"max_recheck_rounds", 0}};
  const fs::path file = dir_ / "case.json";
  std::ofstream(file) << c.dump();
  const CliRun piped = run({"/dev/stdin"}, file.string());
  const CliRun from_file = run({file.string()});
  ASSERT_EQ(piped.code, 0) << piped.err;
  ASSERT_EQ(from_file.code, 0) << from_file.err;
  const nlohmann::json a = nlohmann::json::parse(piped.out), b = nlohmann::json::parse(from_file.out);
  EXPECT_EQ(a.at("rounds").at(0).at("linear_solver"), "mumps");
  EXPECT_EQ(a.at("rounds").size(), 1u);
  EXPECT_EQ(a.at("households").at("7").at("p_ev_kw"), b.at("households").at("7").at("p_ev_kw"));
}

TEST_F(CliTest, SolverPointFilesCarryAWarmStartToTheNextRun) {
  const std::string c = kData + "/cases/two_bus_ev_overload/case.json";
  const std::string point = (dir_ / "point.json").string();
  // First run of a 15-minute job: no point yet; it is written.
  const CliRun first = run({c, "--warm-start", point, "--save-point", point});
  ASSERT_EQ(first.code, 0) << first.err;
  const json a = json::parse(first.out);
  EXPECT_EQ(a.at("warm_start"), "not used: " + point + " does not exist");
  ASSERT_TRUE(fs::exists(point));
  EXPECT_EQ(json::parse(read_text(point)).at("format"), "dercoord-solver-point");
  // The next run starts from it and reaches the same set-point.
  const CliRun second = run({c, "--warm-start", point});
  ASSERT_EQ(second.code, 0) << second.err;
  const json b = json::parse(second.out);
  EXPECT_EQ(b.at("warm_start"), "used");
  EXPECT_TRUE(b.at("rounds").at(0).at("warm_started").get<bool>());
  EXPECT_NEAR(b.at("households").at("7").at("p_ev_kw").get<double>(),
              a.at("households").at("7").at("p_ev_kw").get<double>(), 1e-6);
}

TEST_F(CliTest, NoSolveLeavesTheSolverPointFileAsItWas) {
  const std::string point = (dir_ / "point.json").string();
  const CliRun r = run({kTwoBus, "--save-point", point});  // no limit violated
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_FALSE(json::parse(r.out).at("coordinated").get<bool>());
  EXPECT_FALSE(fs::exists(point));
}

TEST_F(CliTest, MalformedSolverPointFileIsBadInput) {
  const std::string c = kData + "/cases/two_bus_ev_overload/case.json";
  const fs::path point = dir_ / "point.json";
  std::ofstream(point) << R"({"format": "dercoord-solver-point", "grid": 1, "x": []})";
  const CliRun r = run({c, "--warm-start", point.string()});
  EXPECT_EQ(r.code, 1);
  expect_one_error_line(r, point.string() + ": warm_start.layout: must be a non-negative integer");
  std::ofstream(point) << "{ not json";
  const CliRun syntax = run({c, "--warm-start", point.string()});
  EXPECT_EQ(syntax.code, 1);
  expect_one_error_line(syntax, point.string());
}

// ---------------------------------------------------------------------------------------------
// Output paths (docs/bad_input.md, "Command line"): a regular file is replaced atomically, a
// symlink is followed (its target replaced, the link kept), what is not a regular file is
// written through; an output that is the case, the warm start or the other output is a usage
// error before anything runs.

TEST_F(CliTest, OutputThroughASymlinkReplacesItsTargetAndKeepsTheLink) {
  const fs::path target = dir_ / "result.json", link = dir_ / "link.json";
  std::ofstream(target) << "old";
  fs::create_symlink(target, link);
  const CliRun r = run({"--power-flow", kThreeBus, "-o", link.string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(fs::is_symlink(link)) << "the link was replaced by a regular file";
  EXPECT_EQ(read_text(target), run({"--power-flow", kThreeBus}).out);
  // A dangling link: its target is created.
  fs::remove(target);
  ASSERT_EQ(run({"--power-flow", kThreeBus, "-o", link.string()}).code, 0);
  EXPECT_TRUE(fs::is_symlink(link));
  EXPECT_TRUE(fs::is_regular_file(target));
}

TEST_F(CliTest, OutputToAFifoOrStdoutIsWrittenThroughNotReplaced) {
  const fs::path fifo = dir_ / "fifo";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  const std::string cmd = "cat " + quote(fifo.string()) + " > " + quote((dir_ / "got.json").string()) + " &";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  const CliRun r = run({"--power-flow", kThreeBus, "-o", fifo.string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(fs::status(fifo).type(), fs::file_type::fifo) << "the FIFO was replaced by a file";
  for (int i = 0; i < 100 && read_text(dir_ / "got.json").empty(); ++i) ::usleep(20000);
  EXPECT_EQ(read_text(dir_ / "got.json"), run({"--power-flow", kThreeBus}).out);
  // /dev/stdout and /proc/self/fd/1 (links to the pipe or file the shell opened).
  for (const char* out : {"/dev/stdout", "/proc/self/fd/1"}) {
    const CliRun s = run({"--power-flow", kThreeBus, "-o", out});
    ASSERT_EQ(s.code, 0) << out << ": " << s.err;
    EXPECT_EQ(s.out, run({"--power-flow", kThreeBus}).out) << out;
  }
  const CliRun null = run({"--power-flow", kThreeBus, "-o", "/dev/null"});
  EXPECT_EQ(null.code, 0) << null.err;
  EXPECT_EQ(fs::status("/dev/null").type(), fs::file_type::character);
}

TEST_F(CliTest, AnOutputThatIsAnInputOrTheOtherOutputIsAUsageError) {
  const fs::path c = dir_ / "case.json";
  fs::copy_file(kData + "/cases/two_bus_ev_overload/case.json", c);
  const std::string original = read_text(c);
  const fs::path alias = dir_ / "alias.json", hard = dir_ / "hard.json";
  fs::create_symlink(c, alias);
  fs::create_hard_link(c, hard);
  const std::string point = (dir_ / "point.json").string();
  for (const std::string& out : {c.string(), alias.string(), hard.string(),
                                 (dir_ / "." / "case.json").string()}) {
    SCOPED_TRACE(out);
    const CliRun o = run({c.string(), "-o", out});
    EXPECT_EQ(o.code, 2);
    expect_one_error_line(o, "is the case file");
    const CliRun s = run({c.string(), "--save-point", out});
    EXPECT_EQ(s.code, 2);
    expect_one_error_line(s, "is the case file");
  }
  EXPECT_EQ(read_text(c), original);
  const CliRun both = run({c.string(), "-o", point, "--save-point", point});
  EXPECT_EQ(both.code, 2);
  expect_one_error_line(both, "name the same file");
  EXPECT_FALSE(fs::exists(point));
  const CliRun warm = run({c.string(), "-o", point, "--warm-start", point});
  EXPECT_EQ(warm.code, 2);
  expect_one_error_line(warm, "is the --warm-start file");
  // Reading and saving the solver point in one file is the intended use.
  EXPECT_EQ(run({c.string(), "--warm-start", point, "--save-point", point}).code, 0);
}

// ---------------------------------------------------------------------------------------------
// Unbounded input: a size cap and an early end for streams that cannot be a case.

TEST_F(CliTest, EndlessInputIsRefusedAtOnce) {
  for (const char* dev : {"/dev/zero", "/dev/urandom"}) {
    SCOPED_TRACE(dev);
    const auto t0 = std::chrono::steady_clock::now();
    const CliRun r = run({dev});
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    EXPECT_EQ(r.code, 1);
    expect_one_error_line(r, dev);
    EXPECT_LT(s, 5.0);
    const CliRun w = run({kTwoBus, "--warm-start", dev});
    EXPECT_EQ(w.code, 1);
    expect_one_error_line(w, dev);
  }
  // An endless stream that starts like JSON but not like a case, and a valid-looking one.
  const CliRun array = run({"/dev/stdin"}, "/dev/zero");  // cat /dev/zero | ...
  EXPECT_EQ(array.code, 1);
}

TEST_F(CliTest, InputsLargerThanTheCapAreRefusedNamingTheCap) {
  // A valid case padded to 2 MiB with blanks: refused under a 1 MiB cap, read under the default.
  std::string text = read_text(kThreeBus);
  text.insert(text.size() - 2, std::string(2 << 20, ' '));
  const fs::path big = dir_ / "big.json";
  std::ofstream(big) << text;
  const CliRun r = run({"--power-flow", big.string(), "--max-input-mib", "1"});
  EXPECT_EQ(r.code, 1);
  expect_one_error_line(r, big.string() + ": larger than the input size cap of 1 MiB");
  EXPECT_EQ(run({"--power-flow", big.string()}).code, 0);
  // The same through a pipe (no size known in advance) and through the environment.
  const CliRun piped = run({"--power-flow", "/dev/stdin", "--max-input-mib=1"}, big.string());
  EXPECT_EQ(piped.code, 1);
  expect_one_error_line(piped, "larger than the input size cap of 1 MiB");
  ASSERT_EQ(::setenv("DERCOORD_MAX_INPUT_MIB", "1", 1), 0);
  const CliRun env = run({"--power-flow", big.string()});
  ASSERT_EQ(::setenv("DERCOORD_MAX_INPUT_MIB", "x1", 1), 0);
  const CliRun bad_env = run({"--power-flow", kThreeBus});
  ::unsetenv("DERCOORD_MAX_INPUT_MIB");
  EXPECT_EQ(env.code, 1);
  expect_one_error_line(env, "larger than the input size cap of 1 MiB (raise it with --max-input-mib");
  EXPECT_EQ(bad_env.code, 2);
  expect_one_error_line(bad_env, "DERCOORD_MAX_INPUT_MIB: expected a whole number of MiB");
  for (const char* v : {"0", "-1", " 5", "0x10", "1.5", ""}) {
    const CliRun u = run({"--power-flow", kThreeBus, "--max-input-mib", v});
    EXPECT_EQ(u.code, 2) << v;
  }
}

// ---------------------------------------------------------------------------------------------
// Command-line values: decimal numbers only, each option once, one mode.

TEST_F(CliTest, NumbersMustBePlainDecimalsAndOptionsAppearOnce) {
  for (const auto& args : std::vector<std::vector<std::string>>{
           {"--c-loss", "0x10"}, {"--loading-max", " 5"}, {"--loading-max", "5 "},
           {"--tol", "1e-3x"}, {"--v-max", "infinity"}, {"--v-max", "nan"}, {"--max-iter", " 3"},
           {"--max-iter", "+3"}, {"--max-rounds", "0x1"}, {"--c-pv", "."}, {"--c-pv", "1e"},
           {"-o", "a.json", "-o", "b.json"}, {"-o", "a.json", "--output=b.json"},
           {"--tol", "1e-6", "--tol", "1e-7"}, {"--power-flow", "--step"},
           {"--step", "--power-flow"}, {"--power-flow", "--save-point", "p.json"},
           {"--power-flow", "--max-rounds", "2"}}) {
    std::vector<std::string> a = args;
    a.push_back(kTwoBus);
    const CliRun r = run(a);
    EXPECT_EQ(r.code, 2) << args[0] << " " << args[1];
    expect_one_error_line(r, "");
  }
  EXPECT_FALSE(fs::exists("a.json"));
  for (const auto& args : std::vector<std::vector<std::string>>{
           {"--c-loss", "10"}, {"--c-loss", "1.5e1"}, {"--c-loss", ".5"}, {"--c-loss", "5."},
           {"--v-max", "+1.1"}, {"--max-iter", "30"}}) {
    std::vector<std::string> a = {"--power-flow"};
    a.insert(a.end(), args.begin(), args.end());
    a.push_back(kTwoBus);
    EXPECT_EQ(run(a).code, 0) << args[0] << " " << args[1];
  }
}

namespace {

const std::string kUnbalanced = std::string(DERCOORD_TEST_DATA_DIR) + "/cases/three_bus_unbalanced/case.json";

TEST_F(CliTest, UnbalancedCaseGetsThePerPhasePowerFlowAndTheThreePhaseStep) {
  const CliRun r = run({"--power-flow", kUnbalanced, "--method", "newton"});
  ASSERT_EQ(r.code, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j["phase_model"], "unbalanced");
  EXPECT_EQ(j["summary"]["method"], "newton");
  ASSERT_EQ(j["nodes"]["4"]["vm_pu"].size(), 3u);
  EXPECT_GT(j["nodes"]["4"]["vuf_percent"].get<double>(), 0.05);
  // The source supplies the households' net load (14 kW) plus the losses.
  EXPECT_NEAR(j["summary"]["p_slack_kw"].get<double>() - j["summary"]["losses_kw"].get<double>(),
              2.5 - 3.2 + 7.4 + 1.8 + 2.5 + 3.0, 1e-7);
  // Under a 1.012 pu floor phase c (the heat pump and household 11) is the one too low.
  const CliRun step = run({kUnbalanced, "--v-min", "1.012"});
  ASSERT_EQ(step.code, 0) << step.err;
  const json s = json::parse(step.out);
  EXPECT_EQ(s["phase_model"], "unbalanced");
  EXPECT_TRUE(s["coordinated"].get<bool>());
  ASSERT_FALSE(s["before"]["violations"].empty());
  for (const json& v : s["before"]["violations"]) {
    EXPECT_EQ(v["kind"], "under_voltage");
    EXPECT_TRUE(v["phase"].is_string());
  }
  EXPECT_TRUE(s["before"]["vuf_max_percent"].is_number());
  EXPECT_TRUE(s["feasible"].get<bool>()) << s["after_unmet"].dump();
  EXPECT_GE(s["after"]["vm_min_pu"].get<double>(), 1.012 - 1e-6);
  ASSERT_EQ(s["socp"]["vm_pu"]["4"].size(), 3u);
}

}  // namespace
