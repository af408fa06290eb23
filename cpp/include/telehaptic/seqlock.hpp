// A single-writer sequence lock: the real-time thread publishes a value, any number of readers
// (Python, other threads) copy it without ever blocking the writer.
//
// The payload is stored as relaxed atomic 64-bit words, so a reader racing the writer is not a
// data race in the C++ memory model; the sequence counter tells the reader whether its copy
// was torn (odd, or changed while copying), and then it simply tries again.
#pragma once

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <type_traits>

namespace telehaptic {

template <typename T>
class Seqlock {
  static_assert(std::is_trivially_copyable_v<T>, "Seqlock payloads must be trivially copyable");

 public:
  Seqlock() noexcept { store(T{}); }
  explicit Seqlock(const T& initial) noexcept { store(initial); }
  Seqlock(const Seqlock&) = delete;
  Seqlock& operator=(const Seqlock&) = delete;

  // Writer side: wait-free, allocation-free. Only one thread may write.
  void store(const T& value) noexcept {
    std::array<std::uint64_t, kWords> words{};
    std::memcpy(words.data(), &value, sizeof(T));
    const std::uint64_t seq = sequence_.load(std::memory_order_relaxed);
    sequence_.store(seq + 1, std::memory_order_relaxed);  // odd: write in progress
    std::atomic_thread_fence(std::memory_order_release);
    for (std::size_t i = 0; i < kWords; ++i) {
      words_[i].store(words[i], std::memory_order_relaxed);
    }
    sequence_.store(seq + 2, std::memory_order_release);
  }

  // Reader side: never blocks the writer; retries while a write is in progress.
  T load() const noexcept {
    T value{};
    while (!try_load(value)) {
    }
    return value;
  }

  // One attempt; false if the copy would be torn.
  bool try_load(T& out) const noexcept {
    const std::uint64_t before = sequence_.load(std::memory_order_acquire);
    if ((before & 1U) != 0U) return false;
    std::array<std::uint64_t, kWords> words{};
    for (std::size_t i = 0; i < kWords; ++i) {
      words[i] = words_[i].load(std::memory_order_relaxed);
    }
    std::atomic_thread_fence(std::memory_order_acquire);
    if (sequence_.load(std::memory_order_relaxed) != before) return false;
    std::memcpy(static_cast<void*>(&out), words.data(), sizeof(T));
    return true;
  }

  // How many values have been published (useful to see whether anything new arrived).
  std::uint64_t version() const noexcept {
    return sequence_.load(std::memory_order_acquire) / 2;
  }

 private:
  static constexpr std::size_t kWords = (sizeof(T) + sizeof(std::uint64_t) - 1) / sizeof(std::uint64_t);
  std::atomic<std::uint64_t> sequence_{0};
  std::array<std::atomic<std::uint64_t>, kWords> words_{};
};

}  // namespace telehaptic
