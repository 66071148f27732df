#pragma once
/// The coordination model, as one include: the generic term store (`qcqp_terms.hpp`), the
/// warm-start identity (`model_keys.hpp`), the DistFlow formulation with its per-step data and
/// readouts (`distflow_model.hpp`) and the solve statuses of the Ipopt adapter
/// (`ipopt_socp.hpp`). Kept so that code written against the single header it used to be
/// compiles unchanged; new code includes the one it needs.
#include "dercoord/distflow_model.hpp"
#include "dercoord/ipopt_socp.hpp"
#include "dercoord/model_keys.hpp"
#include "dercoord/qcqp_terms.hpp"
