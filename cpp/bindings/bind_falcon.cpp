// Python face of the Falcon headers: falcon_kinematics, falcon_protocol, force_law,
// falcon_loop and sim_falcon.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "bind_rt_common.hpp"
#include "telehaptic/falcon_kinematics.hpp"
#include "telehaptic/falcon_loop.hpp"
#include "telehaptic/falcon_protocol.hpp"
#include "telehaptic/force_law.hpp"
#include "telehaptic/sim_falcon.hpp"

namespace py = pybind11;

namespace telehaptic::bindings {
namespace {

using Vec3 = Eigen::Vector3d;

Vec3 checked_vec3(const Vec3& v, const char* what) {
  if (!v.allFinite()) throw std::invalid_argument(std::string(what) + " must be finite");
  return v;
}

std::array<std::int16_t, 3> checked_counts(const std::vector<long long>& values, const char* what) {
  if (values.size() != 3) {
    throw std::invalid_argument(std::string(what) + ": expected 3 values, got " +
                                std::to_string(values.size()));
  }
  std::array<std::int16_t, 3> out{};
  for (std::size_t i = 0; i < 3; ++i) {
    if (values[i] < -32768 || values[i] > 32767) {
      throw std::invalid_argument(std::string(what) + "[" + std::to_string(i) + "] = " +
                                  std::to_string(values[i]) + " is outside the int16 range");
    }
    out[i] = static_cast<std::int16_t>(values[i]);
  }
  return out;
}

py::tuple t3(const std::array<double, 3>& a) { return py::make_tuple(a[0], a[1], a[2]); }
py::tuple t3i(const std::array<std::int16_t, 3>& a) { return py::make_tuple(a[0], a[1], a[2]); }

py::bytes frame_bytes(const falcon::Frame& f) {
  return py::bytes(reinterpret_cast<const char*>(f.data()), f.size());
}

falcon::Frame frame_from(const py::bytes& data) {
  const std::string raw = data;
  if (raw.size() != falcon::kFrameBytes) {
    throw std::invalid_argument("a Falcon frame is 16 bytes, got " + std::to_string(raw.size()));
  }
  falcon::Frame f{};
  for (std::size_t i = 0; i < f.size(); ++i) f[i] = static_cast<std::uint8_t>(raw[i]);
  return f;
}

py::dict report_dict(const falcon::DeviceReport& r) {
  py::dict d;
  d["encoder_ticks"] = t3i(r.encoder_ticks);
  d["buttons"] = r.buttons;
  d["homed_axes"] = r.homed_axes;
  d["all_homed"] = r.all_homed();
  return d;
}

py::dict tick_state_dict(const FalconTickState& s) {
  py::dict d;
  d["tick"] = s.tick;
  d["time_s"] = static_cast<double>(s.time_ns) * 1e-9;
  d["period_s"] = s.period_s;
  d["fresh_reply"] = s.fresh_reply;
  d["encoder_ticks"] = t3i(s.encoder_ticks);
  d["theta_rad"] = t3(s.theta_rad);
  d["position_m"] = t3(s.position_m);
  d["velocity_m_s"] = t3(s.velocity_m_s);
  d["delta_position_m"] = t3(s.delta_position_m);
  d["fk_converged"] = s.fk_converged;
  d["fk_iterations"] = s.fk_iterations;
  d["buttons"] = s.buttons;
  d["homed_axes"] = s.homed_axes;
  d["homed"] = s.homed;
  d["selection"] = s.selection;
  d["selected"] = py::make_tuple((s.selection & 1) != 0, (s.selection & 2) != 0,
                                 (s.selection & 4) != 0, (s.selection & 8) != 0);
  d["increments"] = py::make_tuple(s.increments[0], s.increments[1], s.increments[2], s.increments[3]);
  d["raw_increments_m"] = py::make_tuple(s.raw_increments_m[0], s.raw_increments_m[1],
                                         s.raw_increments_m[2], s.raw_increments_m[3]);
  d["k_p"] = s.k_p;
  d["spread_k_p"] = s.spread_k_p;
  d["force_law"] = force_law_name(static_cast<ForceLawKind>(s.force_law));
  d["law_force_n"] = t3(s.law_force_n);
  d["force_n"] = t3(s.force_n);
  d["torque_nm"] = t3(s.torque_nm);
  d["motor_counts"] = t3i(s.motor_counts);
  d["leds"] = s.leds;
  d["homing_bit"] = s.homing_bit;
  d["force_limited"] = s.force_limited;
  d["grasp_stale"] = s.grasp_stale;
  d["comm_fault"] = s.comm_fault;
  d["replies"] = s.replies;
  d["missed_replies"] = s.missed_replies;
  d["bad_frames"] = s.bad_frames;
  d["bytes_discarded"] = s.bytes_discarded;
  d["send_failures"] = s.send_failures;
  d["comm_faults"] = s.comm_faults;
  d["work_s"] = static_cast<double>(s.work_ns) * 1e-9;
  return d;
}

const char* mode_name(SimFalconMode mode) {
  switch (mode) {
    case SimFalconMode::kLoaderIdle: return "loader_idle";
    case SimFalconMode::kLoaderReady: return "loader_ready";
    case SimFalconMode::kLoading: return "loading";
    case SimFalconMode::kRunning: return "running";
  }
  return "unknown";
}

py::dict sim_state_dict(const SimFalconState& s) {
  py::dict d;
  d["mode"] = mode_name(s.mode);
  d["time_s"] = s.time_s;
  d["position_m"] = t3(s.position_m);
  d["velocity_m_s"] = t3(s.velocity_m_s);
  d["theta_rad"] = t3(s.theta_rad);
  d["encoder_ticks"] = t3i(s.encoder_ticks);
  d["motor_counts"] = t3i(s.motor_counts);
  d["motor_torque_nm"] = t3(s.motor_torque_nm);
  d["motor_force_n"] = t3(s.motor_force_n);
  d["leds"] = s.leds;
  d["homing_requested"] = s.homing_requested;
  d["homed_axes"] = s.homed_axes;
  d["buttons"] = s.buttons;
  d["frames_received"] = s.frames_received;
  d["frames_sent"] = s.frames_sent;
  d["bad_frames"] = s.bad_frames;
  d["garbage_bytes"] = s.garbage_bytes;
  d["hellos_answered"] = s.hellos_answered;
  d["firmware_bytes"] = s.firmware_bytes;
  d["firmware_checksum"] = s.firmware_checksum;
  d["firmware_loads"] = s.firmware_loads;
  return d;
}

// A hook for tests: records what the hook interface sees each tick, in preallocated storage.
struct RecordedTick {
  std::uint64_t tick = 0;
  std::uint8_t selection = 0;
  std::array<double, 4> increments{};
  double delta_z_m = 0.0;
  double grasp_posted_n = 0.0;
};

class RecordingHook final : public FalconTickHook {
 public:
  explicit RecordingHook(std::size_t capacity, double grasp_force_n)
      : records_(capacity), grasp_force_n_(grasp_force_n) {}
  void on_sensed(const FalconTickState& state, FalconLoop& loop) noexcept override {
    // Like a link would: post the remote grasp force before the force law runs.
    if (std::isfinite(grasp_force_n_)) loop.grasp_mailbox().post(grasp_force_n_, state.time_ns);
    const std::size_t index = count_.load(std::memory_order_relaxed);
    if (index < records_.size()) {
      RecordedTick& r = records_[index];
      r.tick = state.tick;
      r.selection = state.selection;
      r.increments = state.increments;
      r.delta_z_m = state.delta_position_m[2];
      r.grasp_posted_n = grasp_force_n_;
      count_.store(index + 1, std::memory_order_release);
    }
  }
  std::size_t count() const noexcept { return count_.load(std::memory_order_acquire); }
  const RecordedTick& at(std::size_t i) const { return records_.at(i); }

 private:
  std::vector<RecordedTick> records_;
  double grasp_force_n_;
  std::atomic<std::size_t> count_{0};
};

// A device double for the work-per-tick benchmark: answers every frame at once with a homed
// report whose encoders sweep slowly (so forward kinematics does real warm-started work).
class ReplayChannel final : public FalconChannel {
 public:
  bool send(const falcon::Frame&) noexcept override {
    falcon::DeviceReport r;
    const double phase = 0.002 * static_cast<double>(count_++);
    for (std::size_t i = 0; i < 3; ++i) {
      r.encoder_ticks[i] = static_cast<std::int16_t>(
          std::lround(-516.0 + 150.0 * std::sin(phase + 2.0 * static_cast<double>(i))));
    }
    r.homed_axes = 0x7;
    reply_ = falcon::encode_device(r);
    pending_ = true;
    return true;
  }
  long receive(std::uint8_t* buffer, std::size_t capacity, std::int64_t) noexcept override {
    if (!pending_ || capacity < reply_.size()) return 0;
    std::copy(reply_.begin(), reply_.end(), buffer);
    pending_ = false;
    return static_cast<long>(reply_.size());
  }

 private:
  falcon::Frame reply_{};
  bool pending_ = false;
  std::uint64_t count_ = 0;
};

// Owns what the loop's channel points at, so Python lifetimes cannot dangle.
// Members are destroyed in reverse order: the loop (whose destructor stops the thread) goes
// first, while the emulator and the hooks it calls are still alive.
struct PyFalconLoop {
  std::shared_ptr<SimFalcon> sim;  // null for a real fd
  std::vector<std::shared_ptr<FalconTickHook>> hooks;  // kept alive while the loop runs
  std::unique_ptr<FalconLoop> loop;
};

FalconLoopConfig make_loop_config(py::kwargs kwargs) {
  FalconLoopConfig c;
  double period_s = 0.001;
  int priority = 80, cpu = -1;
  bool lock_memory = true;
  std::string overrun = "skip";
  for (const auto& item : kwargs) {
    const std::string key = py::str(item.first);
    const py::handle value = item.second;
    if (key == "period_s") period_s = value.cast<double>();
    else if (key == "priority") priority = value.cast<int>();
    else if (key == "cpu") cpu = value.cast<int>();
    else if (key == "lock_memory") lock_memory = value.cast<bool>();
    else if (key == "overrun_policy") overrun = value.cast<std::string>();
    else if (key == "max_force_n") c.envelope.max_force_n = value.cast<double>();
    else if (key == "max_force_rate_n_per_s") c.envelope.max_force_rate_n_per_s = value.cast<double>();
    else if (key == "counts_per_newton_metre") c.limits.counts_per_newton_metre = value.cast<double>();
    else if (key == "velocity_cutoff_hz") c.velocity_cutoff_hz = value.cast<double>();
    else if (key == "reply_wait_s") c.reply_wait_s = value.cast<double>();
    else if (key == "lost_reply_fault_ticks") c.lost_reply_fault_ticks = value.cast<int>();
    else if (key == "button_debounce_ticks") c.button_debounce_ticks = value.cast<int>();
    else if (key == "k_p") c.k_p = value.cast<double>();
    else if (key == "spread_k_p") c.spread_k_p = value.cast<double>();
    else throw std::invalid_argument("FalconLoop: unknown option '" + key + "'");
  }
  c.rt = make_rt_config(period_s, priority, cpu, lock_memory, overrun);
  if (!(c.envelope.max_force_rate_n_per_s > 0.0)) {
    throw std::invalid_argument("FalconLoop: max_force_rate_n_per_s must be positive");
  }
  if (c.limits.counts_per_newton_metre == 0.0 || !std::isfinite(c.limits.counts_per_newton_metre)) {
    throw std::invalid_argument("FalconLoop: counts_per_newton_metre must be finite and non-zero");
  }
  return c;
}

}  // namespace

void bind_falcon(py::module_& m) {
  // ---- kinematics -------------------------------------------------------------------------
  py::class_<MotorCommand>(m, "FalconMotorCommand")
      .def_property_readonly("counts", [](const MotorCommand& c) { return t3i(c.counts); })
      .def_readonly("torque_nm", &MotorCommand::torque_nm)
      .def_readonly("force_applied_n", &MotorCommand::force_applied_n)
      .def_readonly("force_limited", &MotorCommand::force_limited)
      .def_readonly("counts_clamped", &MotorCommand::counts_clamped)
      .def("__repr__", [](const MotorCommand& c) {
        return "FalconMotorCommand(counts=(" + std::to_string(c.counts[0]) + ", " +
               std::to_string(c.counts[1]) + ", " + std::to_string(c.counts[2]) + "))";
      });

  struct PyKinematics {
    FalconKinematics kinematics;
    Vec3 last_position_m = FalconKinematics::workspace_centre_m();
  };
  py::class_<PyKinematics>(m, "FalconKinematics",
                           "Falcon delta kinematics (metres, radians, encoder ticks).")
      .def(py::init([](double max_force_n, double counts_per_newton_metre) {
             if (!(max_force_n > 0.0 && max_force_n <= 8.0)) {
               throw std::invalid_argument("max_force_n must be within (0, 8] N");
             }
             if (counts_per_newton_metre == 0.0 || !std::isfinite(counts_per_newton_metre)) {
               throw std::invalid_argument("counts_per_newton_metre must be finite and non-zero");
             }
             FalconMotorLimits limits;
             limits.max_force_n = max_force_n;
             limits.counts_per_newton_metre = counts_per_newton_metre;
             return PyKinematics{FalconKinematics(FalconGeometry{}, limits)};
           }),
           py::arg("max_force_n") = 8.0, py::arg("counts_per_newton_metre") = -10000.0)
      .def(
          "forward",
          [](PyKinematics& self, const std::vector<long long>& encoders) {
            const auto ticks = checked_counts(encoders, "encoders");
            const ForwardResult r = self.kinematics.forward(
                self.kinematics.encoders_to_theta_rad(ticks), self.last_position_m);
            if (!r.converged) {
              throw std::invalid_argument(
                  "forward kinematics did not converge for encoders (" + std::to_string(ticks[0]) +
                  ", " + std::to_string(ticks[1]) + ", " + std::to_string(ticks[2]) + ") after " +
                  std::to_string(r.iterations) + " iterations (residual " +
                  std::to_string(r.residual_rad) + " rad): not a pose the Falcon can reach");
            }
            self.last_position_m = r.position_m;
            return r.position_m;
          },
          py::arg("encoders"),
          "Encoder ticks (3) -> grip position (m); Newton warm-started from the last solution.")
      .def(
          "forward_detail",
          [](PyKinematics& self, const Vec3& theta_rad, const Vec3& guess_m, int max_iterations) {
            const ForwardResult r = self.kinematics.forward(checked_vec3(theta_rad, "theta_rad"),
                                                            guess_m, max_iterations);
            py::dict d;
            d["position_m"] = r.position_m;
            d["iterations"] = r.iterations;
            d["converged"] = r.converged;
            d["residual_rad"] = r.residual_rad;
            return d;
          },
          py::arg("theta_rad"), py::arg("guess_m") = FalconKinematics::workspace_centre_m(),
          py::arg("max_iterations") = 20)
      .def(
          "inverse",
          [](const PyKinematics& self, const Vec3& position_m) {
            const InverseResult r = self.kinematics.inverse(checked_vec3(position_m, "position_m"));
            if (!r.reachable) {
              throw std::invalid_argument("position (" + std::to_string(position_m.x()) + ", " +
                                          std::to_string(position_m.y()) + ", " +
                                          std::to_string(position_m.z()) +
                                          ") m is outside the Falcon's workspace");
            }
            return r.theta_rad;
          },
          py::arg("position_m"), "Grip position (m) -> the three upper-arm angles (rad).")
      .def("jacobian",
           [](const PyKinematics& self, const Vec3& position_m) {
             if (!self.kinematics.inverse(checked_vec3(position_m, "position_m")).reachable) {
               throw std::invalid_argument("jacobian: position is outside the workspace");
             }
             return Eigen::Matrix3d(self.kinematics.jacobian(position_m));
           },
           py::arg("position_m"), "J = dX/dtheta (m/rad) at a grip position.")
      .def("motor_commands",
           [](const PyKinematics& self, const Vec3& position_m, const Vec3& force_n) {
             if (!self.kinematics.inverse(checked_vec3(position_m, "position_m")).reachable) {
               throw std::invalid_argument("motor_commands: position is outside the workspace");
             }
             return self.kinematics.motor_commands(position_m, checked_vec3(force_n, "force_n"));
           },
           py::arg("position_m"), py::arg("force_n"),
           "Force (N) at a grip position -> limited force, J^T F torques and int16 counts.")
      .def("encoders_to_theta",
           [](const PyKinematics& self, const std::vector<long long>& encoders) {
             return self.kinematics.encoders_to_theta_rad(checked_counts(encoders, "encoders"));
           })
      .def("theta_to_ticks",
           [](const PyKinematics& self, const Vec3& theta_rad) {
             return Vec3(self.kinematics.theta_rad_to_ticks(theta_rad[0]),
                         self.kinematics.theta_rad_to_ticks(theta_rad[1]),
                         self.kinematics.theta_rad_to_ticks(theta_rad[2]));
           })
      .def_property_readonly_static("workspace_centre_m",
                                    [](py::object) { return FalconKinematics::workspace_centre_m(); });

  // ---- protocol -----------------------------------------------------------------------------
  m.attr("FALCON_FRAME_BYTES") = falcon::kFrameBytes;
  m.attr("FALCON_FIRMWARE_BYTES") = falcon::kFirmwareBytes;
  m.attr("FALCON_FIRMWARE_BLOCK_BYTES") = falcon::kFirmwareBlockBytes;
  m.def(
      "encode_falcon_host_frame",
      [](const std::vector<long long>& motor_counts, int leds, bool homing) {
        if (leds < 0 || (leds & ~0x0E) != 0) {
          throw std::invalid_argument("leds must combine green 0x02, blue 0x04, red 0x08, got " +
                                      std::to_string(leds));
        }
        falcon::HostCommand c;
        c.motor_counts = checked_counts(motor_counts, "motor_counts");
        c.leds = static_cast<std::uint8_t>(leds);
        c.homing = homing;
        return frame_bytes(falcon::encode_host(c));
      },
      py::arg("motor_counts"), py::arg("leds") = 0, py::arg("homing") = false);
  m.def(
      "encode_falcon_device_frame",
      [](const std::vector<long long>& encoder_ticks, int buttons, int homed_axes) {
        if (buttons < 0 || buttons > 0xF) throw std::invalid_argument("buttons must be 0..15");
        if (homed_axes < 0 || homed_axes > 0x7) throw std::invalid_argument("homed_axes must be 0..7");
        falcon::DeviceReport r;
        r.encoder_ticks = checked_counts(encoder_ticks, "encoder_ticks");
        r.buttons = static_cast<std::uint8_t>(buttons);
        r.homed_axes = static_cast<std::uint8_t>(homed_axes);
        return frame_bytes(falcon::encode_device(r));
      },
      py::arg("encoder_ticks"), py::arg("buttons") = 0, py::arg("homed_axes") = 0);
  m.def("decode_falcon_device_frame", [](const py::bytes& data) {
    falcon::DeviceReport r;
    const falcon::FrameError e = falcon::decode_device(frame_from(data), r);
    if (e != falcon::FrameError::kNone) {
      throw std::invalid_argument(std::string("bad Falcon frame: ") + falcon::frame_error_name(e));
    }
    return report_dict(r);
  });
  m.def("decode_falcon_host_frame", [](const py::bytes& data) {
    falcon::HostCommand c;
    const falcon::FrameError e = falcon::decode_host(frame_from(data), c);
    if (e != falcon::FrameError::kNone) {
      throw std::invalid_argument(std::string("bad Falcon host frame: ") + falcon::frame_error_name(e));
    }
    py::dict d;
    d["motor_counts"] = t3i(c.motor_counts);
    d["leds"] = c.leds;
    d["homing"] = c.homing;
    return d;
  });
  py::class_<falcon::FrameParser>(m, "FalconFrameParser",
                                  "Reassembles Falcon->host frames from a byte stream, "
                                  "skipping garbage up to the next valid frame.")
      .def(py::init<>())
      .def("feed",
           [](falcon::FrameParser& self, const py::bytes& data) {
             const std::string raw = data;
             py::list out;
             self.feed(reinterpret_cast<const std::uint8_t*>(raw.data()), raw.size(),
                       [&](const falcon::DeviceReport& r) { out.append(report_dict(r)); });
             return out;
           })
      .def_property_readonly("frames", &falcon::FrameParser::frames)
      .def_property_readonly("bytes_discarded", &falcon::FrameParser::bytes_discarded)
      .def_property_readonly("bad_frames", &falcon::FrameParser::bad_frames)
      .def_property_readonly("pending", &falcon::FrameParser::pending)
      .def_property_readonly("last_error", [](const falcon::FrameParser& p) {
        return std::string(falcon::frame_error_name(p.last_error()));
      });

  // ---- force laws ---------------------------------------------------------------------------
  py::enum_<ForceLawKind>(m, "ForceLawKind")
      .value("ZERO", ForceLawKind::kZero)
      .value("SPRING_DAMPER", ForceLawKind::kSpringDamper)
      .value("PLANAR_WALL", ForceLawKind::kPlanarWall)
      .value("GRASP_FEEDBACK", ForceLawKind::kGraspFeedback);
  py::class_<ForceLawConfig>(m, "ForceLawConfig", "Plain parameters of one force law.")
      .def(py::init<>())
      .def_readwrite("kind", &ForceLawConfig::kind)
      .def_readwrite("anchor_m", &ForceLawConfig::anchor_m)
      .def_readwrite("stiffness_n_per_m", &ForceLawConfig::stiffness_n_per_m)
      .def_readwrite("damping_n_s_per_m", &ForceLawConfig::damping_n_s_per_m)
      .def_readwrite("wall_point_m", &ForceLawConfig::wall_point_m)
      .def_readwrite("wall_normal", &ForceLawConfig::wall_normal)
      .def_readwrite("grasp_gain", &ForceLawConfig::grasp_gain)
      .def_readwrite("grasp_direction", &ForceLawConfig::grasp_direction)
      .def_readwrite("grasp_timeout_s", &ForceLawConfig::grasp_timeout_s)
      .def_readwrite("grasp_hold_stiffness_n_per_m", &ForceLawConfig::grasp_hold_stiffness_n_per_m)
      .def("validate", [](const ForceLawConfig& c) {
        if (const char* problem = validate(c)) throw std::invalid_argument(std::string("force law: ") + problem);
      });
  m.def(
      "evaluate_force_law",
      [](const ForceLawConfig& c, const Vec3& position_m, const Vec3& velocity_m_s,
         double grasp_force_n, double grasp_age_s) {
        if (const char* problem = validate(c)) throw std::invalid_argument(std::string("force law: ") + problem);
        ForceLawInput in;
        in.position_m = checked_vec3(position_m, "position_m");
        in.velocity_m_s = checked_vec3(velocity_m_s, "velocity_m_s");
        in.now_ns = 1'000'000'000'000;
        in.grasp.force_n = grasp_force_n;
        in.grasp.stamp_ns = std::isfinite(grasp_age_s)
                                ? in.now_ns - static_cast<std::int64_t>(grasp_age_s * 1e9)
                                : -1;
        return evaluate(c, in).force_n;
      },
      py::arg("config"), py::arg("position_m"), py::arg("velocity_m_s") = Vec3::Zero(),
      py::arg("grasp_force_n") = 0.0, py::arg("grasp_age_s") = 0.0,
      "One evaluation of a force law (grasp_age_s = inf: no remote sample ever).");
  py::class_<SafetyEnvelope>(m, "SafetyEnvelope")
      .def(py::init([](double max_force_n, double max_force_rate_n_per_s) {
             SafetyEnvelopeConfig c;
             c.max_force_n = max_force_n;
             c.max_force_rate_n_per_s = max_force_rate_n_per_s;
             return SafetyEnvelope(c);
           }),
           py::arg("max_force_n") = 8.0, py::arg("max_force_rate_n_per_s") = 2000.0)
      .def("apply", &SafetyEnvelope::apply, py::arg("force_n"), py::arg("dt_s"))
      .def("reset", &SafetyEnvelope::reset)
      .def_property_readonly("limited", &SafetyEnvelope::limited);

  // ---- emulator -----------------------------------------------------------------------------
  py::class_<SimFalcon, std::shared_ptr<SimFalcon>>(m, "SimFalcon",
                                                   "Emulated Novint Falcon (loader, nVent "
                                                   "frames, delta dynamics, homing, a hand).")
      .def(py::init([](py::kwargs kwargs) {
        SimFalconConfig c;
        for (const auto& item : kwargs) {
          const std::string key = py::str(item.first);
          const py::handle v = item.second;
          if (key == "cold_start") c.cold_start = v.cast<bool>();
          else if (key == "frame_dt_s") c.frame_dt_s = v.cast<double>();
          else if (key == "moving_mass_kg") c.moving_mass_kg = v.cast<double>();
          else if (key == "mechanism_damping_n_s_per_m") c.mechanism_damping_n_s_per_m = v.cast<double>();
          else if (key == "motor_time_constant_s") c.motor_time_constant_s = v.cast<double>();
          else if (key == "hand_stiffness_n_per_m") c.hand_stiffness_n_per_m = v.cast<double>();
          else if (key == "hand_damping_n_s_per_m") c.hand_damping_n_s_per_m = v.cast<double>();
          else if (key == "hand_attached") c.hand_attached = v.cast<bool>();
          else if (key == "start_position_m") c.start_position_m = v.cast<std::array<double, 3>>();
          else if (key == "home_index_deg") c.home_index_deg = v.cast<double>();
          else if (key == "loader_idle_reset_s") c.loader_idle_reset_s = v.cast<double>();
          else if (key == "ignore_hellos") c.ignore_hellos = v.cast<int>();
          else if (key == "corrupt_echo_at") c.corrupt_echo_at = v.cast<long>();
          else throw std::invalid_argument("SimFalcon: unknown option '" + key + "'");
        }
        return std::make_shared<SimFalcon>(c);
      }))
      .def("receive",
           [](SimFalcon& self, const py::bytes& data) {
             const std::string raw = data;
             py::gil_scoped_release release;
             self.receive(reinterpret_cast<const std::uint8_t*>(raw.data()), raw.size(),
                          monotonic_now_ns());
           })
      .def("take_output",
           [](SimFalcon& self) {
             std::vector<std::uint8_t> buffer(65536);
             std::size_t n = 0;
             {
               py::gil_scoped_release release;
               n = self.take_output(buffer.data(), buffer.size());
             }
             return py::bytes(reinterpret_cast<const char*>(buffer.data()), n);
           })
      .def("state", [](const SimFalcon& self) { return sim_state_dict(self.state()); })
      .def("set_hand",
           [](SimFalcon& self, const std::array<double, 3>& target_m, int buttons) {
             if (buttons < 0 || buttons > 0xF) throw std::invalid_argument("buttons must be 0..15");
             self.set_hand(target_m, static_cast<std::uint8_t>(buttons));
           },
           py::arg("target_m"), py::arg("buttons") = 0,
           py::call_guard<py::gil_scoped_release>())
      .def("set_hand_script",
           [](SimFalcon& self, const std::vector<std::tuple<double, std::array<double, 3>, int>>& keys) {
             std::vector<SimHandKeyframe> frames;
             for (const auto& [t, target, buttons] : keys) {
               if (buttons < 0 || buttons > 0xF) throw std::invalid_argument("buttons must be 0..15");
               frames.push_back(SimHandKeyframe{t, target, static_cast<std::uint8_t>(buttons)});
             }
             py::gil_scoped_release release;
             self.set_hand_script(frames);
           },
           py::arg("keyframes"), "[(time_s from now, (x, y, z) m, buttons), ...]")
      .def("set_hand_attached", &SimFalcon::set_hand_attached,
           py::call_guard<py::gil_scoped_release>())
      .def("script_homing_motion", &SimFalcon::script_homing_motion, py::arg("duration_s") = 1.0,
           py::call_guard<py::gil_scoped_release>())
      .def("advance", &SimFalcon::advance, py::arg("dt_s"), py::call_guard<py::gil_scoped_release>())
      .def("power_cycle", &SimFalcon::power_cycle, py::call_guard<py::gil_scoped_release>());

  py::class_<SimFalconPtyServer>(m, "SimFalconPtyServer",
                                 "Serves a SimFalcon on a pty from a C++ thread.")
      .def(py::init([](std::shared_ptr<SimFalcon> sim) {
             return std::make_unique<SimFalconPtyServer>(*sim);
           }),
           py::keep_alive<1, 2>(), py::arg("sim"))
      .def_property_readonly("path", &SimFalconPtyServer::path)
      .def_property_readonly("bytes_in", &SimFalconPtyServer::bytes_in)
      .def_property_readonly("bytes_out", &SimFalconPtyServer::bytes_out)
      .def("stop", &SimFalconPtyServer::stop, py::call_guard<py::gil_scoped_release>());

  // ---- the loop -----------------------------------------------------------------------------
  py::class_<RecordingHook, std::shared_ptr<RecordingHook>>(m, "FalconRecordingHook",
                                                           "Test hook: records per-tick "
                                                           "selection and eq. 5 increments.")
      .def_property_readonly("count", &RecordingHook::count)
      .def("records", [](const RecordingHook& self) {
        py::list out;
        for (std::size_t i = 0; i < self.count(); ++i) {
          const RecordedTick& r = self.at(i);
          py::dict d;
          d["tick"] = r.tick;
          d["selection"] = r.selection;
          d["increments"] = py::make_tuple(r.increments[0], r.increments[1], r.increments[2], r.increments[3]);
          d["delta_z_m"] = r.delta_z_m;
          out.append(d);
        }
        return out;
      });

  m.def(
      "falcon_tick_benchmark",
      [](std::size_t ticks, const ForceLawConfig& law) {
        // The loop's whole tick (receive + parse, FK, velocity, buttons, eq. 5, force law,
        // envelope, J^T F, int16 counts, frame encode, send) against a replay device.
        if (const char* problem = validate(law)) throw std::invalid_argument(problem);
        py::gil_scoped_release release;
        FalconLoopConfig config;
        config.rt.priority = 0;
        config.rt.lock_memory = false;
        FalconLoop loop(config, std::make_unique<ReplayChannel>());
        loop.set_force_law(law);
        loop.on_start();
        LogHistogram histogram;
        const std::int64_t base = monotonic_now_ns();
        for (std::size_t i = 0; i < ticks; ++i) {
          TickInfo info;
          info.tick = i;
          info.period_s = 0.001;
          info.nominal_period_s = 0.001;
          info.wake_ns = base + static_cast<std::int64_t>(i) * 1'000'000;
          const std::int64_t t0 = monotonic_now_ns();
          loop.run_one_tick(info);
          histogram.record(monotonic_now_ns() - t0);
        }
        return std::make_tuple(histogram.mean_ns() * 1e-9, static_cast<double>(histogram.percentile_ns(0.5)) * 1e-9,
                               static_cast<double>(histogram.percentile_ns(0.99)) * 1e-9);
      },
      py::arg("ticks"), py::arg("law"),
      "Mean, p50, p99 seconds per Falcon tick against a replay device (no thread, no sleep).");
  m.def(
      "falcon_fk_benchmark",
      [](std::size_t solves) {
        // Warm-started forward kinematics along a slow circle, as the loop sees it at 1 kHz.
        py::gil_scoped_release release;
        const FalconKinematics k;
        std::vector<Vec3> thetas;
        thetas.reserve(1000);
        for (int i = 0; i < 1000; ++i) {
          const double a = 0.00628 * i;
          thetas.push_back(k.inverse(Vec3(0.02 * std::cos(a), 0.02 * std::sin(a), 0.12)).theta_rad);
        }
        Vec3 guess = FalconKinematics::workspace_centre_m();
        std::size_t converged = 0;
        long iterations = 0;
        // Batches of 100 solves; the median batch, so that preemption on a loaded machine
        // does not masquerade as solver time.
        LogHistogram batches;
        constexpr std::size_t kBatch = 100;
        const std::size_t count = std::max<std::size_t>(solves / kBatch, 1);
        for (std::size_t b = 0; b < count; ++b) {
          const std::int64_t t0 = monotonic_now_ns();
          for (std::size_t j = 0; j < kBatch; ++j) {
            const ForwardResult r = k.forward(thetas[(b * kBatch + j) % thetas.size()], guess, 20, 1e-9);
            guess = r.position_m;
            converged += r.converged ? 1U : 0U;
            iterations += r.iterations;
          }
          batches.record(monotonic_now_ns() - t0);
        }
        const double total = static_cast<double>(count * kBatch);
        const double per_solve = static_cast<double>(batches.percentile_ns(0.5)) * 1e-9 / kBatch;
        return std::make_tuple(per_solve, static_cast<double>(iterations) / total,
                               static_cast<double>(converged) == total);
      },
      py::arg("solves"), "(median seconds per solve, mean iterations, all converged).");

  py::class_<PyFalconLoop>(m, "FalconLoop", "The 1 kHz Falcon render loop (C++ thread).")
      .def_static(
          "with_sim",
          [](std::shared_ptr<SimFalcon> sim, py::kwargs kwargs) {
            auto self = std::make_unique<PyFalconLoop>();
            self->sim = sim;
            self->loop = std::make_unique<FalconLoop>(make_loop_config(kwargs),
                                                      std::make_unique<SimFalconChannel>(*sim));
            return self;
          },
          py::arg("sim"), "A loop talking to an in-process emulator (no file descriptor).")
      .def_static(
          "with_fd",
          [](int fd, py::kwargs kwargs) {
            auto self = std::make_unique<PyFalconLoop>();
            self->loop = std::make_unique<FalconLoop>(make_loop_config(kwargs),
                                                      std::make_unique<FdFalconChannel>(fd));
            return self;
          },
          py::arg("fd"), "A loop on a tty descriptor (duplicated; the caller keeps its own).")
      .def("start",
           [](PyFalconLoop& self) {
             RtStatus status;
             {
               py::gil_scoped_release release;
               status = self.loop->start();
             }
             return status_dict(status);
           })
      .def("stop", [](PyFalconLoop& self) { self.loop->stop(); },
           py::call_guard<py::gil_scoped_release>())
      .def_property_readonly("running", [](const PyFalconLoop& self) { return self.loop->running(); })
      .def("snapshot", [](const PyFalconLoop& self) { return tick_state_dict(self.loop->snapshot()); })
      .def_property_readonly("snapshot_version",
                             [](const PyFalconLoop& self) { return self.loop->snapshot_version(); })
      .def("stats", [](const PyFalconLoop& self) { return stats_dict(self.loop->stats()); })
      .def("histogram",
           [](const PyFalconLoop& self, const std::string& name) {
             return histogram_bins(pick_histogram(self.loop->raw_stats(), name));
           })
      .def("reset_stats", [](PyFalconLoop& self) { self.loop->reset_stats(); })
      .def("status", [](const PyFalconLoop& self) { return status_dict(self.loop->rt_status()); })
      .def("set_force_law", [](PyFalconLoop& self, const ForceLawConfig& c) { self.loop->set_force_law(c); })
      .def("force_law", [](const PyFalconLoop& self) { return self.loop->force_law(); })
      .def("set_envelope",
           [](PyFalconLoop& self, double max_force_n, double max_force_rate_n_per_s) {
             SafetyEnvelopeConfig c;
             c.max_force_n = max_force_n;
             c.max_force_rate_n_per_s = max_force_rate_n_per_s;
             self.loop->set_envelope(c);
           },
           py::arg("max_force_n"), py::arg("max_force_rate_n_per_s"))
      .def("set_k_p", [](PyFalconLoop& self, double k_p, double spread_k_p) { self.loop->set_k_p(k_p, spread_k_p); },
           py::arg("k_p"), py::arg("spread_k_p") = 1.0)
      .def("reset_increments", [](PyFalconLoop& self) { self.loop->reset_increments(); })
      .def("post_grasp_force",
           [](PyFalconLoop& self, double force_n) {
             self.loop->grasp_mailbox().post(force_n, monotonic_now_ns());
           },
           py::arg("force_n"), "The remote averaged grasp force (eq. 7), stamped now.")
      .def("post_finger_forces",
           [](PyFalconLoop& self, const std::array<double, 3>& forces_n) {
             self.loop->grasp_mailbox().post_fingers(forces_n, monotonic_now_ns());
           },
           py::arg("finger_forces_n"), "Three fingertip forces; the mailbox keeps their mean (eq. 7).")
      .def("add_hook",
           [](PyFalconLoop& self, std::shared_ptr<FalconTickHook> hook) {
             // A C++ hook built by another binding (e.g. GraspMasterLink); the loop keeps it.
             if (!hook) throw std::invalid_argument("add_hook: hook is None");
             self.loop->add_hook(*hook);
             self.hooks.push_back(std::move(hook));
           },
           py::arg("hook"), "Attach a C++ FalconTickHook (only while the loop is stopped).")
      .def("clear_hooks",
           [](PyFalconLoop& self) {
             self.loop->clear_hooks();
             self.hooks.clear();
           },
           "Detach every hook (only while the loop is stopped).")
      .def("add_recording_hook",
           [](PyFalconLoop& self, std::size_t capacity, double grasp_force_n) {
             auto hook = std::make_shared<RecordingHook>(capacity, grasp_force_n);
             self.loop->add_hook(*hook);
             self.hooks.push_back(hook);
             return hook;
           },
           py::arg("capacity") = 10000, py::arg("grasp_force_n") = std::nan(""))
      .def("run_ticks",
           [](PyFalconLoop& self, std::size_t count, double period_s) {
             // Runs ticks on the calling thread (the loop must be stopped): for tests and the
             // work-per-tick benchmark. Returns the mean work per tick in seconds.
             if (self.loop->running()) throw std::logic_error("run_ticks: stop the loop first");
             py::gil_scoped_release release;
             self.loop->on_start();
             std::int64_t total = 0;
             const std::int64_t base = monotonic_now_ns();
             for (std::size_t i = 0; i < count; ++i) {
               TickInfo info;
               info.tick = i;
               info.period_s = period_s;
               info.nominal_period_s = period_s;
               info.wake_ns = base + static_cast<std::int64_t>(static_cast<double>(i) * period_s * 1e9);
               info.deadline_ns = info.wake_ns;
               const std::int64_t t0 = monotonic_now_ns();
               self.loop->run_one_tick(info);
               total += monotonic_now_ns() - t0;
             }
             return count > 0 ? static_cast<double>(total) * 1e-9 / static_cast<double>(count) : 0.0;
           },
           py::arg("count"), py::arg("period_s") = 0.001)
      .def("__enter__", [](PyFalconLoop& self) -> PyFalconLoop& { return self; })
      .def("__exit__", [](PyFalconLoop& self, py::args) {
        py::gil_scoped_release release;
        self.loop->stop();
      });
}

}  // namespace telehaptic::bindings
