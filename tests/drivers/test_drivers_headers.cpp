// The hardware vocabulary of drivers/include on its own: every public header builds with what
// cellsrv_drivers carries (this test links nothing else), and the one definition of the angle
// units converts exactly.

#include <cmath>

#include <gtest/gtest.h>

#include "cellsrv/drivers/camera.h"
#include "cellsrv/drivers/cell_time.h"
#include "cellsrv/drivers/clock.h"
#include "cellsrv/drivers/driver.h"
#include "cellsrv/drivers/errors.h"
#include "cellsrv/drivers/pose.h"
#include "cellsrv/drivers/profile_scanner.h"
#include "cellsrv/drivers/robot.h"
#include "cellsrv/drivers/robot_types.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv {
namespace {

TEST(DriversUnitsTest, AngleConversionsAreExactWhereDegreesAreRepresentable) {
  static_assert(kPi == 3.14159265358979323846);
  static_assert(DegToRad(180.0) == kPi);
  static_assert(DegToRad(90.0) == kPi / 2.0);
  EXPECT_EQ(RadToDeg(kPi), 180.0);
  EXPECT_EQ(kRadPerDeg * kDegPerRad, 1.0);
  // A configuration reader multiplies by kRadPerDeg; a default written with DegToRad matches it.
  for (const double deg : {0.5, 1.0, 4.9, 30.0, 80.0, 600.0}) {
    EXPECT_EQ(DegToRad(deg), deg * kRadPerDeg) << deg;
    EXPECT_NEAR(RadToDeg(DegToRad(deg)), deg, 1e-12 * deg) << deg;
  }
}

TEST(DriversHeadersTest, TheVocabularyIsUsableWithCellsrvDriversAlone) {
  // camera.h brings cv::Mat through cellsrv_drivers' own link to opencv_core.
  CameraFrame frame;
  EXPECT_TRUE(frame.image.empty());
  EXPECT_EQ(LifecycleName(Lifecycle::kActive), "ACTIVE");
  EXPECT_EQ(ReasonName(DriverErrorReason::kOutOfReach), "OUT_OF_REACH");
  EXPECT_EQ(MotionStatusName(MotionStatus::kCompleted), "COMPLETED");
  const Pose pose{Eigen::Vector3d(1.0, 2.0, 3.0), Eigen::Quaterniond::Identity()};
  EXPECT_EQ(Pose::FromIsometry(pose.ToIsometry()), pose);
  EXPECT_EQ(ToSeconds(SecondsToDuration(0.004)), 0.004);
}

}  // namespace
}  // namespace cellsrv
