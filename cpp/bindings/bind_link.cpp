// Python face of link.hpp and hmac_sha256.hpp: the packet structs, encode/decode to bytes (for
// golden-byte tests and the relay), a LinkEndpoint for the Python slave (socket calls run
// without the GIL), SHA-256/HMAC for cross-checks against hashlib, and two private benchmark
// harnesses (_link_loopback_benchmark, _link_codec_benchmark) that run entirely in C++ threads.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <memory>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <system_error>
#include <thread>
#include <vector>

#include "telehaptic/hmac_sha256.hpp"
#include "telehaptic/link.hpp"
#include "bind_link_common.hpp"

namespace py = pybind11;

namespace telehaptic::bindings {
namespace {

using namespace telehaptic::link;

// Raised (as telehaptic._core.LinkPacketError, a ValueError) by decode_packet.
class LinkPacketError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

std::vector<std::uint8_t> to_vector(const py::bytes& data) {
  const std::string text = data;
  return std::vector<std::uint8_t>(text.begin(), text.end());
}

std::optional<HmacSha256Key> make_key(const std::optional<py::bytes>& key) {
  if (!key) return std::nullopt;
  const std::vector<std::uint8_t> bytes = to_vector(*key);
  if (bytes.empty()) throw std::invalid_argument("key: an empty key is not a key; pass None");
  return HmacSha256Key(bytes.data(), bytes.size());
}

py::dict summary_dict(const LatencySummary& s) {
  py::dict d;
  d["count"] = s.count;
  d["min_s"] = s.min_s;
  d["p50_s"] = s.p50_s;
  d["p99_s"] = s.p99_s;
  d["max_s"] = s.max_s;
  d["mean_s"] = s.mean_s;
  return d;
}

py::dict stats_dict(const LinkStats& s) {
  py::dict d;
  d["sent"] = s.sent;
  d["send_failures"] = s.send_failures;
  d["received"] = s.received;
  d["accepted"] = s.accepted;
  d["superseded"] = s.superseded;
  d["dropped"] = s.dropped;
  py::dict by_reason;
  for (std::size_t i = 1; i < kRejectReasonCount; ++i) {
    by_reason[reject_reason_name(static_cast<RejectReason>(i))] = s.dropped_by_reason[i];
  }
  d["dropped_by_reason"] = by_reason;
  d["lost"] = s.lost;
  d["resyncs"] = s.resyncs;
  d["receive_errors"] = s.receive_errors;
  d["last_send_errno"] = s.last_send_errno;
  d["last_receive_errno"] = s.last_receive_errno;
  d["last_sequence_sent"] = s.last_sequence_sent;
  d["newest_sequence_accepted"] = s.newest_sequence_accepted;
  d["since_last_valid_s"] = s.has_valid ? py::object(py::float_(s.since_last_valid_s)) : py::none();
  d["link_ok"] = s.link_ok;
  d["clocks_shared"] = s.clocks_shared;
  d["rtt"] = summary_dict(s.rtt);
  d["one_way"] = summary_dict(s.one_way);
  return d;
}

LinkRole parse_role(const std::string& role) {
  if (role == "master") return LinkRole::kMaster;
  if (role == "slave") return LinkRole::kSlave;
  throw std::invalid_argument("role must be 'master' or 'slave', got '" + role + "'");
}

ClockSharing parse_clock_sharing(const std::string& mode) {
  if (mode == "auto") return ClockSharing::kAuto;
  if (mode == "shared") return ClockSharing::kShared;
  if (mode == "separate") return ClockSharing::kSeparate;
  throw std::invalid_argument("clock_sharing must be 'auto', 'shared' or 'separate', got '" +
                              mode + "'");
}

// The endpoint plus a mutex: with the GIL released two Python threads could otherwise poll and
// send at once, and the C++ endpoint has one owner thread by contract.
class PyLinkEndpoint {
 public:
  explicit PyLinkEndpoint(const LinkEndpointConfig& config) : endpoint_(config) {}

  int poll() {
    const std::lock_guard<std::mutex> lock(mutex_);
    return endpoint_.poll();
  }
  std::string send_command(const MasterCommand& command) {
    const std::lock_guard<std::mutex> lock(mutex_);
    return send_result_name(endpoint_.send_command(command));
  }
  std::string send_feedback(const SlaveFeedback& feedback) {
    const std::lock_guard<std::mutex> lock(mutex_);
    return send_result_name(endpoint_.send_feedback(feedback));
  }
  std::optional<Packet> latest() {
    const std::lock_guard<std::mutex> lock(mutex_);
    if (!endpoint_.has_latest()) return std::nullopt;
    return endpoint_.latest();
  }
  void set_peer(const std::string& host, std::uint16_t port) {
    const std::lock_guard<std::mutex> lock(mutex_);
    endpoint_.set_peer(host, port);
  }
  bool wait_readable(double timeout_s) const { return endpoint_.wait_readable(timeout_s); }
  LinkEndpoint& endpoint() { return endpoint_; }

 private:
  std::mutex mutex_;
  LinkEndpoint endpoint_;
};

// ---- benchmark harnesses (private; used by tools/bench/link_bench.py) ----

void sleep_until_ns(std::int64_t deadline_ns) {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(deadline_ns / 1000000000LL);
  ts.tv_nsec = static_cast<long>(deadline_ns % 1000000000LL);
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
  }
}

LinkEndpointConfig bench_config(LinkRole role, const std::vector<std::uint8_t>& key) {
  LinkEndpointConfig c;
  c.role = role;
  c.local_host = "127.0.0.1";
  c.key = key;
  return c;
}

// mode "wire": the master sends at every tick and waits for the echo inside the tick, the slave
// answers on arrival: the link's own latency (kernel + wake-ups + codec).
// mode "tick": both sides only poll at their own 1 kHz ticks, as the real loops do: adds the
// time a packet waits in the socket for the next tick (up to one period each way).
py::dict loopback_benchmark(double duration_s, double rate_hz, const std::string& mode,
                            const std::optional<py::bytes>& key_bytes) {
  if (!(duration_s > 0) || !(rate_hz > 0)) {
    throw std::invalid_argument("duration_s and rate_hz must be > 0");
  }
  if (mode != "wire" && mode != "tick") throw std::invalid_argument("mode must be wire or tick");
  const std::vector<std::uint8_t> key = key_bytes ? to_vector(*key_bytes) : std::vector<std::uint8_t>{};
  LinkEndpoint master(bench_config(LinkRole::kMaster, key));
  LinkEndpoint slave(bench_config(LinkRole::kSlave, key));
  master.set_peer("127.0.0.1", slave.local_port());
  slave.set_peer("127.0.0.1", master.local_port());
  const auto period_ns = static_cast<std::int64_t>(1e9 / rate_hz);
  const auto ticks = static_cast<std::int64_t>(duration_s * rate_hz);
  const bool wire = mode == "wire";
  LatencyHistogram master_work;
  {
    py::gil_scoped_release release;
    std::atomic<bool> stop{false};
    const std::int64_t start = link_clock_ns() + 20 * period_ns;
    std::thread slave_thread([&] {
      MasterCommand last{};
      std::int64_t next = start + period_ns / 2;  // "tick" mode: half a period out of phase
      while (!stop.load(std::memory_order_relaxed)) {
        if (wire) {
          if (!slave.wait_readable(0.05)) continue;
          if (slave.poll() > 0) {
            last = slave.latest_command();
            SlaveFeedback f{};
            f.position_rad = last.target_rad;
            slave.send_feedback(f);
          }
        } else {
          sleep_until_ns(next);
          next += period_ns;
          if (slave.poll() > 0) last = slave.latest_command();
          SlaveFeedback f{};
          f.position_rad = last.target_rad;
          slave.send_feedback(f);
        }
      }
    });
    MasterCommand command{};
    for (std::int64_t k = 0; k < ticks; ++k) {
      const std::int64_t deadline = start + k * period_ns;
      sleep_until_ns(deadline);
      const std::int64_t work_start = link_clock_ns();
      master.poll();
      command.target_rad[0] = static_cast<double>(k) * 1e-4;
      master.send_command(command);
      master_work.record(link_clock_ns() - work_start);
      if (wire) {
        const std::uint64_t before = master.stats().accepted;
        while (master.stats().accepted == before) {
          const double left_s = static_cast<double>(deadline + period_ns - link_clock_ns()) * 1e-9;
          if (left_s <= 0 || !master.wait_readable(left_s)) break;
          master.poll();
        }
      }
    }
    stop.store(true);
    slave_thread.join();
  }
  py::dict result;
  result["mode"] = mode;
  result["ticks"] = ticks;
  result["master"] = stats_dict(master.stats());
  result["slave"] = stats_dict(slave.stats());
  result["master_tick_work"] = summary_dict(master_work.summary());
  return result;
}

// The platform floor for "wire": the same 1 kHz ping-pong of same-sized datagrams over plain
// sockets with no codec, no MAC and no bookkeeping.
py::dict raw_socket_floor(double duration_s, double rate_hz, std::size_t payload_bytes) {
  auto open = [] {
    const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
    socklen_t n = sizeof a;
    ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &n);
    return std::make_pair(fd, a);
  };
  const auto [master_fd, master_address] = open();
  const auto [slave_fd, slave_address] = open();
  LatencyHistogram rtt;
  const auto period_ns = static_cast<std::int64_t>(1e9 / rate_hz);
  const auto ticks = static_cast<std::int64_t>(duration_s * rate_hz);
  {
    py::gil_scoped_release release;
    std::atomic<bool> stop{false};
    std::thread echo([&, slave_fd = slave_fd, master_address = master_address] {
      std::vector<std::uint8_t> buffer(2048);
      while (!stop.load(std::memory_order_relaxed)) {
        pollfd entry{slave_fd, POLLIN, 0};
        if (::poll(&entry, 1, 50) <= 0) continue;
        const ssize_t got = ::recv(slave_fd, buffer.data(), buffer.size(), MSG_DONTWAIT);
        if (got > 0) {
          ::sendto(slave_fd, buffer.data(), static_cast<std::size_t>(got), 0,
                   reinterpret_cast<const sockaddr*>(&master_address), sizeof master_address);
        }
      }
    });
    std::vector<std::uint8_t> out(payload_bytes, 0x5a);
    std::vector<std::uint8_t> in(2048);
    const std::int64_t start = link_clock_ns() + 20 * period_ns;
    for (std::int64_t k = 0; k < ticks; ++k) {
      const std::int64_t deadline = start + k * period_ns;
      sleep_until_ns(deadline);
      const std::int64_t sent_ns = link_clock_ns();
      std::memcpy(out.data(), &sent_ns, sizeof sent_ns);
      ::sendto(master_fd, out.data(), out.size(), 0,
               reinterpret_cast<const sockaddr*>(&slave_address), sizeof slave_address);
      // Wait within the tick for this tick's echo; older echoes that were late are recorded
      // too (with their true RTT) so that a late reply never shifts the pairing.
      bool answered = false;
      while (!answered) {
        const std::int64_t left_ns = deadline + period_ns - link_clock_ns();
        if (left_ns <= 0) break;
        pollfd entry{master_fd, POLLIN, 0};
        const int wait_ms = static_cast<int>((left_ns + 999999) / 1000000);
        if (::poll(&entry, 1, wait_ms) <= 0) break;
        while (::recv(master_fd, in.data(), in.size(), MSG_DONTWAIT) > 0) {
          std::int64_t echoed = 0;
          std::memcpy(&echoed, in.data(), sizeof echoed);
          rtt.record(link_clock_ns() - echoed);
          answered = answered || echoed == sent_ns;
        }
      }
    }
    stop.store(true);
    echo.join();
  }
  ::close(master_fd);
  ::close(slave_fd);
  py::dict result;
  result["rtt"] = summary_dict(rtt.summary());
  result["ticks"] = ticks;
  return result;
}

// A C++ master on its own 1 kHz thread (poll, then send, every tick: the real loop's shape),
// for benchmarking a slave written in Python against it.
class BenchMaster {
 public:
  BenchMaster(double rate_hz, const std::optional<py::bytes>& key)
      : period_ns_(static_cast<std::int64_t>(1e9 / rate_hz)),
        endpoint_(bench_config(LinkRole::kMaster,
                               key ? to_vector(*key) : std::vector<std::uint8_t>{})) {
    if (!(rate_hz > 0)) throw std::invalid_argument("rate_hz must be > 0");
  }
  ~BenchMaster() { stop(); }
  std::uint16_t local_port() const { return endpoint_.local_port(); }
  void start(std::uint16_t slave_port) {
    if (thread_.joinable()) throw std::logic_error("already started");
    endpoint_.set_peer("127.0.0.1", slave_port);
    stop_.store(false);
    thread_ = std::thread([this] {
      MasterCommand command{};
      std::int64_t deadline = link_clock_ns() + period_ns_;
      std::int64_t k = 0;
      while (!stop_.load(std::memory_order_relaxed)) {
        sleep_until_ns(deadline);
        deadline += period_ns_;
        endpoint_.poll();
        command.target_rad[0] = static_cast<double>(k++) * 1e-4;
        endpoint_.send_command(command);
      }
    });
  }
  void stop() {
    stop_.store(true);
    if (thread_.joinable()) thread_.join();
  }
  LinkStats stats() const { return endpoint_.stats(); }

 private:
  const std::int64_t period_ns_;
  LinkEndpoint endpoint_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

py::dict codec_benchmark(std::int64_t iterations) {
  if (iterations < 1) throw std::invalid_argument("iterations must be >= 1");
  const std::vector<std::uint8_t> secret = {'b', 'e', 'n', 'c', 'h'};
  const HmacSha256Key key(secret.data(), secret.size());
  Packet command;
  command.header.kind = PacketKind::kMasterCommand;
  command.command.target_rad = {0.1, 0.2, 0.3, 0.4};
  command.command.k_p = 3.0;
  Packet feedback;
  feedback.header.kind = PacketKind::kSlaveFeedback;
  feedback.feedback.stiffness = {1e4, 2e4, 3e4};
  std::vector<std::pair<std::string, double>> figures;
  {
    py::gil_scoped_release release;
    std::array<std::uint8_t, kMaxPacketBytes> buffer{};
    volatile std::size_t sink = 0;
    auto time_ns = [&](auto&& body) {
      const std::int64_t t0 = link_clock_ns();
      for (std::int64_t i = 0; i < iterations; ++i) body(i);
      return static_cast<double>(link_clock_ns() - t0) / static_cast<double>(iterations);
    };
    for (const HmacSha256Key* k : {static_cast<const HmacSha256Key*>(nullptr), &key}) {
      const std::string suffix = k ? "_mac" : "";
      for (Packet* p : {&command, &feedback}) {
        const std::string name = std::string(packet_kind_name(p->header.kind)) + suffix;
        figures.emplace_back("encode_" + name + "_ns", time_ns([&](std::int64_t i) {
          p->header.sequence = static_cast<std::uint32_t>(i);
          sink = sink + encode(*p, k, buffer.data(), buffer.size());
        }));
        const std::size_t size = encode(*p, k, buffer.data(), buffer.size());
        Packet out;
        figures.emplace_back("decode_" + name + "_ns", time_ns([&](std::int64_t) {
          sink = sink + static_cast<std::size_t>(decode(buffer.data(), size, k, out).reason);
        }));
      }
    }
  }
  py::dict result;
  for (const auto& [name, value] : figures) result[name.c_str()] = value;
  result["iterations"] = iterations;
  return result;
}

}  // namespace

py::dict link_stats_dict(const link::LinkStats& stats) { return stats_dict(stats); }

void bind_link(py::module_& m) {
  m.attr("LINK_VERSION") = kVersion;
  m.attr("LINK_MAGIC") = py::bytes(reinterpret_cast<const char*>(kMagic.data()), kMagic.size());
  m.attr("LINK_HEADER_BYTES") = kHeaderBytes;
  m.attr("LINK_MAC_TAG_BYTES") = kMacTagBytes;
  py::list reasons;
  for (std::size_t i = 0; i < kRejectReasonCount; ++i) {
    reasons.append(reject_reason_name(static_cast<RejectReason>(i)));
  }
  m.attr("LINK_REJECT_REASONS") = reasons;

  py::enum_<PacketKind>(m, "LinkPacketKind")
      .value("MASTER_COMMAND", PacketKind::kMasterCommand)
      .value("SLAVE_FEEDBACK", PacketKind::kSlaveFeedback);
  py::enum_<EstimatorPhase>(m, "LinkPhase")
      .value("IDLE", EstimatorPhase::kIdle)
      .value("PRE_ESTIMATING", EstimatorPhase::kPreEstimating)
      .value("GRASPING", EstimatorPhase::kGrasping)
      .value("STOPPED", EstimatorPhase::kStopped);

  py::class_<PacketHeader>(m, "LinkPacketHeader", "Link packet header (see link.hpp).")
      .def(py::init<>())
      .def_readwrite("kind", &PacketHeader::kind)
      .def_readwrite("authenticated", &PacketHeader::authenticated)
      .def_readwrite("sequence", &PacketHeader::sequence)
      .def_readwrite("sender_time_ns", &PacketHeader::sender_time_ns)
      .def_readwrite("echo_time_ns", &PacketHeader::echo_time_ns)
      .def_readwrite("hold_ns", &PacketHeader::hold_ns);

  // Array fields convert to and from lists: assign a whole list (cmd.target_rad = [...]);
  // item assignment on the returned list does not reach the struct.
  py::class_<MasterCommand>(m, "MasterCommand", "Master -> slave: finger/spread command.")
      .def(py::init<>())
      .def_readwrite("selected", &MasterCommand::selected)
      .def_readwrite("master_flags", &MasterCommand::master_flags)
      .def_readwrite("target_rad", &MasterCommand::target_rad)
      .def_readwrite("raw_increment_m", &MasterCommand::raw_increment_m)
      .def_readwrite("k_p", &MasterCommand::k_p)
      .def_readwrite("spread_k_p", &MasterCommand::spread_k_p);

  py::class_<SlaveFeedback>(m, "SlaveFeedback", "Slave -> master: hand state and estimates.")
      .def(py::init<>())
      .def_readwrite("hand_flags", &SlaveFeedback::hand_flags)
      .def_readwrite("phase", &SlaveFeedback::phase)
      .def_readwrite("estimate_valid", &SlaveFeedback::estimate_valid)
      .def_readwrite("position_rad", &SlaveFeedback::position_rad)
      .def_readwrite("grasp_force_n", &SlaveFeedback::grasp_force_n)
      .def_readwrite("feedback_force_n", &SlaveFeedback::feedback_force_n)
      .def_readwrite("stiffness", &SlaveFeedback::stiffness)
      .def_readwrite("damping", &SlaveFeedback::damping)
      .def_readwrite("exponent", &SlaveFeedback::exponent)
      .def_readwrite("mean_stiffness", &SlaveFeedback::mean_stiffness)
      .def_readwrite("k_p", &SlaveFeedback::k_p);

  py::class_<Packet>(m, "LinkPacket", "One link packet: header plus the payload of its kind.")
      .def(py::init<>())
      .def_readwrite("header", &Packet::header)
      .def_readwrite("command", &Packet::command)
      .def_readwrite("feedback", &Packet::feedback);

  py::register_exception<LinkPacketError>(m, "LinkPacketError", PyExc_ValueError);

  m.def(
      "encode_link_packet",
      [](const Packet& packet, const std::optional<py::bytes>& key) {
        const std::optional<HmacSha256Key> prepared = make_key(key);
        std::array<std::uint8_t, kMaxPacketBytes> buffer{};
        const std::size_t size =
            encode(packet, prepared ? &*prepared : nullptr, buffer.data(), buffer.size());
        return py::bytes(reinterpret_cast<const char*>(buffer.data()), size);
      },
      py::arg("packet"), py::arg("key") = py::none(),
      "Encode a LinkPacket; with a key it is authenticated (flags bit 0, 16-byte tag).");
  m.def(
      "decode_link_packet",
      [](const py::bytes& data, const std::optional<py::bytes>& key) {
        const std::optional<HmacSha256Key> prepared = make_key(key);
        const std::vector<std::uint8_t> bytes = to_vector(data);
        Packet packet;
        const DecodeResult result =
            decode(bytes.data(), bytes.size(), prepared ? &*prepared : nullptr, packet);
        if (!result.ok()) throw LinkPacketError("link packet rejected: " + describe(result));
        return packet;
      },
      py::arg("data"), py::arg("key") = py::none(),
      "Decode bytes into a LinkPacket; raises LinkPacketError (a ValueError) whose message starts "
      "with the reject reason name.");
  m.def(
      "check_link_packet",
      [](const py::bytes& data, const std::optional<py::bytes>& key) {
        const std::optional<HmacSha256Key> prepared = make_key(key);
        const std::vector<std::uint8_t> bytes = to_vector(data);
        Packet packet;
        return std::string(reject_reason_name(
            decode(bytes.data(), bytes.size(), prepared ? &*prepared : nullptr, packet).reason));
      },
      py::arg("data"), py::arg("key") = py::none(),
      "The reject reason name for bytes, or 'none' if they decode.");
  m.def("link_clock_ns", &link_clock_ns, "CLOCK_MONOTONIC in ns, the clock of link timestamps.");
  m.def(
      "sha256",
      [](const py::bytes& data) {
        const std::vector<std::uint8_t> bytes = to_vector(data);
        const Sha256Digest digest = telehaptic::sha256(bytes.data(), bytes.size());
        return py::bytes(reinterpret_cast<const char*>(digest.data()), digest.size());
      },
      py::arg("data"));
  m.def(
      "hmac_sha256",
      [](const py::bytes& key, const py::bytes& data) {
        const std::vector<std::uint8_t> key_bytes = to_vector(key);
        const std::vector<std::uint8_t> bytes = to_vector(data);
        const HmacSha256Key prepared(key_bytes.data(), key_bytes.size());
        const Sha256Digest tag = prepared.mac(bytes.data(), bytes.size());
        return py::bytes(reinterpret_cast<const char*>(tag.data()), tag.size());
      },
      py::arg("key"), py::arg("data"));

  py::class_<PyLinkEndpoint>(m, "LinkEndpoint",
                             "Non-blocking UDP endpoint of the master/slave link (link.hpp).")
      .def(py::init([](const std::string& role, const std::string& local_host,
                       std::uint16_t local_port, const std::optional<std::string>& peer_host,
                       std::uint16_t peer_port, const std::optional<py::bytes>& key,
                       double timeout_s, int max_datagrams_per_poll,
                       const std::string& clock_sharing, int receive_buffer_bytes) {
             LinkEndpointConfig config;
             config.role = parse_role(role);
             config.local_host = local_host;
             config.local_port = local_port;
             if (peer_host) {
               config.peer_host = *peer_host;
               config.peer_port = peer_port;
             }
             if (key) {
               config.key = to_vector(*key);
               if (config.key.empty()) {
                 throw std::invalid_argument("key: an empty key is not a key; pass None");
               }
             }
             config.timeout_s = timeout_s;
             config.max_datagrams_per_poll = max_datagrams_per_poll;
             config.clock_sharing = parse_clock_sharing(clock_sharing);
             config.receive_buffer_bytes = receive_buffer_bytes;
             try {
               return std::make_unique<PyLinkEndpoint>(config);
             } catch (const std::system_error& error) {
               // A socket that cannot be created or bound is an OSError with its errno.
               PyErr_SetObject(PyExc_OSError,
                               py::make_tuple(error.code().value(), error.what()).ptr());
               throw py::error_already_set();
             }
           }),
           py::arg("role"), py::arg("local_host") = "0.0.0.0", py::arg("local_port") = 0,
           py::arg("peer_host") = py::none(), py::arg("peer_port") = 0,
           py::arg("key") = py::none(), py::arg("timeout_s") = 0.05,
           py::arg("max_datagrams_per_poll") = 256, py::arg("clock_sharing") = "auto",
           py::arg("receive_buffer_bytes") = 0)
      .def("set_peer", &PyLinkEndpoint::set_peer, py::arg("host"), py::arg("port"))
      .def("poll", &PyLinkEndpoint::poll, py::call_guard<py::gil_scoped_release>(),
           "Drain the socket; returns how many new packets were accepted.")
      .def(
          "send_command",
          [](PyLinkEndpoint& self, const MasterCommand& command) {
            const MasterCommand copy = command;
            py::gil_scoped_release release;
            return self.send_command(copy);
          },
          py::arg("command"), "Send; returns 'sent', 'would_block', 'error', 'no_peer' or 'wrong_role'.")
      .def(
          "send_feedback",
          [](PyLinkEndpoint& self, const SlaveFeedback& feedback) {
            const SlaveFeedback copy = feedback;
            py::gil_scoped_release release;
            return self.send_feedback(copy);
          },
          py::arg("feedback"))
      .def("wait_readable", &PyLinkEndpoint::wait_readable, py::arg("timeout_s"),
           py::call_guard<py::gil_scoped_release>(),
           "Block until a datagram is readable or timeout_s passes; True if readable.")
      .def("latest", &PyLinkEndpoint::latest, "The newest accepted LinkPacket, or None.")
      .def(
          "link_ok",
          [](PyLinkEndpoint& self, std::optional<std::int64_t> now_ns) {
            return self.endpoint().link_ok(now_ns ? *now_ns : link_clock_ns());
          },
          py::arg("now_ns") = py::none())
      .def(
          "stats",
          [](PyLinkEndpoint& self, std::optional<std::int64_t> now_ns) {
            LinkStats s;
            {
              py::gil_scoped_release release;
              s = self.endpoint().stats(now_ns ? *now_ns : link_clock_ns());
            }
            return stats_dict(s);
          },
          py::arg("now_ns") = py::none())
      .def("reset_stats", [](PyLinkEndpoint& self) { self.endpoint().reset_stats(); })
      .def("last_valid_ns", [](PyLinkEndpoint& self) { return self.endpoint().last_valid_ns(); })
      .def("fileno", [](PyLinkEndpoint& self) { return self.endpoint().native_handle(); })
      .def_property_readonly("local_port",
                             [](PyLinkEndpoint& self) { return self.endpoint().local_port(); })
      .def_property_readonly("role",
                             [](PyLinkEndpoint& self) {
                               return self.endpoint().role() == LinkRole::kMaster ? "master"
                                                                                  : "slave";
                             })
      .def_property_readonly("authenticated",
                             [](PyLinkEndpoint& self) { return self.endpoint().authenticated(); })
      .def_property_readonly("clocks_shared",
                             [](PyLinkEndpoint& self) { return self.endpoint().clocks_shared(); })
      .def_property_readonly("timeout_s",
                             [](PyLinkEndpoint& self) { return self.endpoint().timeout_s(); });

  m.def("_link_loopback_benchmark", &loopback_benchmark, py::arg("duration_s"),
        py::arg("rate_hz") = 1000.0, py::arg("mode") = "wire", py::arg("key") = py::none());
  m.def("_link_raw_socket_floor", &raw_socket_floor, py::arg("duration_s"),
        py::arg("rate_hz") = 1000.0, py::arg("payload_bytes") = 120);
  py::class_<BenchMaster>(m, "_LinkBenchMaster")
      .def(py::init<double, const std::optional<py::bytes>&>(), py::arg("rate_hz") = 1000.0,
           py::arg("key") = py::none())
      .def_property_readonly("local_port", &BenchMaster::local_port)
      .def("start", &BenchMaster::start, py::arg("slave_port"))
      .def("stop", &BenchMaster::stop, py::call_guard<py::gil_scoped_release>())
      .def("stats", [](const BenchMaster& self) { return stats_dict(self.stats()); });
  m.def("_link_codec_benchmark", &codec_benchmark, py::arg("iterations") = 200000);
}

}  // namespace telehaptic::bindings
