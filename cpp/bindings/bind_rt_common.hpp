// Helpers shared by bind_rt_loop.cpp and bind_falcon.cpp (defined in bind_rt_loop.cpp).
#pragma once

#include <pybind11/pybind11.h>

#include <string>

#include "telehaptic/loop_stats.hpp"
#include "telehaptic/rt_loop.hpp"

namespace telehaptic::bindings {
namespace py = pybind11;

OverrunPolicy parse_overrun_policy(const std::string& name);
RtLoopConfig make_rt_config(double period_s, int priority, int cpu, bool lock_memory,
                            const std::string& overrun_policy);
py::dict stats_dict(const LoopStatsSummary& summary);
py::dict status_dict(const RtStatus& status);
py::tuple histogram_bins(const LogHistogram& histogram);
const LogHistogram& pick_histogram(const LoopStats& stats, const std::string& name);

}  // namespace telehaptic::bindings
