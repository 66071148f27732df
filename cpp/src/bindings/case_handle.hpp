#pragma once
// The Python-side owner of one case: the validated case, its network (built once) and the
// schedules' node injections, so repeated solves pay for nothing but the sweep.
#include <memory>

#include <nlohmann/json.hpp>

#include "dercoord/case.hpp"
#include "dercoord/network.hpp"
#include "dercoord/phase_network.hpp"

namespace dercoord::bindings {

struct CaseHandle {
  Case case_;
  Network net;
  nlohmann::json coordination_raw;  // the case's "coordination" object, read by run_step
  VectorXd scheduled_p_kw;          // node injections at the schedules (case node order)
  VectorXd scheduled_q_kvar;
  RowMatrixXd scheduled_p3_kw;      // nodes x 3: the same per phase (phase_node_injections)
  RowMatrixXd scheduled_q3_kvar;
  std::shared_ptr<const PhaseNetwork> phase_net;  // the phase frame, built once

  static CaseHandle from_json_text(const std::string& text);
};

}  // namespace dercoord::bindings
