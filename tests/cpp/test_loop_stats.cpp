#include <doctest/doctest.h>

#include <cstdint>

#include "telehaptic/loop_stats.hpp"

using telehaptic::LogHistogram;

TEST_CASE("log histogram: bins are contiguous and cover every value") {
  for (std::size_t bin = 0; bin + 1 < LogHistogram::kBins; ++bin) {
    if (LogHistogram::bin_lower_ns(bin) >= LogHistogram::kMaxValueNs) break;
    REQUIRE(LogHistogram::bin_upper_ns(bin) > LogHistogram::bin_lower_ns(bin));
    REQUIRE(LogHistogram::bin_upper_ns(bin) == LogHistogram::bin_lower_ns(bin + 1));
  }
  for (const std::int64_t v : {0LL, 1LL, 127LL, 128LL, 129LL, 1000LL, 999999LL, 1000000LL,
                               123456789LL, (1LL << 36) - 1}) {
    const std::size_t bin = LogHistogram::bin_of(v);
    CHECK(LogHistogram::bin_lower_ns(bin) <= v);
    CHECK(v < LogHistogram::bin_upper_ns(bin));
  }
}

TEST_CASE("log histogram: relative resolution better than 1.6 % above 128 ns") {
  for (std::int64_t v = 128; v < (1LL << 30); v = v * 3 / 2 + 1) {
    const std::size_t bin = LogHistogram::bin_of(v);
    const double width = static_cast<double>(LogHistogram::bin_upper_ns(bin) - LogHistogram::bin_lower_ns(bin));
    CHECK(width / static_cast<double>(v) <= 1.0 / 64.0 + 1e-12);
  }
}

TEST_CASE("log histogram: percentiles of a known distribution") {
  LogHistogram h;
  for (int i = 1; i <= 1000; ++i) h.record(i * 1000);  // 1 us .. 1 ms uniformly
  CHECK(h.count() == 1000);
  CHECK(h.max_ns() == 1000000);
  CHECK(h.min_ns() == 1000);
  CHECK(h.percentile_ns(0.5) == doctest::Approx(500000).epsilon(0.02));
  CHECK(h.percentile_ns(0.99) == doctest::Approx(990000).epsilon(0.02));
  CHECK(h.percentile_ns(1.0) <= 1000000);
  CHECK(h.mean_ns() == doctest::Approx(500500.0));
  h.clear();
  CHECK(h.count() == 0);
  CHECK(h.percentile_ns(0.5) == 0);
}

TEST_CASE("loop stats: counters, negative period means no sample, clear") {
  telehaptic::LoopStats stats;
  stats.record(-1, 5000, 2000, false);
  stats.record(1000000, 7000, 3000, true);
  stats.add_skipped(2);
  const auto s = stats.summary();
  CHECK(s.ticks == 2);
  CHECK(s.overruns == 1);
  CHECK(s.skipped_ticks == 2);
  CHECK(s.period.count == 1);
  CHECK(s.lateness.count == 2);
  CHECK(s.lateness.max_ns == 7000);
  stats.clear();
  CHECK(stats.summary().ticks == 0);
}
