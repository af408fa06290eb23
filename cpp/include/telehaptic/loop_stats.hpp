// Allocation-free timing statistics for a periodic loop.
//
// Values are nanoseconds in a log-linear histogram (exact below 128 ns, then 64 sub-bins per
// power of two: under 1.6 % relative error from 128 ns to 68 s), so p50/p99 come out of fixed
// storage with no sorting and no allocation. One thread (the loop) records; any thread may
// read at any time. Bins are relaxed atomics: a concurrent read sees every bin consistently,
// though a tick recorded during the read may be counted in one histogram and not yet another.
#pragma once

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>

namespace telehaptic {

class LogHistogram {
 public:
  static constexpr int kSubBits = 7;  // 128 exact bins, then 64 per octave
  static constexpr std::size_t kBins = 2048;
  static constexpr std::int64_t kMaxValueNs = std::int64_t{1} << 36;  // ~68.7 s; larger clamps

  static std::size_t bin_of(std::int64_t value_ns) noexcept;
  static std::int64_t bin_lower_ns(std::size_t bin) noexcept;
  static std::int64_t bin_upper_ns(std::size_t bin) noexcept;  // exclusive

  // Writer (one thread only).
  void record(std::int64_t value_ns) noexcept;
  void clear() noexcept;

  // Readers.
  std::uint64_t count() const noexcept { return count_.load(std::memory_order_relaxed); }
  std::int64_t max_ns() const noexcept { return max_.load(std::memory_order_relaxed); }
  std::int64_t min_ns() const noexcept { return min_.load(std::memory_order_relaxed); }
  double mean_ns() const noexcept;
  // The value below which `fraction` (0..1) of the samples lie: midpoint of the bin that holds
  // that rank (clamped to the observed max). 0 when empty.
  std::int64_t percentile_ns(double fraction) const noexcept;
  std::uint64_t bin_count(std::size_t bin) const noexcept {
    return bins_[bin].load(std::memory_order_relaxed);
  }

 private:
  std::array<std::atomic<std::uint64_t>, kBins> bins_{};
  std::atomic<std::uint64_t> count_{0};
  std::atomic<std::int64_t> sum_{0};
  std::atomic<std::int64_t> max_{0};
  std::atomic<std::int64_t> min_{0};
};

// Summary figures, copied out for Python.
struct HistogramSummary {
  std::uint64_t count = 0;
  std::int64_t min_ns = 0;
  std::int64_t p50_ns = 0;
  std::int64_t p99_ns = 0;
  std::int64_t max_ns = 0;
  double mean_ns = 0.0;
};

struct LoopStatsSummary {
  std::uint64_t ticks = 0;
  std::uint64_t overruns = 0;        // ticks whose work ended after the next deadline
  std::uint64_t skipped_ticks = 0;   // deadlines dropped by the "skip" overrun policy
  HistogramSummary period;           // wake-to-wake interval
  HistogramSummary lateness;         // wake time minus deadline
  HistogramSummary work;             // time spent in the tick function
};

class LoopStats {
 public:
  // Writer (the loop thread).
  void record(std::int64_t period_ns, std::int64_t lateness_ns, std::int64_t work_ns,
              bool overrun) noexcept;
  void add_skipped(std::uint64_t count) noexcept;
  void clear() noexcept;

  // Readers.
  LoopStatsSummary summary() const noexcept;
  const LogHistogram& period() const noexcept { return period_; }
  const LogHistogram& lateness() const noexcept { return lateness_; }
  const LogHistogram& work() const noexcept { return work_; }

 private:
  LogHistogram period_;
  LogHistogram lateness_;
  LogHistogram work_;
  std::atomic<std::uint64_t> ticks_{0};
  std::atomic<std::uint64_t> overruns_{0};
  std::atomic<std::uint64_t> skipped_{0};
};

HistogramSummary summarize(const LogHistogram& histogram) noexcept;

}  // namespace telehaptic
