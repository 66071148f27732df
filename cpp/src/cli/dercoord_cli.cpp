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
#include <utility>
#include <vector>

#include "dercoord/case.hpp"
#include "dercoord/case_io.hpp"
#include "dercoord/errors.hpp"
#include "dercoord/household.hpp"
#include "dercoord/limits.hpp"
#include "dercoord/network.hpp"
#include "dercoord/power_flow.hpp"
#include "dercoord/power_flow_3ph.hpp"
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
    "                    [--warm-start FILE] [--save-point FILE] [--max-input-mib N]\n"
    "                    [--power-flow | --step] [--help] [--version]\n"
    "\n"
    "Runs one real-time step of a dercoord case: the power flow with every household at its\n"
    "schedule and, when a voltage or loading limit is violated, the coordination SOCP and its\n"
    "power-flow re-check; prints the result (JSON): set-points per household, grid state\n"
    "before and after, solver statistics and timings. CASE.json may be a pipe\n"
    "(/dev/stdin, <(...)): it is read once.\n"
    "\n"
    "options:\n"
    "  -o, --output FILE      write the result to FILE instead of stdout: a regular file (or\n"
    "                         the target of a symlink) is replaced atomically, a device or\n"
    "                         FIFO (/dev/stdout, /dev/null) is written through; FILE must not\n"
    "                         be the case, the --warm-start or the --save-point file\n"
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
    "  --max-input-mib N      refuse a case or --warm-start file larger than N MiB (default\n"
    "                         256, or the environment variable DERCOORD_MAX_INPUT_MIB)\n"
    "  --power-flow           only the power flow and the limit check (no coordination;\n"
    "                         not with --step nor the coordination options); a case with\n"
    "                         \"phase_model\": \"unbalanced\" gets the per-phase power flow\n"
    "  --step                 the real-time step (the default; solver options come from the\n"
    "                         case's \"coordination\" object; a case with \"phase_model\":\n"
    "                         \"unbalanced\" is coordinated on the three-phase model)\n"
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
  std::optional<std::size_t> max_input_bytes;  // --max-input-mib
};

// ---------------------------------------------------------------------------------------------
// Argument parsing: "--opt VALUE" and "--opt=VALUE"; a lone "--" ends the options.

/// A decimal number as JSON writes it (optional sign, digits, fraction, exponent): strtod alone
/// would also take " 5", "0x10", "inf" and "nan".
bool is_decimal_number(const std::string& t) {
  std::size_t i = 0;
  const auto digits = [&] {
    const std::size_t start = i;
    while (i < t.size() && t[i] >= '0' && t[i] <= '9') ++i;
    return i > start;
  };
  if (i < t.size() && (t[i] == '-' || t[i] == '+')) ++i;
  const bool int_part = digits();
  bool frac_part = false;
  if (i < t.size() && t[i] == '.') {
    ++i;
    frac_part = digits();
  }
  if (!int_part && !frac_part) return false;
  if (i < t.size() && (t[i] == 'e' || t[i] == 'E')) {
    ++i;
    if (i < t.size() && (t[i] == '-' || t[i] == '+')) ++i;
    if (!digits()) return false;
  }
  return i == t.size();
}

double parse_real(const std::string& option, const std::string& text) {
  errno = 0;
  char* end = nullptr;
  const double x = std::strtod(text.c_str(), &end);
  if (!is_decimal_number(text) || *end != '\0' || errno == ERANGE || !std::isfinite(x))
    throw UsageError(option + ": expected a finite number, got '" + text + "'");
  return x;
}

int parse_integer(const std::string& option, const std::string& text, long lo) {
  errno = 0;
  char* end = nullptr;
  const bool digits_only = !text.empty() && text.size() <= 10 &&
                           text.find_first_not_of("0123456789") == std::string::npos;
  const long x = digits_only ? std::strtol(text.c_str(), &end, 10) : -1;
  if (!digits_only || *end != '\0' || errno == ERANGE || x < lo || x > 1000000000L)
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
  else if (name == "--max-input-mib") {
    try {
      o.max_input_bytes = dercoord::max_input_mib_to_bytes(value, name);
    } catch (const dercoord::InputError& e) {
      throw UsageError(e.what());
    }
  }
  else return false;
  return true;
}

bool is_valued_option(const std::string& name) {
  for (const char* v : {"-o", "--output", "--tol", "--max-iter", "--method", "--v-min", "--v-max",
                        "--loading-max", "--solver-tol", "--max-rounds", "--linear-solver",
                        "--c-loss", "--c-pv", "--c0-ev", "--warm-start", "--save-point",
                        "--max-input-mib"})
    if (name == v) return true;
  return false;
}

/// The option's one spelling ("--output" for "-o").
std::string canonical_option(const std::string& name) { return name == "-o" ? "--output" : name; }

CliOptions parse_args(const std::vector<std::string>& args) {
  CliOptions o;
  std::vector<std::string> positional;
  bool options_done = false;
  bool step_given = false, power_flow_given = false;
  std::vector<std::string> seen;  // valued options given so far: each at most once
  const auto once = [&seen](const std::string& name) {
    const std::string c = canonical_option(name);
    for (const std::string& s : seen)
      if (s == c) throw UsageError(name + ": given more than once");
    seen.push_back(c);
  };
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
      step_given = true;
    } else if (a == "--power-flow") {
      o.step = false;
      power_flow_given = true;
    } else if (a == "--verify") {
      o.verify = true;
    } else if (const auto eq = a.find('='); eq != std::string::npos && a.rfind("--", 0) == 0) {
      if (!is_valued_option(a.substr(0, eq))) throw UsageError("unknown option '" + a.substr(0, eq) + "'");
      once(a.substr(0, eq));
      set_valued_option(a.substr(0, eq), a.substr(eq + 1), o);
    } else if (is_valued_option(a)) {
      if (i + 1 >= args.size()) throw UsageError(a + ": missing value");
      once(a);
      set_valued_option(a, args[++i], o);
    } else {
      throw UsageError("unknown option '" + a + "'");
    }
  }
  if (o.help || o.version) return o;
  if (step_given && power_flow_given) throw UsageError("--power-flow and --step exclude each other");
  if (power_flow_given) {
    // The step's options would be ignored by --power-flow: refuse them rather than drop them.
    for (const char* opt : {"--warm-start", "--save-point", "--solver-tol", "--max-rounds",
                            "--linear-solver"})
      for (const std::string& s : seen)
        if (s == opt) throw UsageError(std::string(opt) + ": not with --power-flow (it is a step option)");
  }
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

/// Where a result goes. A regular file is replaced atomically (a temporary in its directory,
/// renamed over it); a symlink is followed and its final target replaced, the link kept; what
/// is not a regular file (a device, a FIFO, /dev/stdout, /proc/self/fd/N) is written through.
struct OutputTarget {
  std::string given;       ///< the path on the command line (for messages)
  std::string file;        ///< the file to replace (through: the path to open)
  bool through = false;    ///< write into the existing object instead of replacing it
  bool exists = false;
  bool regular = false;    ///< `file` exists and is a regular file
  dev_t dev = 0;
  ino_t ino = 0;
};

bool in_special_tree(const std::string& p) { return p.rfind("/dev/", 0) == 0 || p.rfind("/proc/", 0) == 0; }

OutputTarget resolve_output(const std::string& option, const std::string& path) {
  OutputTarget t;
  t.given = path;
  std::string cur = path;
  for (int hops = 0;; ++hops) {
    if (hops > 40) throw OutputError(option + " " + path + ": too many levels of symbolic links");
    struct stat ls {};
    if (::lstat(cur.c_str(), &ls) != 0) {
      if (errno != ENOENT) throw OutputError(option + " " + path + ": " + std::strerror(errno));
      t.file = cur;  // a new file (or the missing target of a link): created by the rename
      return t;
    }
    if (S_ISLNK(ls.st_mode)) {
      // /dev/stdout and /proc/self/fd/N are links to open files and pipes: write through them.
      if (in_special_tree(cur)) break;
      std::error_code ec;
      const std::filesystem::path target = std::filesystem::read_symlink(cur, ec);
      if (ec) throw OutputError(option + " " + path + ": " + ec.message());
      const std::filesystem::path base = std::filesystem::path(cur).parent_path();
      cur = target.is_absolute() || base.empty() ? target.string() : (base / target).string();
      continue;
    }
    if (S_ISDIR(ls.st_mode)) throw OutputError(option + " " + path + ": is a directory");
    t.file = cur;
    t.exists = true;
    t.regular = S_ISREG(ls.st_mode);
    t.through = !t.regular;
    t.dev = ls.st_dev;
    t.ino = ls.st_ino;
    return t;
  }
  struct stat st {};
  t.file = path;
  t.through = true;
  if (::stat(path.c_str(), &st) == 0) {
    t.exists = true;
    t.regular = S_ISREG(st.st_mode);
    t.dev = st.st_dev;
    t.ino = st.st_ino;
  }
  return t;
}

void write_through(const OutputTarget& t, const std::string& text) {
  const int fd = ::open(t.file.c_str(), O_WRONLY | O_CLOEXEC | (t.regular ? O_TRUNC : 0));
  if (fd < 0) throw OutputError(t.given + ": cannot open for writing: " + std::strerror(errno));
  bool ok = write_all(fd, text);
  const int err = errno;
  ok = ::close(fd) == 0 && ok;
  if (!ok) throw OutputError(t.given + ": cannot write: " + std::strerror(err));
}

void write_file_atomically(const OutputTarget& out, const std::string& text) {
  if (out.through) {
    write_through(out, text);
    return;
  }
  const std::string& path = out.file;
  const std::filesystem::path target(path);
  const std::filesystem::path dir = target.has_parent_path() ? target.parent_path() : ".";
  std::string tmp = (dir / ("." + target.filename().string() + ".tmp-XXXXXX")).string();
  const int fd = ::mkstemp(tmp.data());
  if (fd < 0) throw OutputError(out.given + ": cannot create a temporary file: " + std::strerror(errno));
  // mkstemp creates the file 0600; give the result the mode a plain open() would give it.
  const mode_t mask = ::umask(0);
  ::umask(mask);
  bool ok = ::fchmod(fd, 0666 & ~mask) == 0 && write_all(fd, text) && ::fsync(fd) == 0;
  ok = ::close(fd) == 0 && ok;
  if (ok && std::rename(tmp.c_str(), path.c_str()) == 0) return;
  const int err = errno;
  ::unlink(tmp.c_str());
  throw OutputError(out.given + ": cannot write: " + std::strerror(err));
}

void emit(const nlohmann::json& result, const std::optional<OutputTarget>& output) {
  const std::string text = result.dump(2) + "\n";
  if (output) {
    write_file_atomically(*output, text);
    return;
  }
  std::cout << text << std::flush;
  if (!std::cout) throw OutputError("cannot write to stdout");
}

/// The regular file at `path` (links followed), if there is one.
std::optional<std::pair<dev_t, ino_t>> regular_file_id(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0 || !S_ISREG(st.st_mode)) return std::nullopt;
  return std::make_pair(st.st_dev, st.st_ino);
}

/// Whether two outputs would land in the same file: the same regular file (device and inode),
/// or the same new file (the same absolute path).
bool same_file(const OutputTarget& a, const OutputTarget& b) {
  if (a.regular && b.regular) return a.dev == b.dev && a.ino == b.ino;
  if (a.exists || b.exists || a.through || b.through) return false;
  std::error_code ec1, ec2;
  return std::filesystem::weakly_canonical(a.file, ec1) == std::filesystem::weakly_canonical(b.file, ec2) &&
         !ec1 && !ec2;
}

bool is_file(const OutputTarget& out, const std::optional<std::pair<dev_t, ino_t>>& id) {
  return id && out.regular && out.dev == id->first && out.ino == id->second;
}

/// The outputs of the run, checked before anything runs: neither may be the case (nor -o the
/// --warm-start file: the next step would read a result as its solver point), and -o and
/// --save-point must be two files. Usage errors (exit 2).
struct Outputs {
  std::optional<OutputTarget> result, save_point;
};

Outputs resolve_outputs(const CliOptions& o) {
  Outputs out;
  const auto case_id = regular_file_id(o.case_path);
  const auto check = [&](const char* option, const std::string& path) {
    OutputTarget t = resolve_output(option, path);
    if (is_file(t, case_id))
      throw UsageError(std::string(option) + " " + path + ": is the case file " + o.case_path +
                       " (the output would replace the case)");
    return t;
  };
  if (o.output_path) out.result = check("-o", *o.output_path);
  if (o.save_point_path) out.save_point = check("--save-point", *o.save_point_path);
  if (out.result && o.warm_start_path) {
    OutputTarget warm = resolve_output("--warm-start", *o.warm_start_path);
    if (is_file(*out.result, regular_file_id(*o.warm_start_path)) || same_file(*out.result, warm))
      throw UsageError("-o " + *o.output_path + ": is the --warm-start file " + *o.warm_start_path);
  }
  if (out.result && out.save_point && same_file(*out.result, *out.save_point))
    throw UsageError("-o " + *o.output_path + " and --save-point " + *o.save_point_path +
                     " name the same file");
  return out;
}

// ---------------------------------------------------------------------------------------------
// The run.

/// Read the case, validate it and build its network, once. Errors in the file's content carry
/// only the JSON path; the file name is added so the line on stderr says where to look.
dercoord::ValidatedCase load_case(const std::string& path, std::size_t max_bytes) {
  try {
    return dercoord::read_validated_case_file(path, max_bytes);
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

/// The unbalanced power flow (phase_model "unbalanced"): every device on its phase at its
/// schedule, then the per-phase limit check.
nlohmann::json run_case_3ph(const dercoord::Case& c, const dercoord::Network& net, bool& converged) {
  std::vector<dercoord::HouseholdSetpoint> setpoints;
  setpoints.reserve(c.households.size());
  for (const auto& h : c.households) setpoints.push_back(dercoord::scheduled_setpoint(h));
  dercoord::RowMatrixXd p_kw, q_kvar;
  dercoord::phase_node_injections(net, c.households, setpoints, p_kw, q_kvar);
  const dercoord::PhaseNetwork pnet(net);
  const dercoord::PowerFlowResult3 pf = dercoord::solve_power_flow_3ph(pnet, p_kw, q_kvar, c.power_flow);
  converged = pf.converged();
  const auto violations = converged ? dercoord::check_limits_3ph(net, pf, c.limits)
                                    : std::vector<dercoord::Violation>{};
  nlohmann::json out = dercoord::power_flow_3ph_result_to_json(net, pf, violations);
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
std::optional<dercoord::PrimalDualPoint> load_solver_point(const std::string& path,
                                                          std::size_t max_bytes) {
  if (!std::filesystem::exists(path)) return std::nullopt;
  try {
    return dercoord::solver_point_from_json(dercoord::read_json_file(path, max_bytes));
  } catch (const dercoord::InputError& e) {
    if (e.path() == path) throw BadInput(e.what());
    throw BadInput(path + ": " + e.what());
  }
}

/// The real-time step: power flow, coordination when a limit is violated, re-check.
nlohmann::json run_step_case(const dercoord::ValidatedCase& loaded, const CliOptions& o,
                             const Outputs& outputs, std::size_t max_bytes, bool& converged) {
  const dercoord::Case& c = loaded.case_data;
  const dercoord::Network& net = loaded.network;
  dercoord::StepOptions opt;
  opt.coordination = coordination_options(o.case_path, loaded.coordination_raw, o.coordination);
  std::optional<dercoord::PrimalDualPoint> warm;
  if (o.warm_start_path) warm = load_solver_point(*o.warm_start_path, max_bytes);
  if (warm) opt.warm_start = std::move(*warm);
  dercoord::StepResult r;
  try {
    r = dercoord::run_step(net, c, opt);
  } catch (const dercoord::InputError& e) {
    // What the case reader cannot see: e.g. a meshed grid for the coordination model, a
    // transformer the three-phase model does not handle.
    throw BadInput(o.case_path + ": " + e.what());
  }
  converged = r.before.status == dercoord::PowerFlowStatus::Converged;
  nlohmann::json out = dercoord::step_result_to_json(net, c, r);
  out["case"] = c.name;
  if (o.warm_start_path && !warm && r.coordinated) {
    out["warm_start"] = "not used: " + *o.warm_start_path + " does not exist";
  }
  if (outputs.save_point && !r.coordination.solver_point.empty()) {
    write_file_atomically(*outputs.save_point,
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
  const Outputs outputs = resolve_outputs(o);
  std::size_t max_bytes = 0;
  try {
    max_bytes = o.max_input_bytes ? *o.max_input_bytes : dercoord::default_max_input_bytes();
  } catch (const dercoord::InputError& e) {
    throw UsageError(e.what());
  }
  dercoord::ValidatedCase loaded = load_case(o.case_path, max_bytes);
  apply_overrides(o, loaded.case_data);
  bool converged = false;
  const bool unbalanced = loaded.case_data.phase_model == dercoord::PhaseModel::Unbalanced;
  emit(o.step ? run_step_case(loaded, o, outputs, max_bytes, converged)
       : unbalanced ? run_case_3ph(loaded.case_data, loaded.network, converged)
                    : run_case(loaded.case_data, loaded.network, converged),
       outputs.result);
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
