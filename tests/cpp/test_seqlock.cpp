#include <doctest/doctest.h>

#include <atomic>
#include <cstdint>
#include <thread>

#include "telehaptic/seqlock.hpp"

namespace {
struct Pair {
  std::uint64_t a = 0;
  std::uint64_t b = 0;  // always equal to a: a torn read would show a != b
  double c = 0.0;
};
}  // namespace

TEST_CASE("seqlock: store then load round-trips and counts versions") {
  telehaptic::Seqlock<Pair> lock;
  const std::uint64_t v0 = lock.version();
  lock.store(Pair{7, 7, 1.5});
  const Pair p = lock.load();
  CHECK(p.a == 7);
  CHECK(p.c == 1.5);
  CHECK(lock.version() == v0 + 1);
}

TEST_CASE("seqlock: a reader racing the writer never sees a torn value") {
  telehaptic::Seqlock<Pair> lock;
  std::atomic<bool> done{false};
  std::thread writer([&] {
    for (std::uint64_t i = 1; i <= 200000; ++i) lock.store(Pair{i, i, static_cast<double>(i)});
    done = true;
  });
  std::uint64_t reads = 0, last = 0;
  bool torn = false, backwards = false;
  while (!done) {
    const Pair p = lock.load();
    torn = torn || p.a != p.b || static_cast<double>(p.a) != p.c;
    backwards = backwards || p.a < last;
    last = p.a;
    ++reads;
  }
  writer.join();
  CHECK_FALSE(torn);
  CHECK_FALSE(backwards);
  CHECK(lock.load().a == 200000);
  CHECK(reads > 0);
}
