// Helpers of bind_link.cpp that other bindings reuse.
#pragma once

#include <pybind11/pybind11.h>

#include "telehaptic/link.hpp"

namespace telehaptic::bindings {

// LinkStats as the dict LinkEndpoint.stats() returns.
pybind11::dict link_stats_dict(const link::LinkStats& stats);

}  // namespace telehaptic::bindings
