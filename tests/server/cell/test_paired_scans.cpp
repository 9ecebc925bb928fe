// PairedScans on the mock cell (sim::MockCell, no gRPC): every laser profile meets the pose
// latched at its exposure, in order, through latency spikes of the latch link; poses that never
// come, poses that come too late, profiles the scanner lost and readers that fall behind are
// reported, never papered over.

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "cellsrv/cell/errors.h"
#include "cellsrv/cell/paired_scans.h"
#include "cellsrv/drivers/sim/mock_cell.h"

namespace cellsrv {
namespace {

using std::chrono::milliseconds;
using std::chrono::seconds;
using std::chrono::steady_clock;
using ::testing::HasSubstr;

constexpr double kRate = 200.0;  // [Hz] free-running profile rate

// What a test keeps of a sample: the profile's identity and the pose (not the points).
struct Received {
  std::uint64_t sequence = 0;
  CellTime mid_exposure{};
  std::optional<LatchedPose> pose;
};

Received Keep(const ScanSample& sample) {
  return {sample.profile.sequence, sample.profile.mid_exposure(), sample.pose};
}

// Runs a reader on its own thread, as the StreamScan handler will: reads in batches until told
// to finish and nothing is left.
class Consumer {
 public:
  explicit Consumer(PairedScans& scans) : reader_(scans.OpenReader()) {
    thread_ = std::thread([this] {
      try {
        while (true) {
          const bool finishing = finish_;
          const std::vector<ScanSample> batch =
              reader_.Read(256, steady_clock::now() + milliseconds(20));
          for (const ScanSample& sample : batch) received_.push_back(Keep(sample));
          if (batch.empty() && finishing) return;
        }
      } catch (const std::exception& e) {
        error_ = e.what();
      }
    });
  }
  ~Consumer() { Finish(); }

  // Everything emitted so far, once the thread has read it.
  const std::vector<Received>& Finish() {
    finish_ = true;
    if (thread_.joinable()) thread_.join();
    return received_;
  }
  const std::string& error() const { return error_; }

 private:
  PairedScans::Reader reader_;
  std::atomic<bool> finish_{false};
  std::vector<Received> received_;
  std::string error_;
  std::thread thread_;
};

// Collects every controller cycle's state (Robot::ReadStatesSince keeps only the last 30 s).
class StateRecorder {
 public:
  explicit StateRecorder(Robot& robot) : robot_(robot) {}
  void Poll() {
    const std::uint64_t after = states_.empty() ? 0 : states_.back().sequence;
    for (RobotState& state : robot_.ReadStatesSince(after)) {
      if (!states_.empty() && state.sequence != states_.back().sequence + 1) ++gaps_;
      states_.push_back(std::move(state));
    }
  }
  const std::vector<RobotState>& states() const { return states_; }
  int gaps() const { return gaps_; }

 private:
  Robot& robot_;
  std::vector<RobotState> states_;
  int gaps_ = 0;
};

// What SimRobot::LatchAt latches for a trigger at `t`: the encoder joints linearly interpolated
// between the two controller cycles around it, t in (t[k-1], t[k]] (the scanner triggers in the
// cycle in which the mid-exposure falls). nullopt if those cycles were not recorded.
std::optional<JointVector> ExpectedLatchedJoints(const std::vector<RobotState>& states,
                                                 CellTime t) {
  const auto k = std::lower_bound(states.begin(), states.end(), t,
                                  [](const RobotState& s, CellTime time) { return s.time < time; });
  if (k == states.begin() || k == states.end()) return std::nullopt;
  const RobotState& newer = *k;
  const RobotState& older = *std::prev(k);
  if (newer.sequence != older.sequence + 1) return std::nullopt;
  const double f = ToSeconds(t - older.time) / ToSeconds(sim::SimClock::kCycle);
  if (f >= 1.0) return newer.joints;
  return JointVector(older.joints + f * (newer.joints - older.joints));
}

// Laser pointing straight down, sweeping along base +y.
Pose LaserDownAt(const Eigen::Vector3d& origin_mm) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear().col(0) = Eigen::Vector3d::UnitY();
  T.linear().col(1) = Eigen::Vector3d::UnitX();
  T.linear().col(2) = -Eigen::Vector3d::UnitZ();
  T.translation() = origin_mm;
  return Pose::FromIsometry(T);
}

// 16 s at kSweepSpeed: the 10 s scan fits with room for a late start in real-time mode.
const Eigen::Vector3d kSweepStart(400.0, -160.0, 105.0);
const Eigen::Vector3d kSweepEnd(400.0, 160.0, 105.0);
constexpr double kSweepSpeed = 20.0;  // [mm/s]: profiles 0.1 mm apart at 200 Hz

sim::MockCellConfig Config(std::uint64_t seed) {
  sim::MockCellConfig config;
  config.seed = seed;
  config.robot.seed = seed;
  return config;
}

// Brings the arm and the scanner up, the laser frame as the robot's tool.
void StartDevices(sim::MockCell& cell) {
  cell.robot().Configure();
  cell.robot().Activate();
  cell.scanner().Configure();
  cell.scanner().Activate();
  cell.robot().SetTool(cell.config().scanner.nominal_T_wrist_laser);
}

// Waits on the cell clock (stepping it in stepped mode) until `done`; false at the timeout.
bool RunUntil(sim::MockCell& cell, const std::function<bool()>& done, CellDuration timeout) {
  return cell.clock().WaitUntil(done, cell.clock().now() + timeout);
}
void RunFor(sim::MockCell& cell, CellDuration duration) { cell.clock().SleepFor(duration); }

// Free-runs the scanner until profile `last_sequence` is readable, then stops it and lets the
// exposure in progress finish. Returns the last profile's sequence (in real-time mode the stop
// may land a cycle or two after `last_sequence`).
std::uint64_t ScanThrough(
    sim::MockCell& cell, std::uint64_t last_sequence,
    const std::function<void()>& each_cycle = [] {}) {
  sim::SimProfileScanner& scanner = cell.scanner();
  scanner.StartFreeRunning(kRate);
  const bool reached = RunUntil(
      cell,
      [&] {
        each_cycle();
        return scanner.LatestProfile().sequence >= last_sequence;
      },
      SecondsToDuration(2.0 * static_cast<double>(last_sequence) / kRate + 1.0));
  scanner.StopFreeRunning();
  EXPECT_TRUE(reached) << "the scanner did not reach profile " << last_sequence;
  RunFor(cell, milliseconds(20));
  return scanner.LatestProfile().sequence;
}

// Every sample emitted: waits in wall time (without stepping the clock) for the pump.
bool WaitForAllEmitted(PairedScans& scans, std::uint64_t last_sequence) {
  return scans.WaitForSequence(last_sequence, steady_clock::now() + seconds(20)).has_value();
}

double WallSeconds(steady_clock::time_point since) {
  return std::chrono::duration<double>(steady_clock::now() - since).count();
}

// --- The acceptance test: a linear sweep, 2000 profiles, latency spikes of 1 s and 3 s. ---

// Parameter: the clock's real-time factor, or 0: stepped by the test thread, flat out. Stepped is
// the hardest case for the pump (simulated time runs as fast as the CPU allows while the pump
// polls in wall time) and lands every command on its cycle; x20 is the server's threading (the
// clock's own thread, the pump, a reader thread). A free-running real-time clock (factor
// infinity) adds nothing for the pump that stepped does not, but outruns the test thread's own
// choreography (when to start, spike and stop), so it is not a parameter.
class PairedScansAcceptance : public ::testing::TestWithParam<double> {};

TEST_P(PairedScansAcceptance, EveryProfileOfASweepIsPairedInOrderThroughLatencySpikes) {
  const auto wall_start = steady_clock::now();
  sim::MockCell cell(Config(7));
  sim::SimRobot& robot = cell.robot();
  StartDevices(cell);
  const ReachabilityResult start_reach = robot.CheckReachable(LaserDownAt(kSweepStart));
  const ReachabilityResult end_reach = robot.CheckReachable(LaserDownAt(kSweepEnd));
  ASSERT_TRUE(start_reach.reachable) << start_reach.message;
  ASSERT_TRUE(end_reach.reachable) << end_reach.message;
  if (GetParam() > 0.0) cell.clock().StartRealTime(GetParam());
  StateRecorder states(robot);
  PairedScans scans(cell.scanner(), robot, cell.clock());
  scans.Start();
  Consumer consumer(scans);

  robot.MoveJointsToPose(LaserDownAt(kSweepStart), JointMotion{});
  ASSERT_TRUE(robot.WaitMotionDone(seconds(30)));
  CartesianMotion motion;
  motion.speed_mm_per_s = kSweepSpeed;
  robot.MoveLinear(LaserDownAt(kSweepEnd), motion);
  // Scan at cruise speed only, so that neighbouring profiles have clearly different poses.
  ASSERT_TRUE(RunUntil(
      cell,
      [&] {
        states.Poll();
        return robot.ReadState().tcp_speed_mm_per_s > 0.98 * kSweepSpeed;
      },
      seconds(5)));
  const CellTime scan_start = cell.clock().now();
  int spikes = 0;
  const std::uint64_t last = ScanThrough(cell, 2000, [&] {
    states.Poll();
    const CellTime now = cell.clock().now();
    if (spikes == 0 && now >= scan_start + seconds(2)) {
      robot.InjectLatencySpike(seconds(1), milliseconds(500));
      ++spikes;
    } else if (spikes == 1 && now >= scan_start + seconds(5)) {
      robot.InjectLatencySpike(seconds(3), milliseconds(500));
      ++spikes;
    }
  });
  // The 3 s spike holds back every pose after it too (the link is FIFO): let them all arrive.
  ASSERT_TRUE(RunUntil(
      cell,
      [&] {
        states.Poll();
        return cell.clock().now() >= scan_start + seconds(15);
      },
      seconds(30)));
  ASSERT_TRUE(WaitForAllEmitted(scans, last));
  ASSERT_TRUE(robot.WaitMotionDone(seconds(30)));
  states.Poll();
  const std::vector<Received>& received = consumer.Finish();
  const PairedScansStats stats = scans.stats();

  ASSERT_EQ(spikes, 2);
  EXPECT_EQ(consumer.error(), "");
  EXPECT_EQ(states.gaps(), 0);
  if (GetParam() == 0.0) {
    EXPECT_EQ(last, 2000u);  // stepped: the stop lands on the cycle
  }
  EXPECT_GE(last, 2000u);
  ASSERT_EQ(received.size(), last);

  // Each latched pose is what the arm's latch computes from the encoder joints at that profile's
  // mid-exposure, to rounding: a pose one sequence off would be 0.1 mm off.
  constexpr double kJointTolerance = 1e-12;    // [rad]
  constexpr double kPositionTolerance = 1e-9;  // [mm]
  constexpr double kAngleTolerance = 1e-12;    // [rad]
  const sim::ArmKinematics& nominal = robot.nominal_kinematics();
  double max_joint_error = 0.0, max_position_error = 0.0, max_angle_error = 0.0;
  double min_step_mm = std::numeric_limits<double>::infinity();
  std::optional<Eigen::Vector3d> previous_position;
  std::size_t mismatches = 0;
  for (std::size_t k = 0; k < received.size(); ++k) {
    const Received& r = received[k];
    ASSERT_EQ(r.sequence, k + 1) << "order or gap at sample " << k;
    ASSERT_TRUE(r.pose.has_value()) << "profile " << r.sequence << " unpaired";
    EXPECT_EQ(r.pose->sequence, r.sequence);
    EXPECT_EQ(r.pose->time, r.mid_exposure) << "profile " << r.sequence;
    const std::optional<JointVector> q = ExpectedLatchedJoints(states.states(), r.mid_exposure);
    ASSERT_TRUE(q.has_value()) << "no recorded cycles around profile " << r.sequence;
    const Eigen::Isometry3d expected = nominal.ForwardKinematics(*q);
    const Eigen::Isometry3d latched = r.pose->T_base_wrist.ToIsometry();
    const double joint_error = (r.pose->joints - *q).cwiseAbs().maxCoeff();
    const double position_error = (latched.translation() - expected.translation()).norm();
    const double angle_error = Eigen::Quaterniond(latched.rotation())
                                   .angularDistance(Eigen::Quaterniond(expected.rotation()));
    max_joint_error = std::max(max_joint_error, joint_error);
    max_position_error = std::max(max_position_error, position_error);
    max_angle_error = std::max(max_angle_error, angle_error);
    mismatches += joint_error > kJointTolerance || position_error > kPositionTolerance ||
                  angle_error > kAngleTolerance;
    if (previous_position) {
      min_step_mm = std::min(min_step_mm, (expected.translation() - *previous_position).norm());
    }
    previous_position = expected.translation();
  }
  EXPECT_EQ(mismatches, 0u);
  EXPECT_GT(min_step_mm, 1000.0 * kPositionTolerance) << "an off-by-one pairing must show";

  EXPECT_EQ(stats.paired, last);
  EXPECT_EQ(stats.unpaired, 0u);
  EXPECT_EQ(stats.late_poses_dropped, 0u);
  EXPECT_EQ(stats.poses_without_profile, 0u);
  EXPECT_EQ(stats.profiles_lost_by_scanner, 0u);
  EXPECT_EQ(stats.driver_read_errors, 0u);
  EXPECT_EQ(stats.pending_profiles, 0u);
  EXPECT_EQ(stats.last_sequence, last);
  // The 3 s spike was felt: its poses took 3 s, and the profiles behind them queued. (No upper
  // bound: the figure includes the pump's own lag, which on a clock stepped flat out can be
  // seconds of cell time without harm.)
  EXPECT_GE(stats.max_pose_delay, seconds(3));
  EXPECT_GE(stats.max_pending_profiles, 500u);
  std::printf(
      "real-time factor %g: %zu profiles paired, worst pose delay %.3f s, at most %zu profiles "
      "waiting, max mismatch %.2e rad (joints) %.2e mm %.2e rad (pose), smallest step between "
      "neighbours %.3f mm, wall %.2f s\n",
      GetParam(), received.size(), ToSeconds(stats.max_pose_delay), stats.max_pending_profiles,
      max_joint_error, max_position_error, max_angle_error, min_step_mm, WallSeconds(wall_start));
}

std::string ClockModeName(const ::testing::TestParamInfo<double>& param) {
  if (param.param == 0.0) return "SteppedFlatOut";
  return "RealTimeTimes" + std::to_string(static_cast<int>(param.param));
}

INSTANTIATE_TEST_SUITE_P(ClockModes, PairedScansAcceptance, ::testing::Values(0.0, 20.0),
                         ClockModeName);

// --- Failure modes. ---

TEST(PairedScans, APoseThatNeverArrivesGivesAnUnpairedSampleNeverAnotherPose) {
  const auto wall_start = steady_clock::now();
  sim::MockCell cell(Config(11));
  StartDevices(cell);
  cell.clock().StartRealTime(20.0);
  PairedScansSettings settings;
  settings.pose_timeout = milliseconds(1500);
  PairedScans scans(cell.scanner(), cell.robot(), cell.clock(), settings);
  scans.Start();
  Consumer consumer(scans);

  // 1 s of scanning, the latch link down for 4 s (longer than the bound), 1 s more.
  sim::SimProfileScanner& scanner = cell.scanner();
  scanner.StartFreeRunning(kRate);
  RunFor(cell, seconds(1));
  // Bracket each switch between two clock readings (the clock runs on its own thread).
  const CellTime lost_after = cell.clock().now();
  cell.robot().SetLinkLost(true);
  const CellTime lost_before = cell.clock().now();
  RunFor(cell, seconds(4));
  const CellTime back_after = cell.clock().now();
  cell.robot().SetLinkLost(false);
  const CellTime back_before = cell.clock().now();
  RunFor(cell, seconds(1));
  scanner.StopFreeRunning();
  RunFor(cell, milliseconds(20));
  const std::uint64_t last = scanner.LatestProfile().sequence;
  RunFor(cell, milliseconds(1500));
  ASSERT_TRUE(WaitForAllEmitted(scans, last));
  const std::vector<Received>& received = consumer.Finish();
  const PairedScansStats stats = scans.stats();

  EXPECT_EQ(consumer.error(), "");
  ASSERT_EQ(received.size(), last);
  std::uint64_t unpaired = 0;
  std::optional<std::size_t> first_unpaired, last_unpaired;
  for (std::size_t k = 0; k < received.size(); ++k) {
    const Received& r = received[k];
    ASSERT_EQ(r.sequence, k + 1);
    if (r.pose) {
      // Never someone else's pose.
      EXPECT_EQ(r.pose->sequence, r.sequence);
      EXPECT_EQ(r.pose->time, r.mid_exposure);
    } else {
      ++unpaired;
      if (!first_unpaired) first_unpaired = k;
      last_unpaired = k;
    }
  }
  ASSERT_TRUE(first_unpaired.has_value());
  // One run: the profiles whose poses were in flight or latched while the link was down, except
  // those within the bound of the link coming back.
  EXPECT_EQ(*last_unpaired - *first_unpaired + 1, unpaired);
  const CellTime first_mid = received[*first_unpaired].mid_exposure;
  const CellTime last_mid = received[*last_unpaired].mid_exposure;
  // The first: in flight when the link went down (0.2 to 0.3 s late, 1 s on a random spike).
  const CellDuration cycle = sim::SimClock::kCycle;
  EXPECT_GE(first_mid, lost_after - seconds(1) - cycle);
  EXPECT_LE(first_mid, lost_before + cycle);
  // The last: its pose arrived, with the link, after the bound. None later: their poses came
  // within it. (A profile is judged at the first poll after its deadline, 2 ms wall = 40 ms cell
  // here, so a pose that comes a little after the bound but before that poll is still paired.)
  EXPECT_LE(last_mid, back_before - settings.pose_timeout + cycle);
  EXPECT_GE(last_mid, back_after - settings.pose_timeout - milliseconds(500));
  EXPECT_EQ(stats.unpaired, unpaired);
  EXPECT_EQ(stats.paired + stats.unpaired, last);
  // Every pose of an unpaired profile did arrive in the end (the link loses none), and was dropped.
  EXPECT_EQ(stats.late_poses_dropped, unpaired);
  EXPECT_EQ(stats.poses_without_profile, 0u);
  EXPECT_EQ(stats.profiles_lost_by_scanner, 0u);
  EXPECT_GE(stats.max_pose_delay, seconds(3));
  std::printf(
      "link lost 4 s: %zu profiles, %llu paired, %llu unpaired, %llu late poses dropped, "
      "worst pose delay %.3f s, wall %.2f s\n",
      received.size(), static_cast<unsigned long long>(stats.paired),
      static_cast<unsigned long long>(unpaired),
      static_cast<unsigned long long>(stats.late_poses_dropped), ToSeconds(stats.max_pose_delay),
      WallSeconds(wall_start));
}

TEST(PairedScans, APumpSlowerThanTheBoundDelaysSamplesButNeverUnpairsThem) {
  sim::MockCellConfig config = Config(17);
  config.robot.latch_link.spike_probability = 0.0;  // every pose within 0.3 s, inside the bound
  sim::MockCell cell(config);
  StartDevices(cell);
  // The clock stepped flat out: one 200 ms poll is seconds of cell time, longer than the bound.
  PairedScansSettings settings;
  settings.pose_timeout = milliseconds(400);
  settings.poll_period = milliseconds(200);
  PairedScans scans(cell.scanner(), cell.robot(), cell.clock(), settings);
  scans.Start();
  const std::uint64_t last = ScanThrough(cell, 400);
  RunFor(cell, milliseconds(500));
  ASSERT_TRUE(WaitForAllEmitted(scans, last));
  const PairedScansStats stats = scans.stats();
  EXPECT_GT(stats.max_pose_delay, settings.pose_timeout) << "the pump must have lagged";
  EXPECT_EQ(stats.paired, last);
  EXPECT_EQ(stats.unpaired, 0u);
  EXPECT_EQ(stats.late_poses_dropped, 0u);
  std::printf("slow pump: %llu paired, worst pose delay %.3f s (bound %.3f s)\n",
              static_cast<unsigned long long>(stats.paired), ToSeconds(stats.max_pose_delay),
              ToSeconds(settings.pose_timeout));
}

TEST(PairedScans, AReaderThatFallsBehindTheCapacityGetsResourceExhausted) {
  sim::MockCell cell(Config(3));
  StartDevices(cell);
  PairedScansSettings settings;
  settings.capacity = 50;
  PairedScans scans(cell.scanner(), cell.robot(), cell.clock(), settings);
  PairedScans::Reader slow = scans.OpenReader();
  PairedScans::Reader prompt = scans.OpenReader();
  std::vector<Received> prompt_received;

  // Four rounds of 30 profiles; the pump runs only once each round's poses are in, so that it
  // emits exactly 30 samples per round (fewer than the capacity) and the prompt reader reads them
  // before the next round: it reads all 120 through a buffer of 50, the slow one cannot.
  for (std::uint64_t round = 1; round <= 4; ++round) {
    ASSERT_EQ(ScanThrough(cell, 30 * round), 30 * round);
    RunFor(cell, milliseconds(1500));
    scans.Start();
    ASSERT_TRUE(WaitForAllEmitted(scans, 30 * round));
    scans.Stop();
    for (const ScanSample& sample : prompt.Read(100, steady_clock::now())) {
      prompt_received.push_back(Keep(sample));
    }
  }
  ASSERT_EQ(prompt_received.size(), 120u);
  for (std::size_t k = 0; k < prompt_received.size(); ++k) {
    EXPECT_EQ(prompt_received[k].sequence, k + 1);
    EXPECT_TRUE(prompt_received[k].pose.has_value());
  }
  for (int attempt = 0; attempt < 2; ++attempt) {  // and it stays behind
    try {
      slow.Read(10, steady_clock::now());
      ADD_FAILURE() << "a reader 120 samples behind a buffer of 50 must fail";
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kResourceExhausted);
      EXPECT_EQ(e.reason(), "SCAN_READER_BEHIND");
      EXPECT_THAT(e.what(),
                  HasSubstr("its next sample is #0 but the oldest kept is #70, profile 71 "
                            "(capacity 50, 120 emitted); 70 samples are lost to it"));
    }
  }
  // A reader opened now is not behind: it waits for what comes next.
  PairedScans::Reader late = scans.OpenReader();
  EXPECT_TRUE(late.Read(10, steady_clock::now() + milliseconds(5)).empty());
  EXPECT_EQ(scans.stats().paired, 120u);
}

TEST(PairedScans, ProfilesTheScannerDroppedAreReportedAndTheirPosesDropped) {
  sim::MockCellConfig config = Config(5);
  config.scanner.settings.buffer_capacity = 10;
  sim::MockCell cell(config);
  StartDevices(cell);
  PairedScans scans(cell.scanner(), cell.robot(), cell.clock());
  PairedScans::Reader reader = scans.OpenReader();
  // Nobody drains the scanner during 30 profiles: it keeps the last 10.
  ASSERT_EQ(ScanThrough(cell, 30), 30u);
  RunFor(cell, milliseconds(1500));
  scans.Start();
  ASSERT_TRUE(WaitForAllEmitted(scans, 30));
  const std::vector<ScanSample> samples = reader.Read(100, steady_clock::now());
  ASSERT_EQ(samples.size(), 10u);
  for (std::size_t k = 0; k < samples.size(); ++k) {
    EXPECT_EQ(samples[k].profile.sequence, 21 + k);
    ASSERT_TRUE(samples[k].pose.has_value());
    EXPECT_EQ(samples[k].pose->sequence, samples[k].profile.sequence);
  }
  const PairedScansStats stats = scans.stats();
  EXPECT_EQ(stats.profiles_lost_by_scanner, 20u);
  EXPECT_EQ(stats.poses_without_profile, 20u);
  EXPECT_EQ(stats.paired, 10u);
  EXPECT_EQ(stats.unpaired, 0u);
}

// --- Snapshots (stop-and-look). ---

TEST(PairedScans, SnapshotsHandedInArePairedInSequenceWithFreeRunningProfiles) {
  sim::MockCell cell(Config(13));
  sim::SimRobot& robot = cell.robot();
  sim::SimProfileScanner& scanner = cell.scanner();
  StartDevices(cell);
  cell.clock().StartRealTime(20.0);
  PairedScans scans(scanner, robot, cell.clock());
  scans.Start();
  Consumer consumer(scans);

  std::vector<std::uint64_t> snapshots;
  const JointVector home = robot.ReadState().joints;
  for (int i = 0; i < 3; ++i) {
    const JointVector target = home + JointVector::Constant(0.05 * (i + 1));
    robot.MoveJoints(target, JointMotion{});
    ASSERT_TRUE(robot.WaitMotionDone(seconds(30)));
    const RobotState at_rest = robot.ReadState();
    const Profile snapshot = scanner.Snapshot();
    scans.AddSnapshot(snapshot);
    snapshots.push_back(snapshot.sequence);
    const std::optional<ScanSample> sample =
        scans.WaitForSequence(snapshot.sequence, steady_clock::now() + seconds(20));
    ASSERT_TRUE(sample.has_value()) << "snapshot " << snapshot.sequence;
    ASSERT_TRUE(sample->pose.has_value());
    EXPECT_EQ(sample->pose->sequence, snapshot.sequence);
    EXPECT_EQ(sample->pose->time, snapshot.mid_exposure());
    EXPECT_LT((sample->pose->joints - at_rest.joints).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LT((sample->pose->T_base_wrist.position_mm - at_rest.T_base_wrist.position_mm).norm(),
              1e-9);
    // Free-running profiles in between share the sequence.
    ScanThrough(cell, snapshot.sequence + 10);
  }

  // Handed in twice: refused, the first copy stands.
  const std::optional<ScanSample> first =
      scans.WaitForSequence(snapshots.front(), steady_clock::now());
  ASSERT_TRUE(first.has_value());
  try {
    scans.AddSnapshot(first->profile);
    ADD_FAILURE() << "a snapshot handed in twice must be refused";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
    EXPECT_EQ(e.reason(), "SCAN_SEQUENCE_OUT_OF_ORDER");
    EXPECT_THAT(e.what(), HasSubstr("snapshot profile " + std::to_string(snapshots.front())));
  }

  // A snapshot NOT handed in: its pose arrives without a profile and is counted; asking for it
  // once later samples are out says it is not there.
  const Profile forgotten = scanner.Snapshot();
  const std::uint64_t last = ScanThrough(cell, forgotten.sequence + 10);
  RunFor(cell, milliseconds(1500));
  ASSERT_TRUE(WaitForAllEmitted(scans, last));
  try {
    scans.WaitForSequence(forgotten.sequence, steady_clock::now() + seconds(1));
    ADD_FAILURE() << "profile " << forgotten.sequence << " was never handed in";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kNotFound);
    EXPECT_EQ(e.reason(), "SCAN_SAMPLE_NOT_FOUND");
  }

  const std::vector<Received>& received = consumer.Finish();
  EXPECT_EQ(consumer.error(), "");
  ASSERT_EQ(received.size(), last - 1);
  std::uint64_t expected_sequence = 1;
  for (const Received& r : received) {
    if (expected_sequence == forgotten.sequence) ++expected_sequence;
    EXPECT_EQ(r.sequence, expected_sequence++);
    ASSERT_TRUE(r.pose.has_value()) << "profile " << r.sequence;
    EXPECT_EQ(r.pose->sequence, r.sequence);
  }
  const PairedScansStats stats = scans.stats();
  EXPECT_EQ(stats.paired, last - 1);
  EXPECT_EQ(stats.unpaired, 0u);
  EXPECT_EQ(stats.poses_without_profile, 1u);
}

// --- Settings and lifecycle. ---

TEST(PairedScans, InvalidSettingsAreRefusedNamingTheSetting) {
  sim::MockCell cell(Config(1));
  PairedScansSettings settings;
  settings.capacity = 0;
  try {
    PairedScans scans(cell.scanner(), cell.robot(), cell.clock(), settings);
    ADD_FAILURE() << "capacity 0 must be refused";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
    EXPECT_EQ(e.field(), "capacity");
  }
  settings = {};
  settings.pose_timeout = CellDuration::zero();
  EXPECT_THROW(PairedScans(cell.scanner(), cell.robot(), cell.clock(), settings), Error);
}

TEST(PairedScans, UnconfiguredDriversAreCountedNotThrownAndStartStopAreIdempotent) {
  sim::MockCell cell(Config(1));
  PairedScans scans(cell.scanner(), cell.robot(), cell.clock());
  scans.Start();
  scans.Start();
  std::this_thread::sleep_for(milliseconds(20));
  scans.Stop();
  scans.Stop();
  EXPECT_GT(scans.stats().driver_read_errors, 0u);
  EXPECT_EQ(scans.stats().paired, 0u);
  EXPECT_THROW(scans.OpenReader().Read(0, steady_clock::now()), Error);
}

}  // namespace
}  // namespace cellsrv
