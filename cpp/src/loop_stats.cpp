#include "telehaptic/loop_stats.hpp"

#include <algorithm>

namespace telehaptic {
namespace {

int bit_width(std::uint64_t value) noexcept {
  int width = 0;
  while (value != 0U) {
    ++width;
    value >>= 1U;
  }
  return width;
}

// Single writer: a plain load + store is enough and cheaper than an atomic read-modify-write.
template <typename T>
void bump(std::atomic<T>& counter, T by) noexcept {
  counter.store(counter.load(std::memory_order_relaxed) + by, std::memory_order_relaxed);
}

}  // namespace

std::size_t LogHistogram::bin_of(std::int64_t value_ns) noexcept {
  const std::uint64_t value =
      static_cast<std::uint64_t>(std::clamp<std::int64_t>(value_ns, 0, kMaxValueNs - 1));
  const int shift = std::max(0, bit_width(value) - kSubBits);
  const std::uint64_t sub_bins = std::uint64_t{1} << (kSubBits - 1);  // 64
  return static_cast<std::size_t>(sub_bins * static_cast<std::uint64_t>(shift) + (value >> shift));
}

std::int64_t LogHistogram::bin_lower_ns(std::size_t bin) noexcept {
  constexpr std::size_t kExact = std::size_t{1} << kSubBits;  // 128
  constexpr std::size_t kSub = kExact / 2;                    // 64
  if (bin < kExact) return static_cast<std::int64_t>(bin);
  const std::size_t shift = bin / kSub - 1;
  const std::size_t mantissa = bin - kSub * shift;
  return static_cast<std::int64_t>(mantissa << shift);
}

std::int64_t LogHistogram::bin_upper_ns(std::size_t bin) noexcept {
  return bin + 1 < kBins ? bin_lower_ns(bin + 1) : kMaxValueNs;
}

void LogHistogram::record(std::int64_t value_ns) noexcept {
  const std::int64_t value = std::max<std::int64_t>(value_ns, 0);
  bump(bins_[bin_of(value)], std::uint64_t{1});
  const std::uint64_t before = count_.load(std::memory_order_relaxed);
  if (before == 0 || value < min_.load(std::memory_order_relaxed)) {
    min_.store(value, std::memory_order_relaxed);
  }
  if (before == 0 || value > max_.load(std::memory_order_relaxed)) {
    max_.store(value, std::memory_order_relaxed);
  }
  bump(sum_, value);
  count_.store(before + 1, std::memory_order_relaxed);
}

void LogHistogram::clear() noexcept {
  for (auto& bin : bins_) bin.store(0, std::memory_order_relaxed);
  count_.store(0, std::memory_order_relaxed);
  sum_.store(0, std::memory_order_relaxed);
  max_.store(0, std::memory_order_relaxed);
  min_.store(0, std::memory_order_relaxed);
}

double LogHistogram::mean_ns() const noexcept {
  const std::uint64_t n = count();
  return n == 0 ? 0.0
                : static_cast<double>(sum_.load(std::memory_order_relaxed)) /
                      static_cast<double>(n);
}

std::int64_t LogHistogram::percentile_ns(double fraction) const noexcept {
  // Count from the bins themselves so that a concurrent record cannot push the rank past them.
  std::uint64_t total = 0;
  for (const auto& bin : bins_) total += bin.load(std::memory_order_relaxed);
  if (total == 0) return 0;
  const double clamped = std::clamp(fraction, 0.0, 1.0);
  const auto rank = std::max<std::uint64_t>(
      1, static_cast<std::uint64_t>(clamped * static_cast<double>(total) + 0.5));
  std::uint64_t seen = 0;
  for (std::size_t i = 0; i < kBins; ++i) {
    seen += bins_[i].load(std::memory_order_relaxed);
    if (seen >= rank) {
      const std::int64_t lower = bin_lower_ns(i);
      const std::int64_t upper = bin_upper_ns(i);
      const std::int64_t mid = lower + (upper - lower - 1) / 2;
      return std::min(mid, std::max(max_ns(), lower));
    }
  }
  return max_ns();
}

HistogramSummary summarize(const LogHistogram& histogram) noexcept {
  HistogramSummary out;
  out.count = histogram.count();
  out.min_ns = histogram.min_ns();
  out.p50_ns = histogram.percentile_ns(0.50);
  out.p99_ns = histogram.percentile_ns(0.99);
  out.max_ns = histogram.max_ns();
  out.mean_ns = histogram.mean_ns();
  return out;
}

void LoopStats::record(std::int64_t period_ns, std::int64_t lateness_ns, std::int64_t work_ns,
                       bool overrun) noexcept {
  // The first tick has no previous wake: period_ns < 0 means "no period sample".
  if (period_ns >= 0) period_.record(period_ns);
  lateness_.record(lateness_ns);
  work_.record(work_ns);
  if (overrun) bump(overruns_, std::uint64_t{1});
  bump(ticks_, std::uint64_t{1});
}

void LoopStats::add_skipped(std::uint64_t count) noexcept { bump(skipped_, count); }

void LoopStats::clear() noexcept {
  period_.clear();
  lateness_.clear();
  work_.clear();
  ticks_.store(0, std::memory_order_relaxed);
  overruns_.store(0, std::memory_order_relaxed);
  skipped_.store(0, std::memory_order_relaxed);
}

LoopStatsSummary LoopStats::summary() const noexcept {
  LoopStatsSummary out;
  out.ticks = ticks_.load(std::memory_order_relaxed);
  out.overruns = overruns_.load(std::memory_order_relaxed);
  out.skipped_ticks = skipped_.load(std::memory_order_relaxed);
  out.period = summarize(period_);
  out.lateness = summarize(lateness_);
  out.work = summarize(work_);
  return out;
}

}  // namespace telehaptic
