#include "cellsrv/drivers/sim/mock_cell.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <fstream>
#include <limits>
#include <mutex>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

#include "cellsrv/drivers/sim/rng.h"
#include "cellsrv/drivers/sim/scene/mesh.h"
#include "cellsrv/drivers/units.h"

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

  // A number or TOML's inf (the clock's "as fast as possible"); nan is refused.
  void DoubleOrInfinity(std::string_view key, double& out) {
    const toml::node* node = Get(key);
    if (node == nullptr) return;
    const std::optional<double> value = node->value<double>();
    if (!value || std::isnan(*value)) Fail(fmt::format("{}: must be a number or inf", Join(key)));
    out = *value;
  }

  void Uint(std::string_view key, std::uint64_t& out) {
    const toml::node* node = Get(key);
    if (node == nullptr) return;
    const std::optional<std::int64_t> value = node->value<std::int64_t>();
    if (!value || *value < 0) Fail(fmt::format("{}: must be an integer >= 0", Join(key)));
    out = static_cast<std::uint64_t>(*value);
  }

  void OptionalUint(std::string_view key, std::optional<std::uint64_t>& out) {
    std::uint64_t value = 0;
    if (Get(key) == nullptr) return;
    Uint(key, value);
    out = value;
  }

  void Int(std::string_view key, int& out, int min, int max) {
    const toml::node* node = Get(key);
    if (node == nullptr) return;
    const std::optional<std::int64_t> value = node->value<std::int64_t>();
    if (!value || *value < min || *value > max) {
      Fail(fmt::format("{}: must be an integer in [{}, {}]", Join(key), min, max));
    }
    out = static_cast<int>(*value);
  }

  void Bool(std::string_view key, bool& out) {
    const toml::node* node = Get(key);
    if (node == nullptr) return;
    if (!node->is_boolean()) Fail(fmt::format("{}: must be true or false", Join(key)));
    out = node->as_boolean()->get();
  }

  // A duration given as a number of `unit_s` seconds.
  void Duration(std::string_view key, CellDuration& out, double unit_s) {
    double value = ToSeconds(out) / unit_s;
    if (Get(key) == nullptr) return;
    Double(key, value);
    if (!(value >= 0.0)) Fail(fmt::format("{}: must be >= 0", Join(key)));
    out = SecondsToDuration(value * unit_s);
  }

  void String(std::string_view key, std::string& out) {
    const toml::node* node = Get(key);
    if (node == nullptr) return;
    const std::optional<std::string> value = node->value<std::string>();
    if (!value) Fail(fmt::format("{}: must be a string", Join(key)));
    out = *value;
  }

  // Returns whether the key was present.
  template <int N>
  bool Vector(std::string_view key, Eigen::Matrix<double, N, 1>& out, double scale = 1.0) {
    const toml::node* node = Get(key);
    if (node == nullptr) return false;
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
    return true;
  }

  const std::string& path() const { return path_; }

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

Pose PoseFromPositionRpy(const Eigen::Vector3d& position_mm, const Eigen::Vector3d& rpy_rad) {
  Pose pose;
  pose.position_mm = position_mm;
  pose.orientation = Eigen::AngleAxisd(rpy_rad.z(), Eigen::Vector3d::UnitZ()) *
                     Eigen::AngleAxisd(rpy_rad.y(), Eigen::Vector3d::UnitY()) *
                     Eigen::AngleAxisd(rpy_rad.x(), Eigen::Vector3d::UnitX());
  return pose;
}

// `position_mm` and `rpy_deg` of a table; either keeps the current value when missing.
void ReadPose(TableReader& table, Pose& pose) {
  table.Vector<3>("position_mm", pose.position_mm);
  Eigen::Vector3d rpy = Eigen::Vector3d::Zero();
  if (table.Vector<3>("rpy_deg", rpy, kRadPerDeg)) {
    pose.orientation = PoseFromPositionRpy(Eigen::Vector3d::Zero(), rpy).orientation;
  }
}
void ReadPose(TableReader& table, Eigen::Isometry3d& T) {
  Pose pose = Pose::FromIsometry(T);
  ReadPose(table, pose);
  T = pose.ToIsometry();
}

// A [...mounting] table: the nominal drawing, the size of the seeded error and its seed.
void ReadMounting(TableReader mount, Pose& nominal, MountingError& error,
                  std::optional<std::uint64_t>& seed) {
  ReadPose(mount, nominal);
  mount.Double("rotation_error_deg", error.rotation_error_rad, kRadPerDeg);
  mount.Double("translation_error_mm", error.translation_error_mm);
  mount.OptionalUint("seed", seed);
  mount.Finish();
}

void ReadRobot(TableReader robot, MockCellConfig& config) {
  SimRobotSettings& s = config.robot;
  robot.String("id", s.id);
  robot.Vector<kNumJoints>("initial_joints_deg", s.initial_joints, kRadPerDeg);
  {
    TableReader base = robot.Sub("base");
    ReadPose(base, config.T_world_base);
    base.Finish();
  }
  {
    TableReader tool = robot.Sub("physical_tool");
    ReadMounting(tool.Sub("mounting"), config.nominal_T_wrist_tool, config.tool_mounting_error,
                 config.tool_mounting_seed);
    tool.Double("shaft_radius_mm", config.tool.shaft_radius_mm);
    tool.Double("shaft_length_mm", config.tool.shaft_length_mm);
    tool.Double("cone_length_mm", config.tool.cone_length_mm);
    tool.Double("reflectance", config.tool.reflectance);
    tool.Finish();
    const ToolGeometry& g = config.tool;
    if (!(g.shaft_radius_mm > 0.0 && g.shaft_length_mm > 0.0 && g.cone_length_mm > 0.0)) {
      Fail("robot.physical_tool: shaft_radius_mm, shaft_length_mm and cone_length_mm must be > 0");
    }
    if (!(g.reflectance >= 0.0 && g.reflectance <= 1.0)) {
      Fail("robot.physical_tool.reflectance: must be in [0, 1]");
    }
  }
  {
    TableReader k = robot.Sub("kinematic_errors");
    KinematicErrorSettings& e = s.kinematic_errors;
    k.Double("link_length_sigma_mm", e.link_length_sigma_mm);
    k.Double("twist_sigma_deg", e.twist_sigma_rad, kRadPerDeg);
    k.Double("joint_zero_sigma_deg", e.joint_zero_sigma_rad, kRadPerDeg);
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
    j.Double("max_angular_speed_deg_per_s", s.jog.max_angular_speed_rad_per_s, kRadPerDeg);
    j.Double("joint_speed_fraction", s.jog.joint_speed_fraction);
    j.Double("accel_mm_per_s2", s.jog.accel_mm_per_s2);
    j.Double("angular_accel_deg_per_s2", s.jog.angular_accel_rad_per_s2, kRadPerDeg);
    j.Double("joint_accel_fraction", s.jog.joint_accel_fraction);
    j.Finish();
  }
  {
    TableReader m = robot.Sub("motion");
    m.Double("stop_and_look_s", s.stop_and_look_s);
    m.Double("stop_decel_mm_per_s2", s.stop_decel_mm_per_s2);
    m.Double("stop_decel_deg_per_s2", s.stop_decel_rad_per_s2, kRadPerDeg);
    m.Double("max_tcp_speed_mm_per_s", s.max_tcp_speed_mm_per_s);
    m.Finish();
  }
  robot.Finish();
}

void ReadScene(TableReader scene, MockSceneConfig& s) {
  {
    TableReader t = scene.Sub("table");
    t.Double("height_mm", s.table.height_mm);
    t.Vector<2>("center_xy_mm", s.table.center_xy_mm);
    t.Vector<2>("size_mm", s.table.size_mm);
    t.Double("reflectance", s.table.material.reflectance);
    t.Finish();
  }
  {
    TableReader b = scene.Sub("ball");
    b.Vector<3>("center_mm", s.ball_center_mm);
    b.Double("diameter_mm", s.ball_diameter_mm);
    b.Double("reflectance", s.ball_reflectance);
    b.Finish();
    if (!(s.ball_diameter_mm > 0.0)) Fail("scene.ball.diameter_mm: must be > 0");
  }
  {
    TableReader p = scene.Sub("part");
    std::string mesh = s.part_mesh.string();
    p.String("mesh", mesh);
    s.part_mesh = mesh;
    p.Double("sharp_edge_threshold_deg", s.sharp_edge_threshold_rad, kRadPerDeg);
    p.Double("reflectance", s.part_reflectance);
    std::string placement = s.placement.random ? "random" : "fixed";
    p.String("placement", placement);
    if (placement != "fixed" && placement != "random") {
      Fail(fmt::format("scene.part.placement: must be \"fixed\" or \"random\", got \"{}\"",
                       placement));
    }
    s.placement.random = placement == "random";
    ReadPose(p, s.placement.T_world_part);
    p.Vector<2>("random_center_xy_mm", s.placement.random_settings.center_xy_mm);
    p.Vector<2>("random_half_extent_mm", s.placement.random_settings.half_extent_mm);
    p.Double("random_max_tilt_deg", s.placement.random_settings.max_tilt_rad, kRadPerDeg);
    p.OptionalUint("placement_seed", s.placement.seed);
    {
      TableReader g = p.Sub("procedural");
      FilletedBlockSettings& f = s.procedural;
      g.Double("length_mm", f.length_mm);
      g.Double("height_mm", f.height_mm);
      g.Double("height_rise_mm", f.height_rise_mm);
      g.Double("width_mm", f.width_mm);
      g.Double("fillet_radius_mm", f.fillet_radius_mm);
      g.Double("bend_angle_deg", f.bend_angle_rad, kRadPerDeg);
      g.Double("bend_width_mm", f.bend_width_mm);
      g.Double("station_spacing_mm", f.station_spacing_mm);
      g.Int("fillet_segments", f.fillet_segments, 2, 1024);
      g.Int("face_subdivisions", f.face_subdivisions, 1, 1024);
      g.Double("feature_spacing_mm", f.feature_spacing_mm);
      g.Finish();
    }
    p.Finish();
    if (!(s.part_reflectance >= 0.0 && s.part_reflectance <= 1.0)) {
      Fail("scene.part.reflectance: must be in [0, 1]");
    }
    const double max_tilt = s.placement.random_settings.max_tilt_rad;
    if (!(max_tilt >= 0.0 && max_tilt < 5.0 * kRadPerDeg)) {
      Fail("scene.part.random_max_tilt_deg: must be in [0, 5)");
    }
    if (!(s.placement.random_settings.half_extent_mm.array() >= 0.0).all()) {
      Fail("scene.part.random_half_extent_mm: must be >= 0");
    }
  }
  scene.Finish();
}

void ReadScanner(TableReader t, MockScannerConfig& s) {
  LaserScannerSettings& m = s.settings.model;
  t.String("id", s.id);
  t.Int("points_per_profile", m.points_per_profile, 2, 4096);
  t.Double("z_min_mm", m.z_min_mm);
  t.Double("z_max_mm", m.z_max_mm);
  t.Double("field_width_mm", m.field_width_mm);
  t.Vector<3>("camera_position_mm", m.camera_position_mm);
  t.Double("noise_sigma_mm", m.noise_sigma_mm);
  t.Double("spike_fraction", m.spike_fraction);
  t.Double("spike_min_mm", m.spike_min_mm);
  t.Double("spike_max_mm", m.spike_max_mm);
  t.Double("grazing_limit_deg", m.grazing_limit_rad, kRadPerDeg);
  t.Double("grazing_band_deg", m.grazing_band_rad, kRadPerDeg);
  t.Double("min_signal", m.min_signal);
  t.Double("max_rate_hz", s.settings.max_rate_hz);
  t.Duration("exposure_us", s.settings.exposure, 1e-6);
  std::uint64_t capacity = s.settings.buffer_capacity;
  t.Uint("buffer_capacity", capacity);
  s.settings.buffer_capacity = static_cast<std::size_t>(capacity);
  t.OptionalUint("seed", s.seed);
  ReadMounting(t.Sub("mounting"), s.nominal_T_wrist_laser, s.mounting_error, s.mounting_seed);
  t.Finish();
  try {
    m.Validate();
  } catch (const std::invalid_argument& e) {
    Fail(fmt::format("scanner: {}", e.what()));
  }
  if (!(s.settings.max_rate_hz >= 2000.0)) Fail("scanner.max_rate_hz: must be >= 2000");
  if (s.settings.buffer_capacity == 0) Fail("scanner.buffer_capacity: must be > 0");
  const ScannerInfo limits;
  if (s.settings.exposure < limits.min_exposure || s.settings.exposure > limits.max_exposure) {
    Fail("scanner.exposure_us: must be in [10, 5000]");
  }
}

void ReadCamera(TableReader t, MockCameraConfig& c) {
  SimCameraSettings& s = c.settings;
  PinholeCamera& k = s.intrinsics;
  t.Vector<3>("eye_mm", c.eye_mm);
  t.Vector<3>("look_at_mm", c.look_at_mm);
  t.Vector<3>("up", c.up);
  t.Int("width", k.width, 1, 16384);
  t.Int("height", k.height, 1, 16384);
  t.Double("fx", k.fx);
  t.Double("fy", k.fy);
  t.Double("cx", k.cx);
  t.Double("cy", k.cy);
  t.Double("k1", k.k1);
  t.Double("k2", k.k2);
  t.Double("k3", k.k3);
  t.Bool("has_ptz", s.has_ptz);
  t.Double("pan_deg", s.initial_ptz.pan_rad, kRadPerDeg);
  t.Double("tilt_deg", s.initial_ptz.tilt_rad, kRadPerDeg);
  t.Double("zoom", s.initial_ptz.zoom);
  t.Double("pan_min_deg", s.ptz_limits.pan_min_rad, kRadPerDeg);
  t.Double("pan_max_deg", s.ptz_limits.pan_max_rad, kRadPerDeg);
  t.Double("tilt_min_deg", s.ptz_limits.tilt_min_rad, kRadPerDeg);
  t.Double("tilt_max_deg", s.ptz_limits.tilt_max_rad, kRadPerDeg);
  t.Double("zoom_max", s.ptz_limits.zoom_max);
  t.Duration("exposure_s", s.exposure, 1.0);
  ImageEffects& effects =
      s.view == SimCameraView::kScene ? s.scene_render.effects : s.silhouette.effects;
  t.Double("blur_sigma_px", effects.blur_sigma_px);
  t.Double("noise_sigma", effects.noise_sigma);
  if (s.view == SimCameraView::kScene) {
    SceneRenderSettings& r = s.scene_render;
    if (t.Vector<3>("light_direction", r.light_direction)) {
      if (!(r.light_direction.norm() > 0.0)) Fail(t.path() + ".light_direction: must not be 0");
      r.light_direction.normalize();
    }
    t.Double("light", r.light);
    t.Double("ambient", r.ambient);
    t.Double("background", r.background);
    t.Bool("shadows", r.shadows);
  } else {
    SilhouetteSettings& r = s.silhouette;
    t.Double("background", r.background);
    t.Double("vignetting", r.vignetting);
    t.Double("tool_grey", r.tool);
    t.Int("supersampling", r.supersampling, 1, 16);
  }
  t.OptionalUint("seed", c.seed);
  t.Finish();
  try {
    k.Validate();
    LookAt(c.eye_mm, c.look_at_mm, c.up);
  } catch (const std::invalid_argument& e) {
    Fail(fmt::format("{}: {}", t.path(), e.what()));
  }
  const PtzSettings& p = s.initial_ptz;
  const PtzLimits& l = s.ptz_limits;
  if (!(p.pan_rad >= l.pan_min_rad && p.pan_rad <= l.pan_max_rad && p.tilt_rad >= l.tilt_min_rad &&
        p.tilt_rad <= l.tilt_max_rad && p.zoom >= 1.0 && p.zoom <= l.zoom_max)) {
    Fail(t.path() + ": pan_deg, tilt_deg and zoom must lie within the PTZ limits (zoom >= 1)");
  }
  if (ToSeconds(s.exposure) <= 0.0) Fail(t.path() + ".exposure_s: must be > 0");
}

void ReadCameras(TableReader t, std::vector<MockCameraConfig>& cameras) {
  for (MockCameraConfig& camera : cameras) ReadCamera(t.Sub(camera.id), camera);
  t.Finish();
}

// Converts the scene's std::invalid_argument (and mesh errors) into configuration errors.
template <typename F>
auto AsConfigurationError(std::string_view what, F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const std::invalid_argument& e) {
    Fail(fmt::format("mock cell {}: {}", what, e.what()));
  } catch (const MeshLoadError& e) {
    Fail(fmt::format("mock cell {}: {}", what, e.what()));
  }
}

std::uint64_t SeedOr(const std::optional<std::uint64_t>& seed, std::uint64_t cell_seed,
                     std::string_view stream) {
  return seed ? *seed : Rng::DeriveSeed(cell_seed, stream);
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
      clock.DoubleOrInfinity("real_time_factor", config.real_time_factor);
      clock.Finish();
      if (!(config.real_time_factor > 0.0)) Fail("clock.real_time_factor: must be > 0");
    }
    ReadRobot(top.Sub("robot"), config);
    config.robot.seed = config.seed;
    config.robot.Validate();
    ReadScene(top.Sub("scene"), config.scene);
    ReadScanner(top.Sub("scanner"), config.scanner);
    ReadCameras(top.Sub("cameras"), config.cameras);
    top.Finish();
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
  MockCellConfig config = ParseMockCellConfig(text.str(), path.string());
  std::filesystem::path& mesh = config.scene.part_mesh;
  if (!mesh.empty() && mesh.is_relative()) mesh = path.parent_path() / mesh;
  return config;
}

std::vector<MockCameraConfig> DefaultMockCameras() {
  // The tool-tip calibration area: beside the tooling ball, one look-ahead (20 mm along -x)
  // from its centre, where the tool tip is when the laser looks at the ball; the two tool
  // cameras look at it 400 mm away from 20 mm above, 90 deg apart.
  const Eigen::Vector3d area(330.0, -250.0, 60.0);
  MockCameraConfig a;
  a.id = "tool_a";
  a.eye_mm = area + Eigen::Vector3d(400.0, 0.0, 20.0);
  a.look_at_mm = area;
  a.settings.view = SimCameraView::kToolSilhouette;
  a.settings.initial_ptz.zoom = 2.0;
  MockCameraConfig b = a;
  b.id = "tool_b";
  b.eye_mm = area + Eigen::Vector3d(0.0, 400.0, 20.0);
  MockCameraConfig overhead;
  overhead.id = "overhead";
  overhead.eye_mm = Eigen::Vector3d(450.0, 0.0, 1000.0);
  overhead.look_at_mm = Eigen::Vector3d(450.0, 0.0, 0.0);
  overhead.up = Eigen::Vector3d::UnitX();
  SimCameraSettings& o = overhead.settings;
  o.view = SimCameraView::kScene;
  o.has_ptz = false;
  o.intrinsics.fx = o.intrinsics.fy = 1400.0;
  o.intrinsics.k1 = -0.05;
  o.intrinsics.k2 = 0.0;
  o.scene_render.effects.blur_sigma_px = 0.6;
  return {a, b, overhead};
}

// Records the arm's physical flange after each controller cycle (it is registered right after
// the arm), so that the laser and the tool can be posed at any instant of the last few cycles.
class MockCell::TruthSampler final : public SimDevice {
 public:
  explicit TruthSampler(SimRobot& robot) : robot_(robot) { Record(robot.clock().now()); }

  void Step(CellTime now) override { Record(now); }

  // The physical flange at `t`, interpolated between the recorded cycles around it (position
  // linearly, orientation by slerp); clamped to the oldest and newest record.
  Eigen::Isometry3d T_base_wrist_at(CellTime t) const {
    std::lock_guard lock(mutex_);
    const std::size_t n = std::min(count_, kHistory);
    auto at = [&](std::size_t age) -> const Sample& {  // age 0: newest
      return samples_[(count_ - 1 - age) % kHistory];
    };
    if (t >= at(0).time) return at(0).pose.ToIsometry();
    for (std::size_t age = 1; age < n; ++age) {
      const Sample& older = at(age);
      if (t < older.time) continue;
      const Sample& newer = at(age - 1);
      const double f = ToSeconds(t - older.time) / ToSeconds(newer.time - older.time);
      Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
      T.translation() =
          older.pose.position_mm + f * (newer.pose.position_mm - older.pose.position_mm);
      T.linear() = older.pose.orientation.slerp(f, newer.pose.orientation).toRotationMatrix();
      return T;
    }
    return at(n - 1).pose.ToIsometry();
  }

 private:
  // 32 ms: covers a camera's mid-exposure (half of a 10 ms exposure) and a scanner exposure.
  static constexpr std::size_t kHistory = 8;
  struct Sample {
    CellTime time{};
    Pose pose;
  };
  void Record(CellTime now) {
    const Pose pose = robot_.Truth().T_base_wrist();
    std::lock_guard lock(mutex_);
    samples_[count_ % kHistory] = Sample{now, pose};
    ++count_;
  }

  SimRobot& robot_;
  mutable std::mutex mutex_;
  std::array<Sample, kHistory> samples_;
  std::size_t count_ = 0;
};

// Steps the scanner with the scene held shared, so that PlacePart never rebuilds the scene
// under a measurement.
class MockCell::ScannerStepper final : public SimDevice {
 public:
  ScannerStepper(SimProfileScanner& scanner, std::shared_mutex& scene_mutex)
      : scanner_(scanner), scene_mutex_(scene_mutex) {}
  void Step(CellTime now) override {
    std::shared_lock lock(scene_mutex_);
    scanner_.Step(now);
  }

 private:
  SimProfileScanner& scanner_;
  std::shared_mutex& scene_mutex_;
};

namespace {

// `config` with the arm's physical tool set to the true tool mounting.
MockCellConfig WithTrueToolMounting(MockCellConfig config) {
  AsConfigurationError("tool mounting", [&] {
    config.robot.physical_T_wrist_tool = Pose::FromIsometry(
        TrueToolMounting(config.nominal_T_wrist_tool.ToIsometry(), config.tool_mounting_error,
                         SeedOr(config.tool_mounting_seed, config.seed, "robot.tool.mounting")));
  });
  return config;
}

}  // namespace

MockCell::MockCell(const MockCellConfig& config)
    : config_(WithTrueToolMounting(config)),
      clock_(std::make_unique<SimClock>()),
      scene_(std::make_unique<Scene>()),
      robot_(std::make_unique<SimRobot>(config_.robot, *clock_)) {
  const std::uint64_t seed = config_.seed;
  // The scene.
  AsConfigurationError("scene", [&] {
    const MockSceneConfig& s = config_.scene;
    scene_->SetTable(s.table);
    ball_id_ = scene_->AddBall(s.ball_center_mm, s.ball_diameter_mm, {s.ball_reflectance});
    TriangleMesh mesh;
    std::string name;
    if (s.part_mesh.empty()) {
      FilletedBlock block = MakeFilletedBlock(s.procedural);
      mesh = std::move(block.mesh);
      feature_curves_part_ = {std::move(block.feature_curve_part)};
      name = "filleted block";
    } else {
      mesh = LoadMesh(s.part_mesh);
      feature_curves_part_ = SharpEdgePolylines(mesh, s.sharp_edge_threshold_rad);
      name = s.part_mesh.filename().string();
    }
    for (auto& polyline : feature_curves_part_) {
      polyline = DensifyPolyline(polyline, kFeatureCurveSpacingMm);
    }
    Eigen::Isometry3d T_world_part = s.placement.T_world_part;
    if (s.placement.random) {
      RandomPlacementSettings random = s.placement.random_settings;
      random.table_height_mm = s.table.height_mm;
      T_world_part = RandomPartPose(random, SeedOr(s.placement.seed, seed, "scene.part.placement"));
    }
    part_id_ = scene_->AddPart(name, std::move(mesh), T_world_part, {s.part_reflectance});
  });

  // The scanner: true mounting, pose source, trigger to the arm's latch, after the arm.
  AsConfigurationError("scanner", [&] {
    const MockScannerConfig& s = config_.scanner;
    T_wrist_laser_true_ = TrueMounting(s.nominal_T_wrist_laser.ToIsometry(), s.mounting_error,
                                       SeedOr(s.mounting_seed, seed, "scanner.mounting"));
    SimProfileScannerSettings settings = s.settings;
    settings.model.seed = SeedOr(s.seed, seed, "scanner");
    scanner_ = std::make_unique<SimProfileScanner>(
        s.id, *clock_, *scene_, settings, [this](CellTime t) { return TrueLaserPoseAt(t); });
  });
  truth_sampler_ = std::make_unique<TruthSampler>(*robot_);
  scanner_stepper_ = std::make_unique<ScannerStepper>(*scanner_, scene_mutex_);
  SimRobot* robot = robot_.get();
  trigger_truth_.resize(std::max<std::size_t>(config_.scanner.settings.buffer_capacity, 1));
  scanner_->SetTriggerOutput([this, robot](const ScannerTrigger& trigger) {
    robot->LatchAt(trigger.sequence, trigger.time);
    // The physical flange at the same instant the latch captures the encoders.
    const Eigen::Isometry3d truth = truth_sampler_->T_base_wrist_at(trigger.time);
    std::lock_guard lock(trigger_truth_mutex_);
    trigger_truth_[trigger.sequence % trigger_truth_.size()] = {trigger.sequence, truth};
  });
  clock_->AddDevice(*truth_sampler_);
  clock_->AddDevice(*scanner_stepper_);

  // The cameras.
  std::set<std::string> ids;
  for (const MockCameraConfig& c : config_.cameras) {
    if (!ids.insert(c.id).second) Fail(fmt::format("mock cell: camera id '{}' twice", c.id));
    AsConfigurationError("camera '" + c.id + "'", [&] {
      SimCameraSettings settings = c.settings;
      settings.T_world_head = LookAt(c.eye_mm, c.look_at_mm, c.up);
      settings.tool = config_.tool;
      settings.seed = SeedOr(c.seed, seed, "cameras." + c.id);
      cameras_.push_back(std::make_unique<SimCamera>(
          c.id, *clock_, scene_.get(), settings, [this](CellTime t) { return TrueToolPoseAt(t); },
          &scene_mutex_));
    });
  }
}

MockCell::~MockCell() {
  clock_->StopRealTime();
  clock_->RemoveDevice(*scanner_stepper_);
  clock_->RemoveDevice(*truth_sampler_);
}

Eigen::Isometry3d MockCell::TrueLaserPoseAt(CellTime t) const {
  return config_.T_world_base * truth_sampler_->T_base_wrist_at(t) * T_wrist_laser_true_;
}

std::optional<Eigen::Isometry3d> MockCell::TrueToolPoseAt(CellTime t) const {
  return config_.T_world_base * truth_sampler_->T_base_wrist_at(t) *
         robot_->Truth().physical_T_wrist_tool().ToIsometry();
}

const SimCamera& MockCell::FindCamera(std::string_view id) const {
  for (const auto& camera : cameras_) {
    if (camera->id() == id) return *camera;
  }
  throw DriverError(DriverErrorReason::kInvalidArgument,
                    fmt::format("mock cell has no camera '{}'", id));
}

SimCamera& MockCell::camera(std::string_view id) { return const_cast<SimCamera&>(FindCamera(id)); }

std::vector<SimCamera*> MockCell::cameras() {
  std::vector<SimCamera*> out;
  for (const auto& camera : cameras_) out.push_back(camera.get());
  return out;
}

void MockCell::PlacePart(const Eigen::Isometry3d& T_world_part) {
  if (!T_world_part.matrix().allFinite()) {
    throw DriverError(DriverErrorReason::kInvalidArgument, "PlacePart: pose is not finite");
  }
  std::unique_lock lock(scene_mutex_);
  scene_->SetPartPose(part_id_, T_world_part);
}

Eigen::Isometry3d MockCell::PlacePartRandomly(std::uint64_t seed) {
  RandomPlacementSettings random = config_.scene.placement.random_settings;
  random.table_height_mm = config_.scene.table.height_mm;
  Eigen::Isometry3d T_world_part = RandomPartPose(random, seed);
  PlacePart(T_world_part);
  return T_world_part;
}

void MockCell::SetScannerDisconnected(bool disconnected) {
  scanner_->SetDisconnected(disconnected);
}
void MockCell::InjectScannerDropoutBurst(CellDuration duration) {
  scanner_->InjectDropoutBurst(duration);
}
void MockCell::SetScannerNoiseSigma(double sigma_mm) {
  if (!std::isfinite(sigma_mm)) {
    throw DriverError(DriverErrorReason::kInvalidArgument, "SetScannerNoiseSigma: not finite");
  }
  scanner_->SetNoiseSigma(sigma_mm);
}

Eigen::Isometry3d MockCell::GroundTruth::T_wrist_tool() const {
  return cell_.robot_->Truth().physical_T_wrist_tool().ToIsometry();
}

std::optional<Eigen::Isometry3d> MockCell::GroundTruth::T_base_wrist_at_trigger(
    std::uint64_t sequence) const {
  std::lock_guard lock(cell_.trigger_truth_mutex_);
  const auto& ring = cell_.trigger_truth_;
  if (ring.empty()) return std::nullopt;
  const TriggerTruth& slot = ring[sequence % ring.size()];
  if (slot.sequence != sequence) return std::nullopt;
  return slot.T_base_wrist;
}
Eigen::Isometry3d MockCell::GroundTruth::T_world_laser_now() const {
  return cell_.config_.T_world_base * cell_.robot_->Truth().T_base_wrist().ToIsometry() *
         cell_.T_wrist_laser_true_;
}
Eigen::Isometry3d MockCell::GroundTruth::T_world_tool_now() const {
  return cell_.config_.T_world_base * cell_.robot_->Truth().T_base_tool().ToIsometry();
}
Eigen::Isometry3d MockCell::GroundTruth::T_world_camera(std::string_view camera_id) const {
  return cell_.FindCamera(camera_id).true_T_world_camera();
}
PinholeCamera MockCell::GroundTruth::camera_intrinsics(std::string_view camera_id) const {
  return cell_.FindCamera(camera_id).true_intrinsics();
}
Eigen::Isometry3d MockCell::GroundTruth::T_world_part() const {
  std::shared_lock lock(cell_.scene_mutex_);
  return cell_.scene_->part_pose(cell_.part_id_);
}
std::vector<std::vector<Eigen::Vector3d>> MockCell::GroundTruth::feature_curves_world() const {
  const Eigen::Isometry3d T = T_world_part();
  std::vector<std::vector<Eigen::Vector3d>> out;
  out.reserve(cell_.feature_curves_part_.size());
  for (const auto& curve : cell_.feature_curves_part_) {
    std::vector<Eigen::Vector3d>& world = out.emplace_back();
    world.reserve(curve.size());
    for (const Eigen::Vector3d& p : curve) world.push_back(T * p);
  }
  return out;
}
Eigen::Vector3d MockCell::GroundTruth::ball_center_world_mm() const {
  return cell_.scene_->ball_center(cell_.ball_id_);
}

}  // namespace cellsrv::sim
