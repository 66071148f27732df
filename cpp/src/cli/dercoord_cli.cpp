/// dercoord_cli: one real-time step of a case (or, with --power-flow, its power flow alone),
/// reported as JSON. Options: see kUsage below (`dercoord_cli --help`).
///
/// The step: power flow with every household at its schedule; if a limit is violated, the
/// coordination SOCP and its power-flow re-check (docs/coordination.md); --warm-start /
/// --save-point carry the solver point from one run to the next. Exit codes: 0 ok (violations
/// included), 1 bad input or unwritable output, 2 usage error, 3 power flow did not converge
/// (the JSON is still written, with its status), 4 internal error (a bug). Errors are one line
/// on stderr: "dercoord_cli: error: <message>".
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "dercoord/case.hpp"
#include "dercoord/case_io.hpp"
#include "dercoord/errors.hpp"
#include "dercoord/household.hpp"
#include "dercoord/limits.hpp"
#include "dercoord/network.hpp"
#include "dercoord/power_flow.hpp"
#include "dercoord/result_json.hpp"
#include "dercoord/step.hpp"
#include "dercoord/step_io.hpp"

#ifndef DERCOORD_VERSION
#define DERCOORD_VERSION "unknown"
#endif

namespace {

constexpr int kExitOk = 0;
constexpr int kExitBadInput = 1;
constexpr int kExitUsage = 2;
constexpr int kExitNotConverged = 3;
constexpr int kExitInternal = 4;

constexpr const char* kUsage =
    "usage: dercoord_cli CASE.json [-o FILE] [--tol PU] [--max-iter N] [--method NAME]\n"
    "                    [--verify] [--v-min PU] [--v-max PU] [--loading-max PERCENT]\n"
    "                    [--solver-tol X] [--max-rounds N] [--linear-solver NAME]\n"
    "                    [--c-loss EUR_PER_MWH] [--c-pv EUR_PER_MWH] [--c0-ev EUR_PER_MWH]\n"
    "                    [--warm-start FILE] [--save-point FILE]\n"
    "                    [--power-flow | --step] [--help] [--version]\n"
    "\n"
    "Runs one real-time step of a dercoord case: the power flow with every household at its\n"
    "schedule and, when a voltage or loading limit is violated, the coordination SOCP and its\n"
    "power-flow re-check; prints the result (JSON): set-points per household, grid state\n"
    "before and after, solver statistics and timings. CASE.json may be a pipe\n"
    "(/dev/stdin, <(...)): it is read once.\n"
    "\n"
    "options:\n"
    "  -o, --output FILE      write the result to FILE (atomically) instead of stdout\n"
    "  --tol PU               convergence tolerance, overrides power_flow.tol_pu\n"
    "  --max-iter N           iteration cap, overrides power_flow.max_iter\n"
    "  --method NAME          auto | sweep | newton, overrides power_flow.method (auto: the\n"
    "                         sweep on radial grids, Newton on meshed ones and as a fallback)\n"
    "  --verify               also solve with the other engine and report the largest |dV|\n"
    "  --v-min PU             lower voltage limit, overrides limits.v_min_pu\n"
    "  --v-max PU             upper voltage limit, overrides limits.v_max_pu\n"
    "  --loading-max PERCENT  branch loading limit, overrides limits.loading_max_percent\n"
    "  --solver-tol X         Ipopt tolerance, overrides coordination.tol\n"
    "  --max-rounds N         re-check rounds after the first solve (0: none), overrides\n"
    "                         coordination.max_recheck_rounds\n"
    "  --linear-solver NAME   ldl | mumps, overrides coordination.linear_solver\n"
    "  --c-loss EUR_PER_MWH   cost of losses, overrides costs.c_loss\n"
    "  --c-pv EUR_PER_MWH     cost of PV curtailment, overrides costs.c_pv\n"
    "  --c0-ev EUR_PER_MWH    EV curtailment cost scale, overrides costs.c0_ev\n"
    "  --warm-start FILE      start the SOCP solve from the solver point in FILE (written by\n"
    "                         --save-point in an earlier step of the same grid); a missing\n"
    "                         FILE or one of another layout means a cold start (the result's\n"
    "                         \"warm_start\" says which); a malformed one is bad input\n"
    "  --save-point FILE      write the solver point of this step to FILE (only when the SOCP\n"
    "                         was solved; otherwise FILE is left as it was)\n"
    "  --power-flow           only the power flow and the limit check (no coordination)\n"
    "  --step                 the real-time step (the default; solver options come from the\n"
    "                         case's \"coordination\" object)\n"
    "  -h, --help             show this help and exit\n"
    "  --version              show the version and exit\n"
    "\n"
    "exit status: 0 ok (even with violations), 1 bad input, 2 usage error,\n"
    "             3 power flow did not converge (result written with its status)\n";

/// The command line is wrong (exit 2).
class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// The case cannot be used (exit 1); the message names the file.
class BadInput : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// The result could not be written (exit 1, like bad input: the -o path is input too).
class OutputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct CliOptions {
  std::string case_path;
  std::optional<std::string> output_path;
  std::optional<std::string> warm_start_path, save_point_path;
  std::optional<double> tol_pu, v_min_pu, v_max_pu, loading_max_percent;
  std::optional<int> max_iter;
  std::optional<dercoord::PowerFlowMethod> method;
  std::optional<double> c_loss, c_pv, c0_ev;  // EUR/MWh
  /// Coordination options from the command line, checked by the same reader as the case's.
  nlohmann::json coordination = nlohmann::json::object();
  bool verify = false;
  bool help = false;
  bool version = false;
  bool step = true;  // the real-time step; --power-flow runs the power flow alone
};

// ---------------------------------------------------------------------------------------------
// Argument parsing: "--opt VALUE" and "--opt=VALUE"; a lone "--" ends the options.

double parse_real(const std::string& option, const std::string& text) {
  errno = 0;
  char* end = nullptr;
  const double x = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0' || errno == ERANGE || !std::isfinite(x))
    throw UsageError(option + ": expected a finite number, got '" + text + "'");
  return x;
}

int parse_integer(const std::string& option, const std::string& text, long lo) {
  errno = 0;
  char* end = nullptr;
  const long x = std::strtol(text.c_str(), &end, 10);
  if (text.empty() || *end != '\0' || errno == ERANGE || x < lo || x > 1000000000L)
    throw UsageError(option + ": expected " + (lo > 0 ? "a positive" : "a non-negative") +
                     " integer, got '" + text + "'");
  return static_cast<int>(x);
}

int parse_count(const std::string& option, const std::string& text) {
  return parse_integer(option, text, 1);
}

dercoord::PowerFlowMethod parse_method(const std::string& option, const std::string& text) {
  try {
    return dercoord::parse_power_flow_method(text, option);
  } catch (const dercoord::InputError&) {
    throw UsageError(option + ": expected auto, sweep or newton, got '" + text + "'");
  }
}

/// Apply one option that takes a value; false if `name` is not such an option.
bool set_valued_option(const std::string& name, const std::string& value, CliOptions& o) {
  if (name == "-o" || name == "--output") o.output_path = value;
  else if (name == "--tol") o.tol_pu = parse_real(name, value);
  else if (name == "--max-iter") o.max_iter = parse_count(name, value);
  else if (name == "--method") o.method = parse_method(name, value);
  else if (name == "--v-min") o.v_min_pu = parse_real(name, value);
  else if (name == "--v-max") o.v_max_pu = parse_real(name, value);
  else if (name == "--loading-max") o.loading_max_percent = parse_real(name, value);
  else if (name == "--solver-tol") o.coordination["tol"] = parse_real(name, value);
  else if (name == "--max-rounds") o.coordination["max_recheck_rounds"] = parse_integer(name, value, 0);
  else if (name == "--linear-solver") o.coordination["linear_solver"] = value;
  else if (name == "--c-loss") o.c_loss = parse_real(name, value);
  else if (name == "--c-pv") o.c_pv = parse_real(name, value);
  else if (name == "--c0-ev") o.c0_ev = parse_real(name, value);
  else if (name == "--warm-start") o.warm_start_path = value;
  else if (name == "--save-point") o.save_point_path = value;
  else return false;
  return true;
}

bool is_valued_option(const std::string& name) {
  for (const char* v : {"-o", "--output", "--tol", "--max-iter", "--method", "--v-min", "--v-max",
                        "--loading-max", "--solver-tol", "--max-rounds", "--linear-solver",
                        "--c-loss", "--c-pv", "--c0-ev", "--warm-start", "--save-point"})
    if (name == v) return true;
  return false;
}

CliOptions parse_args(const std::vector<std::string>& args) {
  CliOptions o;
  std::vector<std::string> positional;
  bool options_done = false;
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (options_done || a.empty() || a[0] != '-' || a == "-") {
      positional.push_back(a);
    } else if (a == "--") {
      options_done = true;
    } else if (a == "-h" || a == "--help") {
      o.help = true;
    } else if (a == "--version") {
      o.version = true;
    } else if (a == "--step") {
      o.step = true;
    } else if (a == "--power-flow") {
      o.step = false;
    } else if (a == "--verify") {
      o.verify = true;
    } else if (const auto eq = a.find('='); eq != std::string::npos && a.rfind("--", 0) == 0) {
      if (!set_valued_option(a.substr(0, eq), a.substr(eq + 1), o))
        throw UsageError("unknown option '" + a.substr(0, eq) + "'");
    } else if (is_valued_option(a)) {
      if (i + 1 >= args.size()) throw UsageError(a + ": missing value");
      set_valued_option(a, args[++i], o);
    } else {
      throw UsageError("unknown option '" + a + "'");
    }
  }
  if (o.help || o.version) return o;
  if (positional.empty()) throw UsageError("missing the case file (see --help)");
  if (positional.size() > 1) throw UsageError("expected one case file, got " + std::to_string(positional.size()));
  o.case_path = positional.front();
  return o;
}

// ---------------------------------------------------------------------------------------------
// Output: stdout, or a temporary file in the target's directory renamed over the target, so a
// reader of FILE sees either the old content or the complete new one, never a partial write.

bool write_all(int fd, const std::string& text) {
  const char* p = text.data();
  std::size_t left = text.size();
  while (left > 0) {
    const ssize_t n = ::write(fd, p, left);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return false;
    p += n;
    left -= static_cast<std::size_t>(n);
  }
  return true;
}

void write_file_atomically(const std::string& path, const std::string& text) {
  const std::filesystem::path target(path);
  const std::filesystem::path dir = target.has_parent_path() ? target.parent_path() : ".";
  std::string tmp = (dir / ("." + target.filename().string() + ".tmp-XXXXXX")).string();
  const int fd = ::mkstemp(tmp.data());
  if (fd < 0) throw OutputError(path + ": cannot create a temporary file: " + std::strerror(errno));
  // mkstemp creates the file 0600; give the result the mode a plain open() would give it.
  const mode_t mask = ::umask(0);
  ::umask(mask);
  bool ok = ::fchmod(fd, 0666 & ~mask) == 0 && write_all(fd, text) && ::fsync(fd) == 0;
  ok = ::close(fd) == 0 && ok;
  if (ok && std::rename(tmp.c_str(), path.c_str()) == 0) return;
  const int err = errno;
  ::unlink(tmp.c_str());
  throw OutputError(path + ": cannot write: " + std::strerror(err));
}

void emit(const nlohmann::json& result, const std::optional<std::string>& output_path) {
  const std::string text = result.dump(2) + "\n";
  if (output_path) {
    write_file_atomically(*output_path, text);
    return;
  }
  std::cout << text << std::flush;
  if (!std::cout) throw OutputError("cannot write to stdout");
}

// ---------------------------------------------------------------------------------------------
// The run.

/// Read the case, validate it and build its network, once. Errors in the file's content carry
/// only the JSON path; the file name is added so the line on stderr says where to look.
dercoord::ValidatedCase load_case(const std::string& path) {
  try {
    return dercoord::read_validated_case_file(path);
  } catch (const dercoord::InputError& e) {
    if (e.path() == path) throw BadInput(e.what());  // already names the file (open, syntax)
    throw BadInput(path + ": " + e.what());
  } catch (const dercoord::TopologyError& e) {
    throw BadInput(path + ": " + e.what());
  }
}

/// Command-line values replace the case's; the combination is validated by the same function
/// that validates cases, so the rules live in one place. Without an override the case stands
/// as it was validated when read.
void apply_overrides(const CliOptions& o, dercoord::Case& c) {
  bool given = false;
  const auto set = [&given](auto& field, const auto& value) {
    if (!value) return;
    field = *value;
    given = true;
  };
  set(c.power_flow.tol_pu, o.tol_pu);
  set(c.power_flow.max_iter, o.max_iter);
  set(c.power_flow.method, o.method);
  set(c.limits.v_min_pu, o.v_min_pu);
  set(c.limits.v_max_pu, o.v_max_pu);
  set(c.limits.loading_max_percent, o.loading_max_percent);
  set(c.costs.c_loss, o.c_loss);
  set(c.costs.c_pv, o.c_pv);
  set(c.costs.c0_ev, o.c0_ev);
  if (o.verify) {
    c.power_flow.verify = true;
    given = true;
  }
  if (!given) return;
  try {
    dercoord::validate_case_data(c);
  } catch (const dercoord::InputError& e) {
    throw UsageError(std::string("invalid command-line override: ") + e.what());
  }
}

/// Which engine produced the numbers and why; the cross-check's |dV| when it ran (else null).
void add_method(const dercoord::PowerFlowResult& pf, nlohmann::json& summary) {
  summary["method"] = dercoord::to_string(pf.method_used);
  summary["method_reason"] = pf.method_reason;
  summary["verify_max_dv_pu"] =
      std::isnan(pf.verify_max_dv_pu) ? nlohmann::json(nullptr) : nlohmann::json(pf.verify_max_dv_pu);
}

/// Power flow with every household at its schedule, then the limit check.
nlohmann::json run_case(const dercoord::Case& c, const dercoord::Network& net, bool& converged) {
  std::vector<dercoord::HouseholdSetpoint> setpoints;
  setpoints.reserve(c.households.size());
  for (const auto& h : c.households) setpoints.push_back(dercoord::scheduled_setpoint(h));
  dercoord::VectorXd p_kw, q_kvar;
  dercoord::node_injections(net, c.households, setpoints, p_kw, q_kvar);
  const dercoord::PowerFlowResult pf =
      dercoord::solve_power_flow_auto(net, p_kw, q_kvar, c.power_flow);
  converged = pf.converged();
  // check_limits needs a converged result; an unconverged one has no violations to list.
  const auto violations =
      converged ? dercoord::check_limits(net, pf, c.limits) : std::vector<dercoord::Violation>{};
  nlohmann::json out = dercoord::power_flow_result_to_json(net, pf, violations);
  add_method(pf, out["summary"]);
  out["case"] = c.name;
  return out;
}

/// The coordination options of the case file's "coordination" object, with the command
/// line's on top; each object is read once. A bad value from the file is bad input; one from
/// the command line a usage error.
dercoord::CoordinationOptions coordination_options(const std::string& path,
                                                   const nlohmann::json& from_case,
                                                   const nlohmann::json& overrides) {
  dercoord::CoordinationOptions opt;
  try {
    opt = dercoord::read_coordination_options(from_case);
  } catch (const dercoord::InputError& e) {
    throw BadInput(path + ": " + e.what());
  }
  try {
    dercoord::update_coordination_options(overrides, opt);
  } catch (const dercoord::InputError& e) {
    throw UsageError(std::string("invalid command-line override: ") + e.what());
  }
  return opt;
}

/// The solver point of an earlier step; nullopt if the file does not exist (a cold start).
std::optional<dercoord::PrimalDualPoint> load_solver_point(const std::string& path) {
  if (!std::filesystem::exists(path)) return std::nullopt;
  try {
    return dercoord::solver_point_from_json(dercoord::read_json_file(path));
  } catch (const dercoord::InputError& e) {
    if (e.path() == path) throw BadInput(e.what());
    throw BadInput(path + ": " + e.what());
  }
}

/// The real-time step: power flow, coordination when a limit is violated, re-check.
nlohmann::json run_step_case(const dercoord::ValidatedCase& loaded, const CliOptions& o,
                             bool& converged) {
  const dercoord::Case& c = loaded.case_data;
  const dercoord::Network& net = loaded.network;
  dercoord::StepOptions opt;
  opt.coordination = coordination_options(o.case_path, loaded.coordination_raw, o.coordination);
  std::optional<dercoord::PrimalDualPoint> warm;
  if (o.warm_start_path) warm = load_solver_point(*o.warm_start_path);
  if (warm) opt.warm_start = std::move(*warm);
  const dercoord::StepResult r = dercoord::run_step(net, c, opt);
  converged = r.before.status == dercoord::PowerFlowStatus::Converged;
  nlohmann::json out = dercoord::step_result_to_json(net, c, r);
  out["case"] = c.name;
  if (o.warm_start_path && !warm && r.coordinated) {
    out["warm_start"] = "not used: " + *o.warm_start_path + " does not exist";
  }
  if (o.save_point_path && !r.coordination.solver_point.empty()) {
    write_file_atomically(*o.save_point_path,
                          dercoord::solver_point_to_json(r.coordination.solver_point).dump() + "\n");
  }
  return out;
}

int fail(int code, const std::string& message) {
  std::cerr << "dercoord_cli: error: " << message << '\n';
  return code;
}

int run(const std::vector<std::string>& args) {
  const CliOptions o = parse_args(args);
  if (o.help) {
    std::cout << kUsage;
    return kExitOk;
  }
  if (o.version) {
    std::cout << "dercoord_cli " << DERCOORD_VERSION << '\n';
    return kExitOk;
  }
  dercoord::ValidatedCase loaded = load_case(o.case_path);
  apply_overrides(o, loaded.case_data);
  bool converged = false;
  emit(o.step ? run_step_case(loaded, o, converged)
              : run_case(loaded.case_data, loaded.network, converged),
       o.output_path);
  return converged ? kExitOk : kExitNotConverged;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(std::vector<std::string>(argv + 1, argv + argc));
  } catch (const UsageError& e) {
    return fail(kExitUsage, e.what());
  } catch (const BadInput& e) {
    return fail(kExitBadInput, e.what());
  } catch (const OutputError& e) {
    return fail(kExitBadInput, e.what());
  } catch (const std::exception& e) {
    return fail(kExitInternal, std::string("internal error: ") + e.what());
  }
}
