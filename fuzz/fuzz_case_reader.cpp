// libFuzzer harness: JSON text -> parse_case -> Network::build -> power flow at the schedules
// (the unbalanced one too when the case asks for it: PhaseNetwork, per-phase injections);
// the same text as a solver point file (dercoord_cli --warm-start). Bad input must end in a
// dercoord::Error; anything else (another exception, a sanitizer report, a converged result
// with non-finite numbers) is a finding.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "dercoord/case.hpp"
#include "dercoord/case_io.hpp"
#include "dercoord/errors.hpp"
#include "dercoord/phase_network.hpp"
#include "dercoord/power_flow_3ph.hpp"
#include "dercoord/step_io.hpp"
#include "fuzz_common.hpp"

namespace {

void read_build_solve(const std::string& text) {
  using namespace dercoord;
  const Case c = parse_case(text);
  const Network net = Network::build(c.network);
  std::vector<HouseholdSetpoint> schedules;
  schedules.reserve(c.households.size());
  for (const Household& h : c.households) schedules.push_back(scheduled_setpoint(h));
  VectorXd p_kw, q_kvar;
  node_injections(net, c.households, schedules, p_kw, q_kvar);
  PowerFlowOptions opt = c.power_flow;
  // The case may ask for 2^31 sweeps; a slow input is not a finding, so cap the work.
  opt.max_iter = std::min(opt.max_iter, 200);
  fuzz::check_power_flow(net, solve_power_flow(net, p_kw, q_kvar, opt));
  if (c.phase_model == PhaseModel::Unbalanced) {
    const PhaseNetwork phases(net);
    RowMatrixXd p3, q3;
    phase_node_injections(net, c.households, schedules, p3, q3);
    fuzz::check_power_flow_3ph(net, solve_power_flow_3ph(phases, p3, q3, opt));
  }
}

void read_solver_point(const std::string& text) {
  const dercoord::PrimalDualPoint p =
      dercoord::solver_point_from_json(dercoord::parse_case_json(text));
  for (double v : p.x)
    if (!std::isfinite(v)) dercoord::fuzz::fail("a non-finite number passed the solver point reader");
}

/// Once per run, before the fuzzing: random bytes of the input size cap (256 MiB), from text
/// and through the file reader (a temporary file), must be refused with a dercoord::Error
/// within seconds; then the same bytes with an object start, which the reader must stop at
/// the first syntax error, not after reading them all. (docs/bad_input.md, "Input size".)
void size_cap_sized_random_input() {
  const std::size_t size = dercoord::kDefaultMaxInputMib << 20;
  std::string text(size, '\0');
  std::mt19937_64 rng(20261217);
  for (std::size_t k = 0; k + 8 <= size; k += 8) {
    const std::uint64_t r = rng();
    std::memcpy(&text[k], &r, 8);
  }
  char path[] = "/tmp/dercoord_fuzz_size_cap_XXXXXX";
  const int fd = ::mkstemp(path);
  if (fd < 0) dercoord::fuzz::fail("cannot create the temporary file of the size-cap input");
  for (const char first : {'\x00', '{'}) {
    text[0] = first;
    if (::pwrite(fd, text.data(), text.size(), 0) != static_cast<ssize_t>(text.size()))
      dercoord::fuzz::fail("cannot write the size-cap input");
    const auto t0 = std::chrono::steady_clock::now();
    for (int pass = 0; pass < 2; ++pass) {
      try {
        if (pass == 0) read_build_solve(text);
        else dercoord::read_json_file(path);
        dercoord::fuzz::fail("random bytes of the size cap were accepted");
      } catch (const dercoord::Error&) {
      }
    }
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (s > 20.0) dercoord::fuzz::fail("random bytes of the size cap took more than 20 s to refuse");
    std::fprintf(stderr, "fuzz_case_reader: size-cap random input (first byte 0x%02x) refused in %.3f s\n",
                 static_cast<unsigned>(static_cast<unsigned char>(first)), s);
  }
  ::close(fd);
  ::unlink(path);
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int* /*argc*/, char*** /*argv*/) {
  size_cap_sized_random_input();
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    read_build_solve(text);
  } catch (const dercoord::Error&) {
    // Rejected with a message: the intended outcome for bad input.
  }
  try {
    read_solver_point(text);
  } catch (const dercoord::Error&) {
  }
  return 0;
}
