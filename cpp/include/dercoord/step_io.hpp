#pragma once
/// JSON read for one operation step: the case's optional `coordination` options object and the
/// solver point. (The step's result document is written by result_json.hpp, included here for
/// the callers that found step_result_to_json in this header.)
///
/// Options object (every key optional, defaults of CoordinationOptions; `meta` ignored):
///   tol (> 0), max_iter (int >= 1), max_cpu_time_s (> 0), max_recheck_rounds (int >= 0),
///   slack_penalty (> 0, multiple of the largest device cost), recheck_tol_vm_pu (>= 0),
///   recheck_tol_loading_percent (>= 0), tighten_margin_vm_pu (>= 0),
///   tighten_margin_loading_percent (>= 0), unmet_slack_tol (> 0), gap_tol_relative (> 0),
///   gap_loss_cost_factor (> 0), print_level (int 0..12), linear_solver ("ldl" | "mumps"),
///   warm_start_bound_push (in (0, 0.5]).
#include <string>

#include <nlohmann/json.hpp>

#include "dercoord/result_json.hpp"
#include "dercoord/step.hpp"

namespace dercoord {

/// A solver point (StepOptions::warm_start, CoordinationResult::solver_point) as JSON:
/// {"format": "dercoord-solver-point", "layout": <uint64>, "grid": <uint64>, "x": [...],
///  "z_lo": [...], "z_hi": [...], "lambda": [...], "var_keys": [...], "row_keys": [...]}
/// (pu and unscaled multipliers; meaningful only to a later step of the same grid).
inline constexpr const char* kSolverPointFormat = "dercoord-solver-point";
nlohmann::json solver_point_to_json(const PrimalDualPoint& p);
/// Throws InputError("<path>.<key>", ...) for a missing key, a wrong format tag or a
/// non-numeric entry (whether the point fits a model is decided later, by warm_start_problem).
PrimalDualPoint solver_point_from_json(const nlohmann::json& j,
                                       const std::string& path = "warm_start");
/// The keys a solver point object may have (format, layout, grid, x, z_lo, z_hi, lambda,
/// var_keys, row_keys); any other is refused ("unknown field"), as in cases.
bool is_solver_point_key(const std::string& key);
/// The point's own consistency, for every reader of solver points (JSON and Python): z_lo /
/// z_hi / var_keys sized like x, row_keys like lambda, every key of a known element kind and
/// none twice. Throws InputError("<path>.<key>[i]", ...).
void check_solver_point(const PrimalDualPoint& p, const std::string& path);

/// Parse the `coordination` object. Throws InputError("<path>.<key>", ...) for unknown keys
/// ("unknown field"), wrong types and out-of-range values.
CoordinationOptions read_coordination_options(const nlohmann::json& obj,
                                              const std::string& path = "coordination");
/// Read the keys of `obj` into `o`, leaving the others as they are (same checks and messages):
/// the command line's options on top of the case's, each object read once.
void update_coordination_options(const nlohmann::json& obj, CoordinationOptions& o,
                                 const std::string& path = "coordination");

}  // namespace dercoord
