// Paths: bit-exact pose round trip, range loads, validation, summary columns and SQL access.

#include <cmath>
#include <limits>
#include <random>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "cellsrv/storage/database.h"
#include "cellsrv/storage/edge_model_repository.h"
#include "cellsrv/storage/errors.h"
#include "cellsrv/storage/path_repository.h"
#include "storage_test_util.h"

namespace cellsrv::storage {
namespace {

using testing::BitEqual;
using testing::CurvePoses;
using ::testing::ElementsAre;
using ::testing::HasSubstr;
using testing::MakeEdgeModel;
using testing::MakePath;
using testing::RandomUnitQuaternion;
using testing::ScratchDir;

// Positions that stress the encoding: signed zeros, subnormals, the extremes of the range and
// random magnitudes over the whole exponent range; quaternions that are exactly unit but have
// -0.0 and tiny components.
std::vector<Pose> AdversarialPoses(std::uint64_t seed, std::size_t count) {
  std::mt19937_64 rng(seed);
  const double specials[] = {0.0,
                             -0.0,
                             std::numeric_limits<double>::denorm_min(),
                             -std::numeric_limits<double>::denorm_min(),
                             std::numeric_limits<double>::min(),
                             std::numeric_limits<double>::max(),
                             -std::numeric_limits<double>::max(),
                             1e-300,
                             -1e300,
                             0.1,
                             1.0 / 3.0};
  std::uniform_int_distribution<int> pick(0, 3);
  std::uniform_int_distribution<std::size_t> special(0, std::size(specials) - 1);
  std::uniform_int_distribution<int> exponent(-1070, 1020);
  std::uniform_real_distribution<double> mantissa(-2.0, 2.0);
  auto coordinate = [&]() {
    return pick(rng) == 0 ? specials[special(rng)] : std::ldexp(mantissa(rng), exponent(rng));
  };
  std::vector<Pose> poses(count);
  for (std::size_t i = 0; i < count; ++i) {
    poses[i].position_mm = Eigen::Vector3d(coordinate(), coordinate(), coordinate());
    switch (i % 4) {
      case 0:
        poses[i].orientation = Eigen::Quaterniond(1.0, -0.0, 0.0, -0.0);
        break;
      case 1:  // Exactly unit: the tiny component vanishes in the norm.
        poses[i].orientation = Eigen::Quaterniond(-0.0, 1.0, 1e-300, -5e-324);
        break;
      default:
        poses[i].orientation = RandomUnitQuaternion(rng);
    }
  }
  return poses;
}

class StoragePathsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    db_ = Database::Open(dir_.File("cell.db"));
    EdgeModelRepository(*db_).Create(MakeEdgeModel("edge-1"));
    paths_ = std::make_unique<PathRepository>(*db_);
  }

  ScratchDir dir_{"paths"};
  std::unique_ptr<Database> db_;
  std::unique_ptr<PathRepository> paths_;
};

TEST_F(StoragePathsTest, TenThousandPosesRoundTripBitExactly) {
  const std::vector<Pose> poses = AdversarialPoses(20240611, 10000);
  const Path created = paths_->Create(MakePath("seam-1", "edge-1"), poses);
  EXPECT_EQ(created.pose_count, 10000);
  EXPECT_FALSE(std::isnan(created.length_mm));  // Overflowing steps add up to +inf, not NaN.

  // Through a fresh connection, so nothing comes from a cache.
  db_.reset();
  auto db = Database::Open(dir_.File("cell.db"));
  PathRepository paths(*db);
  const std::vector<Pose> loaded = paths.LoadPoses("seam-1");
  ASSERT_EQ(loaded.size(), poses.size());
  for (std::size_t i = 0; i < poses.size(); ++i) {
    ASSERT_TRUE(BitEqual(loaded[i], poses[i])) << "pose " << i;
  }
  EXPECT_EQ(std::signbit(loaded[0].orientation.x()), true);  // -0.0 stayed negative.
  EXPECT_EQ(paths.Get("seam-1").pose_count, 10000);
}

TEST_F(StoragePathsTest, RangeLoadsReturnExactlyTheAskedPoses) {
  const std::vector<Pose> poses = CurvePoses(7, 2000);
  paths_->Create(MakePath("seam-1", "edge-1"), poses);
  struct Range {
    std::int64_t first, count;
  };
  const std::int64_t chunk = PathRepository::kPosesPerChunk;
  for (const Range r :
       {Range{0, 1}, Range{0, chunk}, Range{chunk - 1, 2}, Range{chunk, chunk}, Range{100, 1500},
        Range{1999, 1}, Range{0, 2000}, Range{2000, 0}, Range{37, 0}}) {
    const std::vector<Pose> loaded = paths_->LoadPoses("seam-1", r.first, r.count);
    ASSERT_EQ(static_cast<std::int64_t>(loaded.size()), r.count);
    for (std::int64_t i = 0; i < r.count; ++i) {
      ASSERT_TRUE(BitEqual(loaded[static_cast<std::size_t>(i)],
                           poses[static_cast<std::size_t>(r.first + i)]))
          << "range [" << r.first << ", +" << r.count << ") pose " << i;
    }
  }
}

TEST_F(StoragePathsTest, RangeLoadChecksItsBounds) {
  paths_->Create(MakePath("seam-1", "edge-1"), CurvePoses(8, 100));
  try {
    paths_->LoadPoses("seam-1", 90, 20);
    FAIL() << "expected InvalidArgumentError";
  } catch (const InvalidArgumentError& e) {
    EXPECT_EQ(e.field(), "count");
    EXPECT_THAT(e.what(), HasSubstr("poses [90, 110) are out of range: paths/seam-1 has 100"));
  }
  try {
    paths_->LoadPoses("seam-1", 101, 0);
    FAIL() << "expected InvalidArgumentError";
  } catch (const InvalidArgumentError& e) {
    EXPECT_EQ(e.field(), "first_index");
  }
  try {
    paths_->LoadPoses("seam-1", -1, 5);
    FAIL() << "expected InvalidArgumentError";
  } catch (const InvalidArgumentError& e) {
    EXPECT_EQ(e.field(), "first_index");
    EXPECT_THAT(e.what(), HasSubstr("first_index must be >= 0, got -1"));
  }
  try {
    paths_->LoadPoses("seam-1", 0, -5);
    FAIL() << "expected InvalidArgumentError";
  } catch (const InvalidArgumentError& e) {
    EXPECT_EQ(e.field(), "count");
  }
  EXPECT_THROW(paths_->LoadPoses("seam-9", 0, 1), NotFoundError);
  EXPECT_THROW(paths_->LoadPoses("seam-9"), NotFoundError);
}

TEST_F(StoragePathsTest, SummaryColumnsDescribeThePoses) {
  std::vector<Pose> poses(3);
  poses[0].position_mm = Eigen::Vector3d(0, 0, 0);
  poses[1].position_mm = Eigen::Vector3d(3, 4, 0);
  poses[2].position_mm = Eigen::Vector3d(3, 4, -12);
  Path path = MakePath("seam-1", "edge-1", PathKind::kCoarse, 77);
  const Path created = paths_->Create(path, poses);
  EXPECT_EQ(created.pose_count, 3);
  EXPECT_EQ(created.length_mm, 17.0);
  EXPECT_EQ(created.bounding_box.min_mm, Eigen::Vector3d(0, 0, -12));
  EXPECT_EQ(created.bounding_box.max_mm, Eigen::Vector3d(3, 4, 0));
  const Path got = paths_->Get("seam-1");
  EXPECT_EQ(got.kind, PathKind::kCoarse);
  EXPECT_EQ(got.edge_model_id, "edge-1");
  EXPECT_EQ(got.reference_part_id, "");
  EXPECT_EQ(got.create_time_us, 77);
  EXPECT_EQ(got.length_mm, 17.0);
  EXPECT_EQ(got.bounding_box.min_mm, created.bounding_box.min_mm);
  EXPECT_EQ(got.bounding_box.max_mm, created.bounding_box.max_mm);

  // What a user would ask in SQL, without decoding a pose.
  const QueryResult result =
      db_->Query("SELECT id, length_mm FROM paths WHERE kind = 'coarse' AND bbox_min_z_mm < -10");
  ASSERT_EQ(result.rows.size(), 1u);
  EXPECT_EQ(std::get<double>(result.rows[0][1]), 17.0);
}

TEST_F(StoragePathsTest, IndividualPosesAreQueryableInSql) {
  const std::vector<Pose> poses = CurvePoses(9, 1200);  // Three chunks.
  paths_->Create(MakePath("seam-1", "edge-1"), poses);
  paths_->Create(MakePath("seam-2", "edge-1"), CurvePoses(10, 5));

  const QueryResult all = db_->Query(
      "SELECT pose_index, x_mm, y_mm, z_mm, qw, qx, qy, qz FROM path_poses "
      "WHERE path_id = 'seam-1' ORDER BY pose_index");
  EXPECT_THAT(all.columns,
              ElementsAre("pose_index", "x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz"));
  ASSERT_EQ(all.rows.size(), poses.size());
  for (std::size_t i = 0; i < poses.size(); ++i) {
    const auto& row = all.rows[i];
    ASSERT_EQ(std::get<std::int64_t>(row[0]), static_cast<std::int64_t>(i));
    ASSERT_EQ(std::get<double>(row[1]), poses[i].position_mm.x());
    ASSERT_EQ(std::get<double>(row[3]), poses[i].position_mm.z());
    ASSERT_EQ(std::get<double>(row[4]), poses[i].orientation.w());
    ASSERT_EQ(std::get<double>(row[7]), poses[i].orientation.z());
  }

  const QueryResult counts = db_->Query(
      "SELECT path_id, count(*), max(y_mm) FROM path_poses GROUP BY path_id ORDER BY path_id");
  ASSERT_EQ(counts.rows.size(), 2u);
  EXPECT_EQ(std::get<std::int64_t>(counts.rows[0][1]), 1200);
  EXPECT_EQ(std::get<std::int64_t>(counts.rows[1][1]), 5);

  // The functions directly on a chunk.
  const QueryResult one = db_->Query(
      "SELECT pose_y(data, 3) FROM path_pose_chunks WHERE path_id = 'seam-1' AND chunk_index = 2");
  EXPECT_EQ(std::get<double>(one.rows.at(0).at(0)), poses[2 * 512 + 3].position_mm.y());
  try {
    db_->Query("SELECT pose_x(data, 600) FROM path_pose_chunks WHERE path_id = 'seam-1'");
    FAIL() << "expected an SQL error";
  } catch (const DatabaseError& e) {
    EXPECT_THAT(e.what(), HasSubstr("record index out of range"));
  }
  EXPECT_TRUE(std::holds_alternative<std::monostate>(
      db_->Query("SELECT pose_x(NULL, 0)").rows.at(0).at(0)));
}

TEST_F(StoragePathsTest, InvalidPosesAreRefusedBeforeAnythingIsWritten) {
  std::vector<Pose> poses = CurvePoses(11, 600);
  poses[517].position_mm.z() = std::numeric_limits<double>::quiet_NaN();
  try {
    paths_->Create(MakePath("seam-1", "edge-1"), poses);
    FAIL() << "expected InvalidArgumentError";
  } catch (const InvalidArgumentError& e) {
    EXPECT_EQ(e.field(), "poses[517]");
    EXPECT_THAT(e.what(), HasSubstr("poses[517] has a non-finite component"));
    EXPECT_THAT(e.what(), HasSubstr("nan"));
  }
  poses[517] = CurvePoses(11, 600)[517];
  poses[3].orientation = Eigen::Quaterniond(1.0, 1e-6, 0.0, 0.0);  // Norm 1 + 5e-13: fine.
  poses[4].orientation = Eigen::Quaterniond(1.0, 1e-4, 0.0, 0.0);  // Norm 1 + 5e-9: refused.
  try {
    paths_->Create(MakePath("seam-1", "edge-1"), poses);
    FAIL() << "expected InvalidArgumentError";
  } catch (const InvalidArgumentError& e) {
    EXPECT_EQ(e.field(), "poses[4]");
    EXPECT_THAT(e.what(), HasSubstr("not within 1e-09 of 1"));
  }
  poses[1].orientation.w() = std::numeric_limits<double>::infinity();
  try {
    paths_->Create(MakePath("seam-1", "edge-1"), poses);
    FAIL() << "expected InvalidArgumentError";
  } catch (const InvalidArgumentError& e) {
    EXPECT_EQ(e.field(), "poses[1]");
  }
  try {
    paths_->Create(MakePath("seam-1", "edge-1"), {});
    FAIL() << "expected InvalidArgumentError";
  } catch (const InvalidArgumentError& e) {
    EXPECT_EQ(e.field(), "poses");
    EXPECT_THAT(e.what(), HasSubstr("at least one pose"));
  }
  EXPECT_THROW(paths_->Get("seam-1"), NotFoundError);
  EXPECT_TRUE(db_->Query("SELECT 1 FROM path_pose_chunks").rows.empty());
}

TEST_F(StoragePathsTest, CreateChecksReferencesAndDuplicates) {
  const std::vector<Pose> poses = CurvePoses(12, 10);
  try {
    paths_->Create(MakePath("seam-1", "edge-9"), poses);
    FAIL() << "expected NotFoundError";
  } catch (const NotFoundError& e) {
    EXPECT_EQ(e.resource_name(), "edgeModels/edge-9");
    EXPECT_THAT(e.what(), HasSubstr("edgeModels/edge-9 not found (edge_model_id of paths/seam-1)"));
  }
  Path with_part = MakePath("seam-1", "edge-1");
  with_part.reference_part_id = "bracket";
  EXPECT_THROW(paths_->Create(with_part, poses), NotFoundError);
  Path with_calibration = MakePath("seam-1", "edge-1");
  with_calibration.calibration_ids = {"laser-1"};
  try {
    paths_->Create(with_calibration, poses);
    FAIL() << "expected NotFoundError";
  } catch (const NotFoundError& e) {
    EXPECT_THAT(e.what(), HasSubstr("calibrations/laser-1 not found (calibration_ids[0] of "
                                    "paths/seam-1)"));
  }
  Path bad = MakePath("seam-1", "Edge 1");
  try {
    paths_->Create(bad, poses);
    FAIL() << "expected InvalidArgumentError";
  } catch (const InvalidArgumentError& e) {
    EXPECT_EQ(e.field(), "edge_model_id");
  }
  paths_->Create(MakePath("seam-1", "edge-1"), poses);
  try {
    paths_->Create(MakePath("seam-1", "edge-1"), poses);
    FAIL() << "expected AlreadyExistsError";
  } catch (const AlreadyExistsError& e) {
    EXPECT_EQ(e.resource_name(), "paths/seam-1");
    EXPECT_THAT(e.what(), HasSubstr("paths/seam-1 already exists"));
  }
}

TEST_F(StoragePathsTest, ListPagesByKindAndDeleteRemovesThePoses) {
  paths_->Create(MakePath("c-1", "edge-1", PathKind::kCoarse, 1), CurvePoses(1, 5));
  paths_->Create(MakePath("f-1", "edge-1", PathKind::kFine, 2), CurvePoses(2, 600));
  paths_->Create(MakePath("f-2", "edge-1", PathKind::kFine, 3), CurvePoses(3, 5));
  const Page<Path> fine = paths_->List({1, ""}, PathKind::kFine);
  ASSERT_EQ(fine.items.size(), 1u);
  EXPECT_EQ(fine.items[0].id, "f-1");
  EXPECT_EQ(fine.items[0].pose_count, 600);
  const Page<Path> fine2 = paths_->List({1, fine.next_page_token}, PathKind::kFine);
  ASSERT_EQ(fine2.items.size(), 1u);
  EXPECT_EQ(fine2.items[0].id, "f-2");
  EXPECT_TRUE(fine2.next_page_token.empty());
  EXPECT_EQ(paths_->List({}).items.size(), 3u);

  paths_->Delete("f-1");
  EXPECT_THROW(paths_->Get("f-1"), NotFoundError);
  EXPECT_TRUE(db_->Query("SELECT 1 FROM path_pose_chunks WHERE path_id = 'f-1'").rows.empty());
  try {
    paths_->Delete("f-1");
    FAIL() << "expected NotFoundError";
  } catch (const NotFoundError& e) {
    EXPECT_THAT(e.what(), HasSubstr("paths/f-1 not found"));
  }
  EXPECT_EQ(db_->IntegrityCheck(), "ok");
}

TEST(StoragePathsMemoryTest, InMemoryDatabaseStoresPaths) {
  auto db = Database::Open(":memory:");
  EdgeModelRepository(*db).Create(MakeEdgeModel("edge-1"));
  PathRepository paths(*db);
  const std::vector<Pose> poses = CurvePoses(13, 1000);
  paths.Create(MakePath("seam-1", "edge-1"), poses);
  EXPECT_EQ(paths.LoadPoses("seam-1"), poses);
}

}  // namespace
}  // namespace cellsrv::storage
