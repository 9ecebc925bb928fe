// Crash safety: a child process saves paths into a file database and is SIGKILLed at a random
// moment, 50 times over the same file. After every kill the file must open (WAL recovery), pass
// PRAGMA integrity_check, and hold only whole paths: every path present has all its poses,
// exactly as saved, and every path the child reported as committed is present.

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <random>
#include <set>
#include <thread>

#include <fmt/format.h>
#include <gtest/gtest.h>

#include "cellsrv/storage/database.h"
#include "cellsrv/storage/edge_model_repository.h"
#include "cellsrv/storage/path_repository.h"
#include "storage_test_util.h"

namespace cellsrv::storage {
namespace {

using testing::BitEqual;
using testing::MakeEdgeModel;
using testing::MakePath;
using testing::RandomUnitQuaternion;
using testing::ScratchDir;

constexpr int kTrials = 50;
constexpr std::uint64_t kKillSeed = 0xC0FFEE2024;  // Chooses the kill moments.
constexpr std::size_t kMaxPoses = 20000;
constexpr int kMaxKillDelayMs = 150;
constexpr std::size_t kPathsKeptAcrossTrials = 3;

// Everything about path k of trial t follows from (t, k): its id, its pose count and its poses.
std::uint64_t ContentSeed(int trial, int k) {
  std::uint64_t z = static_cast<std::uint64_t>(trial) * 1000003u + static_cast<std::uint64_t>(k);
  // splitmix64 finaliser: neighbouring (t, k) give unrelated seeds.
  z += 0x9e3779b97f4a7c15u;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9u;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebu;
  return z ^ (z >> 31);
}

std::string PathId(int trial, int k) { return fmt::format("crash-{}-{}", trial, k); }

std::vector<Pose> ExpectedPoses(int trial, int k) {
  const std::uint64_t seed = ContentSeed(trial, k);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> position(-2000.0, 2000.0);
  std::vector<Pose> poses(1 + seed % kMaxPoses);
  for (Pose& pose : poses) {
    pose.position_mm = Eigen::Vector3d(position(rng), position(rng), position(rng));
    pose.orientation = RandomUnitQuaternion(rng);
  }
  return poses;
}

// The child: opens its own connection (nothing crosses the fork) and saves paths until killed,
// writing each committed k to `report_fd`. Never returns.
[[noreturn]] void SavePathsUntilKilled(const std::string& file, int trial, int report_fd) {
  try {
    auto db = Database::Open(file);
    PathRepository paths(*db);
    for (int k = 0;; ++k) {
      const std::vector<Pose> poses = ExpectedPoses(trial, k);
      paths.Create(MakePath(PathId(trial, k), "edge-crash"), poses);
      if (::write(report_fd, &k, sizeof(k)) != static_cast<ssize_t>(sizeof(k))) {
        ::_exit(4);
      }
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "crash child failed: %s\n", e.what());
    ::_exit(3);
  }
}

std::set<int> ReadReports(int fd) {
  std::set<int> committed;
  int k = 0;
  while (::read(fd, &k, sizeof(k)) == static_cast<ssize_t>(sizeof(k))) {
    committed.insert(k);
  }
  return committed;
}

TEST(StorageCrashTest, KilledWritersLeaveOnlyWholePaths) {
  ScratchDir dir("crash");
  const std::string file = dir.File("cell.db");
  EdgeModelRepository(*Database::Open(file)).Create(MakeEdgeModel("edge-crash"));

  std::mt19937_64 rng(kKillSeed);
  std::uniform_int_distribution<int> kill_delay_ms(0, kMaxKillDelayMs);
  std::size_t total_committed = 0;
  std::size_t total_verified = 0;
  for (int trial = 0; trial < kTrials; ++trial) {
    SCOPED_TRACE(fmt::format("trial {}", trial));
    int report[2];
    ASSERT_EQ(::pipe(report), 0);
    const pid_t child = ::fork();
    ASSERT_GE(child, 0);
    if (child == 0) {
      ::close(report[0]);
      SavePathsUntilKilled(file, trial, report[1]);
    }
    ::close(report[1]);
    std::this_thread::sleep_for(std::chrono::milliseconds(kill_delay_ms(rng)));
    ASSERT_EQ(::kill(child, SIGKILL), 0);
    int status = 0;
    ASSERT_EQ(::waitpid(child, &status, 0), child);
    ASSERT_TRUE(WIFSIGNALED(status))
        << "the child exited on its own with status " << WEXITSTATUS(status);
    const std::set<int> committed = ReadReports(report[0]);
    ::close(report[0]);
    total_committed += committed.size();

    auto db = Database::Open(file);  // Recovers the WAL.
    ASSERT_EQ(db->IntegrityCheck(), "ok");
    PathRepository paths(*db);
    std::vector<Path> present;
    PageRequest request{kMaxPageSize, ""};
    do {
      Page<Path> page = paths.List(request);
      present.insert(present.end(), page.items.begin(), page.items.end());
      request.page_token = page.next_page_token;
    } while (!request.page_token.empty());

    std::set<int> present_this_trial;
    for (const Path& path : present) {
      int path_trial = -1;
      int k = -1;
      ASSERT_EQ(std::sscanf(path.id.c_str(), "crash-%d-%d", &path_trial, &k), 2) << path.id;
      const std::vector<Pose> expected = ExpectedPoses(path_trial, k);
      ASSERT_EQ(path.pose_count, static_cast<std::int64_t>(expected.size())) << path.id;
      const std::vector<Pose> loaded = paths.LoadPoses(path.id);
      ASSERT_EQ(loaded.size(), expected.size()) << path.id;
      for (std::size_t i = 0; i < expected.size(); ++i) {
        ASSERT_TRUE(BitEqual(loaded[i], expected[i])) << path.id << " pose " << i;
      }
      if (path_trial == trial) {
        present_this_trial.insert(k);
      }
      ++total_verified;
    }
    for (int k : committed) {
      EXPECT_TRUE(present_this_trial.count(k)) << PathId(trial, k) << " was committed but is lost";
    }
    // Keep the file from growing without bound, but carry a few paths into the next trial so
    // older committed data is re-checked after the next crash.
    for (std::size_t i = 0; i + kPathsKeptAcrossTrials < present.size(); ++i) {
      paths.Delete(present[i].id);
    }
  }
  // The kills must have landed both before and after commits for the test to mean anything.
  EXPECT_GT(total_committed, static_cast<std::size_t>(kTrials));
  EXPECT_GT(total_verified, static_cast<std::size_t>(kTrials));
  RecordProperty("paths_committed", static_cast<int>(total_committed));
  RecordProperty("paths_verified", static_cast<int>(total_verified));
}

}  // namespace
}  // namespace cellsrv::storage
