#pragma once
/// One exception hierarchy for bad input, and the sink readers and validators report to.
/// Numerical outcomes (non-convergence, solver failure) are never exceptions: they are statuses
/// inside result structs.
#include <cstdint>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

namespace dercoord {

/// Base of every error dercoord throws on purpose.
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// A field of the input has a bad value or is missing. `path()` is the JSON-style path of the
/// field, e.g. `households[12].ev.s_kva`; what() is "<path>: <reason>".
class InputError : public Error {
 public:
  InputError(std::string path, const std::string& reason)
      : Error(path + ": " + reason), path_(std::move(path)), reason_(reason) {}
  const std::string& path() const noexcept { return path_; }
  const std::string& reason() const noexcept { return reason_; }

 private:
  std::string path_;
  std::string reason_;
};

/// The network's topology cannot be handled (loop, island, second parent, no slack).
/// `element()` names the offending node or branch, e.g. `lines[7] (id 42)`.
class TopologyError : public Error {
 public:
  TopologyError(std::string element, const std::string& reason)
      : Error(element + ": " + reason), element_(std::move(element)), reason_(reason) {}
  const std::string& element() const noexcept { return element_; }
  const std::string& reason() const noexcept { return reason_; }

 private:
  std::string element_;
  std::string reason_;
};

/// Which error a problem is: a bad field (InputError) or a network that cannot be handled
/// (TopologyError).
enum class ProblemKind : std::uint8_t { Input = 0, Topology = 1 };

inline const char* to_string(ProblemKind k) { return k == ProblemKind::Input ? "input" : "topology"; }

/// One problem of a document: the JSON path (or, for topology, the element) and the reason,
/// the two halves of the exception's what().
struct CaseProblem {
  std::string path;
  std::string reason;
  ProblemKind kind = ProblemKind::Input;
};

/// Where readers and validators report problems. One code path serves both uses:
/// - FirstError (the default): a report throws the InputError / TopologyError it describes,
///   so reading stops at the first problem, as `read_case` always has;
/// - Collect: a report is recorded and the caller goes on with its next field or element, so
///   one pass lists every problem (`case_problems`).
/// Code that throws (conversions, lookups) is wrapped in `attempt`, the recovery point.
class ProblemSink {
 public:
  enum class Mode : std::uint8_t { FirstError = 0, Collect = 1 };

  explicit ProblemSink(Mode mode = Mode::FirstError) : mode_(mode) {}

  void input(std::string path, const std::string& reason) {
    if (mode_ == Mode::FirstError) throw InputError(std::move(path), reason);
    problems_.push_back({std::move(path), reason, ProblemKind::Input});
  }
  void topology(std::string element, const std::string& reason) {
    if (mode_ == Mode::FirstError) throw TopologyError(std::move(element), reason);
    problems_.push_back({std::move(element), reason, ProblemKind::Topology});
  }
  /// Reports `reason` at `path` unless `ok`; returns `ok`, so that checks depending on this
  /// value can be skipped (in Collect mode they would only echo this problem).
  bool require(bool ok, const std::string& path, const std::string& reason) {
    if (!ok) input(path, reason);
    return ok;
  }
  /// The same for the field `base + field` (e.g. "households[3]" + ".pv.s_kva"), whose path
  /// and reason are built only when the check fails: validating every step of a closed loop
  /// would otherwise spend most of its time making strings nobody reads.
  bool require(bool ok, const std::string& base, const char* field, const char* reason) {
    if (!ok) input(base + field, reason);
    return ok;
  }
  /// The same for a base that becomes a string only through `base + field` (e.g. a household's
  /// index and device), so that not even the base is built while the checks pass.
  template <class Base, class = std::enable_if_t<!std::is_convertible_v<Base, std::string>>>
  bool require(bool ok, const Base& base, const char* field, const char* reason) {
    if (!ok) input(base + field, reason);
    return ok;
  }

  /// Runs `step`. In Collect mode an InputError / TopologyError it throws is recorded and false
  /// returned (the step's remaining checks are skipped); in FirstError mode it propagates.
  template <class Step>
  bool attempt(Step&& step) {
    if (mode_ == Mode::FirstError) {
      step();
      return true;
    }
    try {
      step();
      return true;
    } catch (const InputError& e) {
      problems_.push_back({e.path(), e.reason(), ProblemKind::Input});
    } catch (const TopologyError& e) {
      problems_.push_back({e.element(), e.reason(), ProblemKind::Topology});
    }
    return false;
  }

  std::size_t count() const noexcept { return problems_.size(); }
  const std::vector<CaseProblem>& problems() const noexcept { return problems_; }

 private:
  Mode mode_;
  std::vector<CaseProblem> problems_;
};

}  // namespace dercoord
