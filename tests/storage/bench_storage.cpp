// Saving and loading a 5,000-pose path: our chunked PathRepository against the usual peer
// design, one row per pose (path id, index and 7 REAL columns) inserted with a prepared
// statement in one transaction. Both run in the same process, on file databases on the real
// disk, WAL with synchronous=FULL, so every save pays a real fsync.
//
// Each peer benchmark reports `peer_over_ours`, its mean time over ours (higher is better for
// us), and main prints both ratios at the end. Scratch files go to $CELL_STORAGE_BENCH_DIR or
// the build tree and are removed on exit.

#include <sys/vfs.h>

#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Statement.h>

#include <benchmark/benchmark.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>

#include <fmt/format.h>

#include "cellsrv/storage/database.h"
#include "cellsrv/storage/edge_model_repository.h"
#include "cellsrv/storage/path_repository.h"
#include "storage_test_util.h"

namespace cellsrv::storage {
namespace {

constexpr std::size_t kPoseCount = 5000;
constexpr long kTmpfsMagic = 0x01021994;

using Clock = std::chrono::steady_clock;

std::filesystem::path BenchDir() {
  static const std::filesystem::path dir = [] {
    const char* env = std::getenv("CELL_STORAGE_BENCH_DIR");
    const std::filesystem::path base = env != nullptr ? env : CELL_STORAGE_TEST_TMP_DIR;
    const std::filesystem::path d = base / fmt::format("bench-{}", ::getpid());
    std::filesystem::remove_all(d);
    std::filesystem::create_directories(d);
    return d;
  }();
  return dir;
}

const std::vector<Pose>& BenchPoses() {
  static const std::vector<Pose> poses = testing::CurvePoses(5000, kPoseCount);
  return poses;
}

// Mean seconds per operation of the last run of each of our benchmarks, for the ratios.
double g_ours_save_s = 0.0;
double g_ours_load_s = 0.0;
double g_peer_save_s = 0.0;
double g_peer_load_s = 0.0;

struct Ours {
  std::unique_ptr<Database> db;
  std::unique_ptr<PathRepository> paths;
};

Ours& OurDatabase() {
  static Ours ours = [] {
    Ours o;
    o.db = Database::Open((BenchDir() / "ours.db").string());
    EdgeModelRepository(*o.db).Create(testing::MakeEdgeModel("edge-bench"));
    o.paths = std::make_unique<PathRepository>(*o.db);
    o.paths->Create(testing::MakePath("load-me", "edge-bench"), BenchPoses());
    return o;
  }();
  return ours;
}

SQLite::Database& PeerDatabase() {
  static SQLite::Database db = [] {
    SQLite::Database d((BenchDir() / "peer.db").string(),
                       SQLite::OPEN_READWRITE | SQLite::OPEN_CREATE | SQLite::OPEN_NOMUTEX);
    d.exec("PRAGMA journal_mode = WAL");
    d.exec("PRAGMA synchronous = FULL");
    // The fastest plain layout: clustered on (path_id, pose_index), no separate index.
    d.exec(
        "CREATE TABLE IF NOT EXISTS peer_poses (path_id TEXT NOT NULL, pose_index INTEGER NOT "
        "NULL, x_mm REAL, y_mm REAL, z_mm REAL, qw REAL, qx REAL, qy REAL, qz REAL, "
        "PRIMARY KEY (path_id, pose_index)) WITHOUT ROWID");
    return d;
  }();
  return db;
}

void PeerSave(SQLite::Database& db, const std::string& path_id, const std::vector<Pose>& poses) {
  SQLite::Statement insert(db, "INSERT INTO peer_poses VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)");
  db.exec("BEGIN IMMEDIATE");
  for (std::size_t i = 0; i < poses.size(); ++i) {
    const Pose& p = poses[i];
    insert.bindNoCopy(1, path_id);
    insert.bind(2, static_cast<std::int64_t>(i));
    insert.bind(3, p.position_mm.x());
    insert.bind(4, p.position_mm.y());
    insert.bind(5, p.position_mm.z());
    insert.bind(6, p.orientation.w());
    insert.bind(7, p.orientation.x());
    insert.bind(8, p.orientation.y());
    insert.bind(9, p.orientation.z());
    insert.exec();
    insert.reset();
  }
  db.exec("COMMIT");
}

std::vector<Pose> PeerLoad(SQLite::Database& db, const std::string& path_id) {
  SQLite::Statement select(db,
                           "SELECT x_mm, y_mm, z_mm, qw, qx, qy, qz FROM peer_poses "
                           "WHERE path_id = ? ORDER BY pose_index");
  select.bindNoCopy(1, path_id);
  std::vector<Pose> poses;
  poses.reserve(kPoseCount);
  while (select.executeStep()) {
    Pose& p = poses.emplace_back();
    p.position_mm =
        Eigen::Vector3d(select.getColumn(0).getDouble(), select.getColumn(1).getDouble(),
                        select.getColumn(2).getDouble());
    p.orientation =
        Eigen::Quaterniond(select.getColumn(3).getDouble(), select.getColumn(4).getDouble(),
                           select.getColumn(5).getDouble(), select.getColumn(6).getDouble());
  }
  return poses;
}

double Seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

// Times `body` per iteration (manual time, so the untimed `after` step, which keeps the file at
// a steady size, is not counted) and returns the mean seconds per iteration.
template <typename Body, typename After>
double TimeEachIteration(benchmark::State& state, Body&& body, After&& after) {
  double total = 0.0;
  std::int64_t n = 0;
  for (auto _ : state) {
    const auto start = Clock::now();
    body(n);
    const double elapsed = Seconds(Clock::now() - start);
    state.SetIterationTime(elapsed);
    total += elapsed;
    after(n);
    ++n;
  }
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(kPoseCount));
  return n > 0 ? total / static_cast<double>(n) : 0.0;
}

void SetRatio(benchmark::State& state, double peer_s, double ours_s) {
  if (ours_s > 0.0 && peer_s > 0.0) {
    state.counters["peer_over_ours"] = peer_s / ours_s;
  }
}

void BM_SavePath5000(benchmark::State& state) {
  Ours& ours = OurDatabase();
  const std::vector<Pose>& poses = BenchPoses();
  g_ours_save_s = TimeEachIteration(
      state,
      [&](std::int64_t n) {
        benchmark::DoNotOptimize(
            ours.paths->Create(testing::MakePath(fmt::format("save-{}", n), "edge-bench"), poses));
      },
      [&](std::int64_t n) { ours.paths->Delete(fmt::format("save-{}", n)); });
}

void BM_LoadPath5000(benchmark::State& state) {
  Ours& ours = OurDatabase();
  g_ours_load_s = TimeEachIteration(
      state,
      [&](std::int64_t) {
        std::vector<Pose> poses = ours.paths->LoadPoses("load-me");
        benchmark::DoNotOptimize(poses.data());
        benchmark::ClobberMemory();
      },
      [](std::int64_t) {});
}

void BM_PeerRowPerPose_Save5000(benchmark::State& state) {
  SQLite::Database& db = PeerDatabase();
  const std::vector<Pose>& poses = BenchPoses();
  g_peer_save_s = TimeEachIteration(
      state, [&](std::int64_t n) { PeerSave(db, fmt::format("save-{}", n), poses); },
      [&](std::int64_t n) {
        SQLite::Statement del(db, "DELETE FROM peer_poses WHERE path_id = ?");
        del.bind(1, fmt::format("save-{}", n));
        del.exec();
      });
  SetRatio(state, g_peer_save_s, g_ours_save_s);
}

void BM_PeerRowPerPose_Load5000(benchmark::State& state) {
  SQLite::Database& db = PeerDatabase();
  static const bool saved = [&] {
    PeerSave(db, "load-me", BenchPoses());
    return true;
  }();
  benchmark::DoNotOptimize(saved);
  g_peer_load_s = TimeEachIteration(
      state,
      [&](std::int64_t) {
        std::vector<Pose> poses = PeerLoad(db, "load-me");
        benchmark::DoNotOptimize(poses.data());
        benchmark::ClobberMemory();
      },
      [](std::int64_t) {});
  SetRatio(state, g_peer_load_s, g_ours_load_s);
}

// Ours first: the peer benchmarks read our means for their ratio counters.
BENCHMARK(BM_SavePath5000)->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_LoadPath5000)->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_PeerRowPerPose_Save5000)->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_PeerRowPerPose_Load5000)->UseManualTime()->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace cellsrv::storage

int main(int argc, char** argv) {
  using namespace cellsrv::storage;
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) {
    return 1;
  }
  const std::filesystem::path dir = BenchDir();
  struct statfs fs {};
  const bool tmpfs = ::statfs(dir.c_str(), &fs) == 0 && fs.f_type == kTmpfsMagic;
  benchmark::AddCustomContext("storage_dir", dir.string());
  benchmark::AddCustomContext("storage_dir_is_tmpfs", tmpfs ? "true (fsync is free: figures "
                                                              "are not meaningful)"
                                                            : "false");
  benchmark::AddCustomContext("sqlite", "WAL, synchronous=FULL");
  benchmark::RunSpecifiedBenchmarks();
  if (g_ours_save_s > 0.0 && g_peer_save_s > 0.0) {
    std::fprintf(stderr, "save 5000 poses: ours %.3f ms, peer %.3f ms, peer/ours %.2fx\n",
                 g_ours_save_s * 1e3, g_peer_save_s * 1e3, g_peer_save_s / g_ours_save_s);
  }
  if (g_ours_load_s > 0.0 && g_peer_load_s > 0.0) {
    std::fprintf(stderr, "load 5000 poses: ours %.3f ms, peer %.3f ms, peer/ours %.2fx\n",
                 g_ours_load_s * 1e3, g_peer_load_s * 1e3, g_peer_load_s / g_ours_load_s);
  }
  benchmark::Shutdown();
  std::error_code ignored;
  std::filesystem::remove_all(dir, ignored);
  return 0;
}
