#pragma once
/// One exception hierarchy for bad input. Numerical outcomes (non-convergence, solver failure)
/// are never exceptions: they are statuses inside result structs.
#include <stdexcept>
#include <string>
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
      : Error(path + ": " + reason), path_(std::move(path)) {}
  const std::string& path() const noexcept { return path_; }

 private:
  std::string path_;
};

/// The network's topology cannot be handled (loop, island, second parent, no slack).
/// `element()` names the offending node or branch, e.g. `lines[7] (id 42)`.
class TopologyError : public Error {
 public:
  TopologyError(std::string element, const std::string& reason)
      : Error(element + ": " + reason), element_(std::move(element)) {}
  const std::string& element() const noexcept { return element_; }

 private:
  std::string element_;
};

}  // namespace dercoord
