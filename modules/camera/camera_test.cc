// Unit tests of Camera / Rig: .cameramodel round trip through libmrcal,
// projection against an independent implementation of the OpenCV8 formula
// (docs/capture-format.md), the projection Jacobian against finite
// differences, unprojection, and the errors for bad files.
#include "camera/camera.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include "util/error.h"
#include "util/testing.h"

namespace suitcap {
namespace {

namespace fs = std::filesystem;
using suitcap::testing::Contains;
using suitcap::testing::ErrorOf;

class CameraTest : public testing::ScratchDirTest {};

// A camera with clearly non-zero distortion of every kind (radial rational,
// tangential) and a non-trivial pose, as a calibration would give.
const std::vector<double> kIntrinsics = {1210.5, 1195.25, 641.3,  478.9,    // fx fy cx cy
                                         -0.21,  0.07,    0.0012, -0.0008,  // k1 k2 p1 p2
                                         0.015,  0.03,    -0.01,  0.004};   // k3 k4 k5 k6
const std::array<double, 6> kRt = {0.12, -0.31, 0.05, 35.0, -12.5, 1480.0};

Camera MakeCamera(const std::string& name = "cam00") {
  return Camera::FromParameters(name, "LENSMODEL_OPENCV8", kIntrinsics, kRt, 1280, 960);
}

// The OpenCV rational model written out (docs/capture-format.md), with its
// own Rodrigues rotation: independent of camera.cc and libmrcal.
Eigen::Vector2d ReferenceProject(const std::vector<double>& k, const std::array<double, 6>& rt,
                                 const Eigen::Vector3d& pw) {
  const Eigen::Vector3d r(rt[0], rt[1], rt[2]);
  const double th = r.norm();
  const Eigen::Vector3d u = r / th;
  Eigen::Matrix3d K;
  K << 0, -u.z(), u.y(), u.z(), 0, -u.x(), -u.y(), u.x(), 0;
  const Eigen::Matrix3d R = Eigen::Matrix3d::Identity() + std::sin(th) * K + (1 - std::cos(th)) * K * K;
  const Eigen::Vector3d p = R * pw + Eigen::Vector3d(rt[3], rt[4], rt[5]);
  const double a = p.x() / p.z(), b = p.y() / p.z(), r2 = a * a + b * b;
  const double fx = k[0], fy = k[1], cx = k[2], cy = k[3];
  const double k1 = k[4], k2 = k[5], p1 = k[6], p2 = k[7], k3 = k[8], k4 = k[9], k5 = k[10], k6 = k[11];
  const double radial =
      (1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2) / (1 + k4 * r2 + k5 * r2 * r2 + k6 * r2 * r2 * r2);
  const double ad = a * radial + 2 * p1 * a * b + p2 * (r2 + 2 * a * a);
  const double bd = b * radial + p1 * (r2 + 2 * b * b) + 2 * p2 * a * b;
  return {fx * ad + cx, fy * bd + cy};
}

// World points in front of the camera, spread over most of the image.
std::vector<Eigen::Vector3d> PointsInView(const Camera& cam, int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> ux(-0.45, 0.45), uz(800, 2500);
  std::vector<Eigen::Vector3d> out;
  for (int i = 0; i < n; ++i) {
    const double z = uz(rng);
    const Eigen::Vector3d pc(ux(rng) * z, ux(rng) * z * 0.75, z);
    out.push_back(cam.rotation().transpose() * (pc - cam.translation()));  // to world
  }
  return out;
}

TEST_F(CameraTest, WriteThenReadGivesTheSameCamera) {
  const Camera cam = MakeCamera();
  const fs::path p = dir() / "rig" / "cam07.cameramodel";
  cam.WriteFile(p);
  ASSERT_TRUE(fs::exists(p));
  const Camera back = Camera::FromFile(p);
  EXPECT_EQ(back.name(), "cam07");  // the file stem
  EXPECT_EQ(back.lensmodel(), "LENSMODEL_OPENCV8");
  EXPECT_EQ(back.width(), 1280);
  EXPECT_EQ(back.height(), 960);
  ASSERT_EQ(back.intrinsics().size(), 12u);
  // mrcal writes full precision: values must come back to the last bit or
  // nearly (relative 1e-15 allows one ulp of decimal conversion).
  for (size_t i = 0; i < 12; ++i) {
    EXPECT_NEAR(back.intrinsics()[i], kIntrinsics[i], 1e-15 * std::max(1.0, std::fabs(kIntrinsics[i]))) << i;
  }
  for (int i = 0; i < 6; ++i)
    EXPECT_NEAR(back.rt_cam_from_world()[i], kRt[i], 1e-15 * std::max(1.0, std::fabs(kRt[i]))) << i;
  // Only the model file in the directory (atomic write left no temporary).
  int files = 0;
  for (const auto& e : fs::directory_iterator(p.parent_path())) files += e.is_regular_file();
  EXPECT_EQ(files, 1);
}

TEST_F(CameraTest, ReadsHandWrittenMrcalText) {
  const fs::path p = WriteText("hand.cameramodel", R"({
    'lensmodel':  'LENSMODEL_OPENCV8',
    # intrinsics are fx,fy,cx,cy,distortion0,distortion1,....
    'intrinsics': [ 1000.0, 1000.0, 639.5, 479.5, 0,0,0,0,0,0,0,0 ],
    'extrinsics': [ 0,0,0, 0,0,0 ],
    'imagersize': [ 1280, 960 ],
}
)");
  const Camera cam = Camera::FromFile(p);
  EXPECT_EQ(cam.name(), "hand");
  EXPECT_EQ(cam.intrinsics()[0], 1000.0);
  EXPECT_EQ(cam.intrinsics()[3], 479.5);
  Eigen::Vector2d q;
  ASSERT_TRUE(cam.Project({100, -50, 1000}, &q));
  // Distortion-free: u = cx + fx x/z exactly, up to double rounding (1e-13 px).
  EXPECT_NEAR(q.x(), 639.5 + 100.0, 1e-9);
  EXPECT_NEAR(q.y(), 479.5 - 50.0, 1e-9);
}

TEST(Camera, ProjectMatchesIndependentOpenCv8Formula) {
  const Camera cam = MakeCamera();
  for (const Eigen::Vector3d& p : PointsInView(cam, 200, 11)) {
    Eigen::Vector2d q;
    ASSERT_TRUE(cam.Project(p, &q));
    const Eigen::Vector2d ref = ReferenceProject(kIntrinsics, kRt, p);
    // 1e-9 px: both are double-precision evaluations of the same formula;
    // differences are rounding (~1e-12 px), a formula error is >> 1e-3 px.
    EXPECT_NEAR(q.x(), ref.x(), 1e-9);
    EXPECT_NEAR(q.y(), ref.y(), 1e-9);
  }
}

TEST(Camera, PoseConventionsAndRotation) {
  const Camera cam = MakeCamera();
  // R is a rotation and agrees with Rodrigues r (angle |r| about r/|r|).
  const Eigen::Vector3d r(kRt[0], kRt[1], kRt[2]);
  const Eigen::Matrix3d R_ref = Eigen::AngleAxisd(r.norm(), r.normalized()).toRotationMatrix();
  // 1e-14: entries of a rotation are O(1); two double evaluations differ by
  // a few ulps (~1e-16), a wrong axis or sign by O(0.1).
  EXPECT_LT((cam.rotation() - R_ref).norm(), 1e-14);
  EXPECT_LT((cam.rotation() * cam.rotation().transpose() - Eigen::Matrix3d::Identity()).norm(), 1e-14);
  EXPECT_EQ(cam.translation(), Eigen::Vector3d(kRt[3], kRt[4], kRt[5]));
  // The centre maps to the camera origin: 1e-9 mm, rounding of |t| = 1.5e3 mm
  // at ~1e-16 relative is ~1e-13 mm.
  EXPECT_LT(cam.CamFromWorld(cam.CenterInWorld()).norm(), 1e-9);
  const Eigen::Vector3d pw(10, 20, 30);
  EXPECT_LT((cam.CamFromWorld(pw) - (R_ref * pw + cam.translation())).norm(), 1e-10);  // same rounding bound
  // A point behind the camera is reported as such.
  Eigen::Vector2d q;
  const Eigen::Vector3d behind =
      cam.rotation().transpose() * (Eigen::Vector3d(0, 0, -500) - cam.translation());
  EXPECT_FALSE(cam.Project(behind, &q));
}

TEST(Camera, ProjectionJacobianMatchesFiniteDifferences) {
  const Camera cam = MakeCamera();
  for (const Eigen::Vector3d& p : PointsInView(cam, 50, 12)) {
    Eigen::Vector2d q;
    Eigen::Matrix<double, 2, 3> J;
    ASSERT_TRUE(cam.Project(p, &q, &J));
    Eigen::Matrix<double, 2, 3> Jfd;
    const double h = 1e-3;  // mm; at ~1 m the pixel is smooth over far more
    for (int k = 0; k < 3; ++k) {
      Eigen::Vector3d dp = Eigen::Vector3d::Zero();
      dp[k] = h;
      Eigen::Vector2d qp, qm;
      ASSERT_TRUE(cam.Project(p + dp, &qp));
      ASSERT_TRUE(cam.Project(p - dp, &qm));
      Jfd.col(k) = (qp - qm) / (2 * h);
    }
    // Central differences: truncation O(h^2 q''') and rounding
    // O(1e-16 * |q| / h) are both ~1e-10 relative to |J| ~ 1 px/mm;
    // 1e-5 of the Jacobian's norm leaves a wide margin, while a wrong chain
    // rule (e.g. dq/dp_cam without R) is off by O(1).
    EXPECT_LT((J - Jfd).norm(), 1e-5 * Jfd.norm()) << "J=\n" << J << "\nJfd=\n" << Jfd;
  }
}

TEST(Camera, UnprojectInvertsProject) {
  const Camera cam = MakeCamera();
  for (const Eigen::Vector3d& p : PointsInView(cam, 100, 13)) {
    Eigen::Vector2d q;
    ASSERT_TRUE(cam.Project(p, &q));
    const Eigen::Vector3d d = cam.Unproject(q);
    EXPECT_NEAR(d.norm(), 1.0, 1e-12);
    const Eigen::Vector3d pc = cam.CamFromWorld(p).normalized();
    // mrcal's unprojection of OPENCV8 is iterative; it converges to ~1e-12
    // rad here. 1e-9 rad is 1e-6 px at f = 1200 px.
    EXPECT_LT(d.cross(pc).norm(), 1e-9);
    EXPECT_GT(d.dot(pc), 0);  // same direction, not just parallel
  }
}

TEST(Camera, FromParametersValidates) {
  std::vector<double> nan_intr = kIntrinsics;
  nan_intr[5] = std::nan("");
  std::string m =
      ErrorOf([&] { Camera::FromParameters("c", "LENSMODEL_OPENCV8", nan_intr, kRt, 1280, 960, "abi"); });
  EXPECT_TRUE(Contains(m, "abi: intrinsics[5]: not a finite number"));
  std::array<double, 6> inf_rt = kRt;
  inf_rt[4] = INFINITY;
  m = ErrorOf([&] { Camera::FromParameters("c", "LENSMODEL_OPENCV8", kIntrinsics, inf_rt, 1280, 960); });
  EXPECT_TRUE(Contains(m, "camera c: extrinsics[4]"));
  m = ErrorOf([&] {
    Camera::FromParameters("c", "LENSMODEL_OPENCV8", {1000, 1000, 640, 480}, kRt, 1280, 960);
  });
  EXPECT_TRUE(Contains(m, "intrinsics: expected 12 values for LENSMODEL_OPENCV8, got 4"));
  m = ErrorOf([&] { Camera::FromParameters("c", "LENSMODEL_BOGUS", kIntrinsics, kRt, 1280, 960); });
  EXPECT_TRUE(Contains(m, "lensmodel: unknown mrcal lens model 'LENSMODEL_BOGUS'"));
  m = ErrorOf([&] { Camera::FromParameters("c", "LENSMODEL_OPENCV8", kIntrinsics, kRt, 0, 960); });
  EXPECT_TRUE(Contains(m, "imagersize"));
  std::vector<double> neg_f = kIntrinsics;
  neg_f[1] = -5;
  m = ErrorOf([&] { Camera::FromParameters("c", "LENSMODEL_OPENCV8", neg_f, kRt, 1280, 960); });
  EXPECT_TRUE(Contains(m, "focal lengths"));
  // A pinhole camera has 4 intrinsics and projects without distortion.
  const Camera pin =
      Camera::FromParameters("p", "LENSMODEL_PINHOLE", {800, 810, 320, 240}, {0, 0, 0, 0, 0, 0}, 640, 480);
  Eigen::Vector2d q;
  ASSERT_TRUE(pin.Project({50, 25, 500}, &q));  // 1e-9 px: rounding only
  EXPECT_NEAR(q.x(), 320 + 800 * 0.1, 1e-9);
  EXPECT_NEAR(q.y(), 240 + 810 * 0.05, 1e-9);
}

std::string ModelText(const std::string& lensmodel, const std::string& intrinsics) {
  return "{\n    'lensmodel':  '" + lensmodel + "',\n    'intrinsics': [ " + intrinsics +
         " ],\n    'extrinsics': [ 0,0,0, 0,0,0 ],\n    'imagersize': [ 1280, 960 ],\n}\n";
}

TEST_F(CameraTest, BadFilesGiveErrorsNamingTheFile) {
  const fs::path nan_file = WriteText(
      "nan.cameramodel", ModelText("LENSMODEL_OPENCV8", "1000.0, 1000.0, nan, 479.5, 0,0,0,0,0,0,0,0"));
  EXPECT_TRUE(Contains(ErrorOf([&] { Camera::FromFile(nan_file); }), nan_file.string()));

  const fs::path count_file =
      WriteText("count.cameramodel", ModelText("LENSMODEL_OPENCV8", "1000.0, 1000.0, 639.5, 479.5, 0,0,0"));
  EXPECT_TRUE(Contains(ErrorOf([&] { Camera::FromFile(count_file); }), count_file.string()));

  const fs::path lens_file =
      WriteText("lens.cameramodel", ModelText("LENSMODEL_NOT_A_MODEL", "1000.0, 1000.0, 639.5, 479.5"));
  EXPECT_TRUE(Contains(ErrorOf([&] { Camera::FromFile(lens_file); }), lens_file.string()));

  const fs::path missing = dir() / "missing.cameramodel";
  const std::string m = ErrorOf([&] { Camera::FromFile(missing); });
  EXPECT_TRUE(Contains(m, missing.string()));
  EXPECT_TRUE(Contains(m, "not found"));

  const fs::path garbage = WriteText("garbage.cameramodel", "this is not a camera model");
  EXPECT_TRUE(Contains(ErrorOf([&] { Camera::FromFile(garbage); }), garbage.string()));
}

TEST_F(CameraTest, RigLoadsModelsSortedByName) {
  const fs::path rig = dir() / "rig";
  for (const char* name : {"cam10", "cam02", "cam00", "cam01"}) {
    MakeCamera(name).WriteFile(rig / (std::string(name) + ".cameramodel"));
  }
  std::ofstream(rig / "notes.txt") << "not a model";
  const Rig r = Rig::FromDirectory(rig);
  ASSERT_EQ(r.size(), 4u);
  EXPECT_EQ(r[0].name(), "cam00");
  EXPECT_EQ(r[1].name(), "cam01");
  EXPECT_EQ(r[2].name(), "cam02");
  EXPECT_EQ(r[3].name(), "cam10");
  EXPECT_EQ(r.IndexOf("cam02"), 2);
  EXPECT_EQ(r.IndexOf("cam99"), -1);
  EXPECT_EQ(r.cameras().size(), 4u);
}

TEST_F(CameraTest, RigErrors) {
  const fs::path empty = dir() / "empty";
  fs::create_directories(empty);
  std::ofstream(empty / "readme.txt") << "no models here";
  std::string m = ErrorOf([&] { Rig::FromDirectory(empty); });
  EXPECT_TRUE(Contains(m, empty.string()));
  EXPECT_TRUE(Contains(m, "no *.cameramodel"));
  const fs::path missing = dir() / "nowhere";
  m = ErrorOf([&] { Rig::FromDirectory(missing); });
  EXPECT_TRUE(Contains(m, missing.string()));
  // One bad model fails the whole rig, naming that file.
  const fs::path rig = dir() / "rig";
  MakeCamera("cam00").WriteFile(rig / "cam00.cameramodel");
  std::ofstream(rig / "cam01.cameramodel") << "{ broken";
  EXPECT_TRUE(Contains(ErrorOf([&] { Rig::FromDirectory(rig); }), (rig / "cam01.cameramodel").string()));
}

}  // namespace
}  // namespace suitcap
