#include "cellsrv/drivers/sim/mock_cell.h"

#include <cmath>
#include <fstream>
#include <set>
#include <sstream>
#include <string>

#include <fmt/format.h>
#include <toml++/toml.h>

namespace cellsrv::sim {
namespace {

[[noreturn]] void Fail(const std::string& message) {
  throw DriverError(DriverErrorReason::kConfiguration, message);
}

// Reads the keys of one table, remembering which it used so that Finish() can reject the rest.
class TableReader {
 public:
  TableReader(const toml::table* table, std::string path) : table_(table), path_(std::move(path)) {}

  TableReader Sub(std::string_view key) {
    used_.insert(std::string(key));
    if (table_ == nullptr) return TableReader(nullptr, Join(key));
    const toml::node* node = table_->get(key);
    if (node == nullptr) return TableReader(nullptr, Join(key));
    if (!node->is_table()) Fail(fmt::format("{}: must be a table", Join(key)));
    return TableReader(node->as_table(), Join(key));
  }

  void Double(std::string_view key, double& out, double scale = 1.0) {
    const toml::node* node = Get(key);
    if (node == nullptr) return;
    const std::optional<double> value = node->value<double>();
    if (!value || !std::isfinite(*value)) Fail(fmt::format("{}: must be a number", Join(key)));
    out = *value * scale;
  }

  void Uint(std::string_view key, std::uint64_t& out) {
    const toml::node* node = Get(key);
    if (node == nullptr) return;
    const std::optional<std::int64_t> value = node->value<std::int64_t>();
    if (!value || *value < 0) Fail(fmt::format("{}: must be an integer >= 0", Join(key)));
    out = static_cast<std::uint64_t>(*value);
  }

  void String(std::string_view key, std::string& out) {
    const toml::node* node = Get(key);
    if (node == nullptr) return;
    const std::optional<std::string> value = node->value<std::string>();
    if (!value) Fail(fmt::format("{}: must be a string", Join(key)));
    out = *value;
  }

  template <int N>
  void Vector(std::string_view key, Eigen::Matrix<double, N, 1>& out, double scale = 1.0) {
    const toml::node* node = Get(key);
    if (node == nullptr) return;
    const toml::array* array = node->as_array();
    if (array == nullptr || static_cast<int>(array->size()) != N) {
      Fail(fmt::format("{}: must be an array of {} numbers", Join(key), N));
    }
    for (int i = 0; i < N; ++i) {
      const std::optional<double> value = (*array)[static_cast<std::size_t>(i)].value<double>();
      if (!value || !std::isfinite(*value)) {
        Fail(fmt::format("{}[{}]: must be a number", Join(key), i));
      }
      out[i] = *value * scale;
    }
  }

  // Rejects keys this reader did not ask for.
  void Finish() const {
    if (table_ == nullptr) return;
    for (auto&& [key, node] : *table_) {
      if (!used_.contains(std::string(key.str()))) {
        Fail(fmt::format("{}: unknown key", Join(key.str())));
      }
    }
  }

 private:
  const toml::node* Get(std::string_view key) {
    used_.insert(std::string(key));
    return table_ == nullptr ? nullptr : table_->get(key);
  }
  std::string Join(std::string_view key) const {
    return path_.empty() ? std::string(key) : path_ + "." + std::string(key);
  }

  const toml::table* table_;
  std::string path_;
  std::set<std::string> used_;
};

constexpr double kDeg = kRadPerDeg;

Pose PoseFromPositionRpy(const Eigen::Vector3d& position_mm, const Eigen::Vector3d& rpy_rad) {
  Pose pose;
  pose.position_mm = position_mm;
  pose.orientation = Eigen::AngleAxisd(rpy_rad.z(), Eigen::Vector3d::UnitZ()) *
                     Eigen::AngleAxisd(rpy_rad.y(), Eigen::Vector3d::UnitY()) *
                     Eigen::AngleAxisd(rpy_rad.x(), Eigen::Vector3d::UnitX());
  return pose;
}

void ReadRobot(TableReader robot, SimRobotSettings& s) {
  robot.String("id", s.id);
  robot.Vector<kNumJoints>("initial_joints_deg", s.initial_joints, kDeg);
  {
    TableReader tool = robot.Sub("physical_tool");
    Eigen::Vector3d position = s.physical_T_wrist_tool.position_mm;
    Eigen::Vector3d rpy = Eigen::Vector3d::Zero();
    tool.Vector<3>("position_mm", position);
    tool.Vector<3>("rpy_deg", rpy, kDeg);
    s.physical_T_wrist_tool = PoseFromPositionRpy(position, rpy);
    tool.Finish();
  }
  {
    TableReader k = robot.Sub("kinematic_errors");
    KinematicErrorSettings& e = s.kinematic_errors;
    k.Double("link_length_sigma_mm", e.link_length_sigma_mm);
    k.Double("twist_sigma_deg", e.twist_sigma_rad, kDeg);
    k.Double("joint_zero_sigma_deg", e.joint_zero_sigma_rad, kDeg);
    k.Vector<kNumJoints>("compliance_urad_per_nm", e.compliance_rad_per_nm, 1e-6);
    k.Double("upper_arm_mass_kg", e.upper_arm_mass_kg);
    k.Double("forearm_mass_kg", e.forearm_mass_kg);
    k.Double("payload_mass_kg", e.payload_mass_kg);
    k.Finish();
  }
  {
    TableReader r = robot.Sub("repeatability");
    r.Double("rp_mm", s.repeatability.rp_mm);
    r.Double("settle_time_constant_s", s.repeatability.settle_time_constant_s);
    r.Finish();
  }
  {
    TableReader v = robot.Sub("servo");
    v.Double("lag_s", s.servo.lag_s);
    v.Double("vibration_frequency_hz", s.servo.vibration_frequency_hz);
    v.Double("vibration_damping_ratio", s.servo.vibration_damping_ratio);
    v.Double("vibration_gain", s.servo.vibration_gain);
    v.Finish();
  }
  {
    TableReader l = robot.Sub("latch_link");
    l.Double("min_latency_s", s.latch_link.min_latency_s);
    l.Double("max_latency_s", s.latch_link.max_latency_s);
    l.Double("spike_probability", s.latch_link.spike_probability);
    l.Double("spike_latency_s", s.latch_link.spike_latency_s);
    l.Finish();
  }
  {
    TableReader j = robot.Sub("jog");
    j.Double("max_tcp_speed_mm_per_s", s.jog.max_tcp_speed_mm_per_s);
    j.Double("max_angular_speed_deg_per_s", s.jog.max_angular_speed_rad_per_s, kDeg);
    j.Double("joint_speed_fraction", s.jog.joint_speed_fraction);
    j.Double("accel_mm_per_s2", s.jog.accel_mm_per_s2);
    j.Double("angular_accel_deg_per_s2", s.jog.angular_accel_rad_per_s2, kDeg);
    j.Double("joint_accel_fraction", s.jog.joint_accel_fraction);
    j.Finish();
  }
  {
    TableReader m = robot.Sub("motion");
    m.Double("stop_and_look_s", s.stop_and_look_s);
    m.Double("stop_decel_mm_per_s2", s.stop_decel_mm_per_s2);
    m.Double("stop_decel_deg_per_s2", s.stop_decel_rad_per_s2, kDeg);
    m.Double("max_tcp_speed_mm_per_s", s.max_tcp_speed_mm_per_s);
    m.Finish();
  }
  robot.Finish();
}

}  // namespace

MockCellConfig ParseMockCellConfig(std::string_view toml_text, std::string_view source) {
  toml::table root;
  try {
    root = toml::parse(toml_text, source);
  } catch (const toml::parse_error& e) {
    std::ostringstream message;
    message << e;
    Fail(fmt::format("{}: {}", source, message.str()));
  }
  MockCellConfig config;
  try {
    TableReader top(&root, "");
    {
      TableReader cell = top.Sub("cell");
      cell.Uint("seed", config.seed);
      cell.Finish();
    }
    {
      TableReader clock = top.Sub("clock");
      clock.Double("real_time_factor", config.real_time_factor);
      clock.Finish();
      if (!(config.real_time_factor > 0.0)) Fail("clock.real_time_factor: must be > 0");
    }
    ReadRobot(top.Sub("robot"), config.robot);
    config.robot.seed = config.seed;
    config.robot.Validate();
  } catch (const DriverError& e) {
    Fail(fmt::format("{}: {}", source, e.what()));
  }
  return config;
}

MockCellConfig LoadMockCellConfig(const std::filesystem::path& path) {
  std::ifstream file(path);
  if (!file) Fail(fmt::format("cannot read mock cell configuration '{}'", path.string()));
  std::ostringstream text;
  text << file.rdbuf();
  return ParseMockCellConfig(text.str(), path.string());
}

MockCell::MockCell(const MockCellConfig& config)
    : config_(config),
      clock_(std::make_unique<SimClock>()),
      robot_(std::make_unique<SimRobot>(config.robot, *clock_)) {}

MockCell::~MockCell() { clock_->StopRealTime(); }

}  // namespace cellsrv::sim
