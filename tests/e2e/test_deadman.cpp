// The control lease's deadman with real processes over TCP: a cellctl holding the lease while it
// jogs or runs a MoveTo is killed with SIGKILL at a random moment, 100 times; each time the
// robot must be at rest within the lease timeout plus the stop ramp, measured in cell time from
// the holder's last heartbeat, and the move (if any) must end CANCELLED with reason LEASE_ENDED.
// Also: SIGTERM while a move runs on a paused simulated clock ends the server within its drain.

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <random>
#include <thread>

#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include "cell/v1/cell_service.grpc.pb.h"
#include "cell/v1/operations_service.grpc.pb.h"
#include "cell/v1/robot_service.grpc.pb.h"
#include "cell/v1/sim_service.grpc.pb.h"
#include "google/rpc/error_details.pb.h"

extern char** environ;

namespace {

namespace fs = std::filesystem;
namespace v1 = cell::v1;
using std::chrono::milliseconds;

double Seconds(const google::protobuf::Duration& d) { return d.seconds() + d.nanos() * 1e-9; }

bool AtRest(v1::RobotMode mode) {
  return mode != v1::ROBOT_MODE_MOVING && mode != v1::ROBOT_MODE_JOGGING &&
         mode != v1::ROBOT_MODE_STOPPING;
}

pid_t Spawn(const std::vector<std::string>& args, const fs::path& log) {
  std::vector<std::string> copy = args;
  std::vector<char*> argv;
  for (auto& a : copy) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 1, log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  posix_spawn_file_actions_adddup2(&actions, 1, 2);
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  return rc == 0 ? pid : -1;
}

// A real cell-server on a free port with the default mock cell (real time).
class ServerProcess {
 public:
  explicit ServerProcess(const fs::path& work, std::vector<std::string> extra = {}) : work_(work) {
    fs::create_directories(work_);
    const std::string ready = (work_ / "address").string();
    std::vector<std::string> args = {CELL_SERVER_EXE, "--listen",     "127.0.0.1:0", "--data-dir",
                                     (work_ / "var"), "--ready-file", ready};
    args.insert(args.end(), extra.begin(), extra.end());
    pid_ = Spawn(args, work_ / "server.log");
    for (int i = 0; i < 300 && address_.empty() && pid_ > 0; ++i) {
      std::ifstream file(ready);
      std::getline(file, address_);
      if (address_.empty()) std::this_thread::sleep_for(milliseconds(100));
    }
    channel_ = grpc::CreateChannel(address_, grpc::InsecureChannelCredentials());
  }
  ~ServerProcess() {
    if (pid_ > 0) Terminate();
  }

  /// SIGTERM; returns the exit status and sets `took` to the time to exit.
  int Terminate(std::chrono::steady_clock::duration* took = nullptr) {
    const auto start = std::chrono::steady_clock::now();
    ::kill(pid_, SIGTERM);
    int status = 0;
    ::waitpid(pid_, &status, 0);
    pid_ = -1;
    if (took) *took = std::chrono::steady_clock::now() - start;
    return status;
  }

  const std::string& address() const { return address_; }
  std::shared_ptr<grpc::Channel> channel() const { return channel_; }
  const fs::path& work() const { return work_; }

 private:
  fs::path work_;
  pid_t pid_ = -1;
  std::string address_;
  std::shared_ptr<grpc::Channel> channel_;
};

// Every controller cycle's (cell time, mode), from one StreamRobotState kept open.
class StateRecorder {
 public:
  explicit StateRecorder(const std::shared_ptr<grpc::Channel>& channel)
      : stub_(v1::RobotService::NewStub(channel)) {
    thread_ = std::thread([this] {
      v1::StreamRobotStateRequest request;
      auto stream = stub_->StreamRobotState(&context_, request);
      v1::StreamRobotStateResponse message;
      while (stream->Read(&message)) {
        std::lock_guard lock(mutex_);
        states_.push_back({Seconds(message.state().cell_time()), message.state().mode()});
        gaps_ += message.dropped_cycles();
      }
      stream->Finish();
    });
  }
  ~StateRecorder() {
    context_.TryCancel();
    thread_.join();
  }

  /// The cell time of the first cycle at rest after `after` and after which it stays at rest
  /// for `hold` seconds (or until the last cycle recorded); negative if none.
  double RestAfter(double after, double hold) const {
    std::lock_guard lock(mutex_);
    double rest = -1.0;
    for (const auto& [t, mode] : states_) {
      if (t < after) continue;
      if (!AtRest(mode)) {
        rest = -1.0;
      } else if (rest < 0) {
        rest = t;
      } else if (t - rest >= hold) {
        return rest;
      }
    }
    return rest;
  }
  double latest() const {
    std::lock_guard lock(mutex_);
    return states_.empty() ? 0.0 : states_.back().first;
  }
  std::uint64_t gaps() const {
    std::lock_guard lock(mutex_);
    return gaps_;
  }

 private:
  std::unique_ptr<v1::RobotService::Stub> stub_;
  grpc::ClientContext context_;
  mutable std::mutex mutex_;
  std::vector<std::pair<double, v1::RobotMode>> states_;
  std::uint64_t gaps_ = 0;
  std::thread thread_;
};

class DeadmanTest : public ::testing::Test {
 protected:
  void SetUp() override {
    work_ = fs::temp_directory_path() /
            ("cell-deadman-" + std::to_string(::getpid()) + "-" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(work_);
  }
  void TearDown() override {
    std::error_code ignored;
    if (!HasFailure()) fs::remove_all(work_, ignored);
  }

  static v1::CellState State(const ServerProcess& server) {
    auto stub = v1::CellService::NewStub(server.channel());
    grpc::ClientContext context;
    v1::GetCellStateResponse response;
    stub->GetCellState(&context, {}, &response);
    return response.state();
  }
  static v1::RobotState Robot(const ServerProcess& server) {
    auto stub = v1::RobotService::NewStub(server.channel());
    grpc::ClientContext context;
    v1::GetRobotStateResponse response;
    stub->GetRobotState(&context, {}, &response);
    return response.state();
  }

  fs::path work_;
};

std::string PoseArg(const v1::Pose& p) {
  return std::to_string(p.position().x_mm()) + "," + std::to_string(p.position().y_mm()) + "," +
         std::to_string(p.position().z_mm()) + "," + std::to_string(p.orientation().w()) + "," +
         std::to_string(p.orientation().x()) + "," + std::to_string(p.orientation().y()) + "," +
         std::to_string(p.orientation().z());
}

TEST_F(DeadmanTest, AKilledLeaseHolderStopsTheRobotWithinTheTimeoutPlusTheRamp) {
  ServerProcess server(work_);
  ASSERT_FALSE(server.address().empty()) << "cell-server did not start";
  StateRecorder recorder(server.channel());
  auto robot = v1::RobotService::NewStub(server.channel());
  auto ops = v1::OperationsService::NewStub(server.channel());
  const double timeout_s = 0.2;
  const v1::Pose home = Robot(server).base_tool_pose();
  v1::Pose far = home;
  far.mutable_position()->set_x_mm(home.position().x_mm() + 60.0);

  const auto go_home = [&] {
    const pid_t pid =
        Spawn({CELLCTL_EXE, "--address", server.address(), "--client-name", "home", "robot", "move",
               "--linear", "--speed-mm-per-s", "100", "--pose", PoseArg(home)},
              work_ / "cellctl.log");
    int status = 0;
    ::waitpid(pid, &status, 0);
    return WIFEXITED(status) && WEXITSTATUS(status) == 0;
  };
  // The stop ramp at the trials' speeds, measured the same way: the test stops a jog and a
  // move itself, mid-motion, and times the ramp from the stop to rest.
  double ramp_s = 0.0;
  for (int i = 0; i < 4; ++i) {
    ASSERT_TRUE(go_home());
    const bool jog = i % 2 == 0;
    std::vector<std::string> args = {
        CELLCTL_EXE, "--address", server.address(), "--client-name", "ramp-" + std::to_string(i),
        "robot"};
    if (jog) {
      for (const char* a :
           {"jog", "--frame", "base", "--axis", "x", "--speed", "30", "--duration-s", "1"}) {
        args.push_back(a);
      }
    } else {
      for (const char* a : {"move", "--linear", "--speed-mm-per-s", "30", "--pose"}) {
        args.push_back(a);
      }
      args.push_back(PoseArg(far));
    }
    const pid_t pid = Spawn(args, work_ / "cellctl.log");
    ASSERT_GT(pid, 0);
    std::this_thread::sleep_for(milliseconds(600));
    grpc::ClientContext context;
    v1::StopResponse stopped;
    ASSERT_TRUE(robot->Stop(&context, {}, &stopped).ok());
    const double stop_time = Seconds(stopped.state().cell_time());
    int status = 0;
    ::waitpid(pid, &status, 0);
    std::this_thread::sleep_for(milliseconds(400));
    const double rest = recorder.RestAfter(stop_time, 0.2);
    ASSERT_GT(rest, 0) << "the robot did not come to rest after a stop";
    ramp_s = std::max(ramp_s, rest - stop_time);
  }
  // The deadman's own granularity on top: the watchdog's period (2 ms) and two controller cycles
  // (the stop takes effect on the next cycle, and the rest shows on a cycle).
  const double bound_s = timeout_s + ramp_s + 0.002 + 0.008;

  std::mt19937_64 rng(20261215);
  std::uniform_real_distribution<double> delay_s(0.15, 1.0);
  double worst_s = 0.0;
  int jog_trials = 0;
  int move_trials = 0;
  for (int trial = 0; trial < 100; ++trial) {
    // Every trial starts at home, so each jog and each move lasts longer than the latest kill.
    ASSERT_TRUE(go_home()) << "trial " << trial << ": could not return home (see cellctl.log)";
    const bool jog = trial % 2 == 0;
    const std::string name = "deadman-" + std::to_string(trial);
    std::vector<std::string> args = {CELLCTL_EXE, "--address", server.address(), "--client-name",
                                     name};
    if (jog) {
      for (const char* a : {"robot", "jog", "--frame", "base", "--axis", "x", "--speed"}) {
        args.push_back(a);
      }
      args.push_back(trial % 4 == 0 ? "30" : "-30");
      args.push_back("--duration-s");
      args.push_back("5");
    } else {
      // 60 mm at 30 mm/s: 2 s of motion, longer than the latest kill.
      for (const char* a : {"robot", "move", "--linear", "--speed-mm-per-s", "30", "--pose"}) {
        args.push_back(a);
      }
      args.push_back(PoseArg(far));
    }
    const pid_t pid = Spawn(args, work_ / "cellctl.log");
    ASSERT_GT(pid, 0);
    // Wait until it holds the lease and the robot moves, then kill it at a random moment.
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    bool moving = false;
    while (!moving && std::chrono::steady_clock::now() < give_up) {
      const auto state = State(server);
      moving = state.lease().client_name() == name && !AtRest(Robot(server).mode());
      if (!moving) std::this_thread::sleep_for(milliseconds(5));
    }
    ASSERT_TRUE(moving) << "trial " << trial << ": the client never moved the robot";
    std::this_thread::sleep_for(std::chrono::duration<double>(delay_s(rng)));
    ASSERT_EQ(::kill(pid, SIGKILL), 0);
    int status = 0;
    ::waitpid(pid, &status, 0);

    // The server saw the lease end...
    v1::LeaseEnd end;
    while (std::chrono::steady_clock::now() < give_up + std::chrono::seconds(5)) {
      end = State(server).last_lease_end();
      if (end.client_name() == name) break;
      std::this_thread::sleep_for(milliseconds(5));
    }
    ASSERT_EQ(end.client_name(), name) << "trial " << trial << ": the lease did not end";
    EXPECT_TRUE(end.robot_stopped()) << trial;
    // ...and the robot came to rest within the bound from the last heartbeat.
    const double heartbeat = Seconds(end.last_heartbeat_cell_time());
    double rest = -1.0;
    while (rest < 0 && std::chrono::steady_clock::now() < give_up + std::chrono::seconds(10)) {
      std::this_thread::sleep_for(milliseconds(50));
      rest = recorder.RestAfter(heartbeat, 0.1);
    }
    ASSERT_GT(rest, 0) << "trial " << trial << ": the robot never came to rest";
    const double took = rest - heartbeat;
    worst_s = std::max(worst_s, took);
    EXPECT_LE(took, bound_s) << "trial " << trial << (jog ? " (jog)" : " (move)") << ": at rest "
                             << took << " s after the last heartbeat";
    if (!jog) {
      // The move ended CANCELLED with the reason.
      ASSERT_EQ(end.cancelled_operations_size(), 1) << trial;
      grpc::ClientContext context;
      v1::WaitOperationRequest wait;
      wait.set_name(end.cancelled_operations(0));
      wait.mutable_timeout()->set_seconds(10);
      v1::WaitOperationResponse done;
      ASSERT_TRUE(ops->WaitOperation(&context, wait, &done).ok());
      ASSERT_TRUE(done.operation().has_error()) << trial;
      EXPECT_EQ(done.operation().error().code(), static_cast<int>(grpc::StatusCode::CANCELLED));
      google::rpc::ErrorInfo info;
      ASSERT_EQ(done.operation().error().details_size(), 1);
      done.operation().error().details(0).UnpackTo(&info);
      EXPECT_EQ(info.reason(), "LEASE_ENDED") << trial;
      ++move_trials;
    } else {
      ++jog_trials;
    }
  }
  EXPECT_EQ(recorder.gaps(), 0u);
  RecordProperty("worst_ms", static_cast<int>(worst_s * 1000.0));
  RecordProperty("bound_ms", static_cast<int>(bound_s * 1000.0));
  std::printf(
      "deadman: %d jog and %d move trials, worst %.1f ms from the last heartbeat to rest "
      "(bound %.1f ms = lease timeout %.0f ms + stop ramp %.1f ms + watchdog and two cycles)\n",
      jog_trials, move_trials, worst_s * 1e3, bound_s * 1e3, timeout_s * 1e3, ramp_s * 1e3);
}

TEST_F(DeadmanTest, SigtermWithAMoveOnAPausedClockEndsWithinTheDrain) {
  ServerProcess server(work_, {"--shutdown-drain-ms", "1000"});
  ASSERT_FALSE(server.address().empty()) << "cell-server did not start";
  v1::Pose target = Robot(server).base_tool_pose();
  target.mutable_position()->set_x_mm(target.position().x_mm() + 100.0);
  const pid_t client = Spawn({CELLCTL_EXE, "--address", server.address(), "robot", "move",
                              "--linear", "--speed-mm-per-s", "10", "--pose", PoseArg(target)},
                             work_ / "cellctl.log");
  ASSERT_GT(client, 0);
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (State(server).motion_operation().empty() && std::chrono::steady_clock::now() < give_up) {
    std::this_thread::sleep_for(milliseconds(10));
  }
  ASSERT_FALSE(State(server).motion_operation().empty()) << "the move did not start";
  {
    auto sim = v1::SimService::NewStub(server.channel());
    grpc::ClientContext context;
    v1::SetSimClockRequest pause;
    pause.set_real_time_factor(0.0);
    v1::SetSimClockResponse paused;
    ASSERT_TRUE(sim->SetSimClock(&context, pause, &paused).ok());
  }
  std::chrono::steady_clock::duration took{};
  const int status = server.Terminate(&took);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "exit status " << status;
  EXPECT_LT(took, std::chrono::milliseconds(2000)) << "the server outlived its 1 s drain";
  int client_status = 0;
  ::waitpid(client, &client_status, 0);
}

}  // namespace
