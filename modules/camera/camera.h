// A calibrated camera read from an mrcal .cameramodel file.
//
// Conventions (docs/conventions.md):
//   * Pixel coordinates: (0,0) is the centre of the top-left pixel, x right,
//     y down (mrcal's and OpenCV cornerSubPix's convention).
//   * World units are millimetres.
//   * `rt_cam_from_world` is mrcal's `rt_cam_ref` (the .cameramodel
//     'extrinsics'): a Rodrigues rotation r and translation t (mm) with
//     point_in_cam = R(r) * point_in_world + t.
//   * Any mrcal lens model is supported; projection goes through libmrcal so
//     the pipeline projects exactly as mrcal's tools do.
#pragma once

#include <Eigen/Core>
#include <array>
#include <filesystem>
#include <string>
#include <vector>

namespace suitcap {

class Camera {
 public:
  // Reads `path` with libmrcal. The camera's name is the file stem
  // ("cam03.cameramodel" -> "cam03"). Throws Error naming the file and field
  // for an unreadable file, a NaN/inf parameter or a non-positive image size.
  static Camera FromFile(const std::filesystem::path& path);

  // Builds a camera from its parameters (as the plugin ABI carries them).
  // `lensmodel` is an mrcal name such as "LENSMODEL_OPENCV8". Validates like
  // FromFile; `source` names where the values came from in error messages.
  static Camera FromParameters(std::string name, const std::string& lensmodel, std::vector<double> intrinsics,
                               const std::array<double, 6>& rt_cam_from_world, int width, int height,
                               const std::string& source = "");

  // Writes an mrcal .cameramodel file (atomically, through libmrcal).
  void WriteFile(const std::filesystem::path& path) const;

  const std::string& name() const { return name_; }
  const std::string& lensmodel() const { return lensmodel_; }
  const std::vector<double>& intrinsics() const { return intrinsics_; }
  const std::array<double, 6>& rt_cam_from_world() const { return rt_; }
  int width() const { return width_; }
  int height() const { return height_; }

  // Camera-frame point of a world point (mm).
  Eigen::Vector3d CamFromWorld(const Eigen::Vector3d& point_in_world) const;
  // Camera centre in world coordinates (mm).
  Eigen::Vector3d CenterInWorld() const;
  // 3x3 rotation R of cam_from_world.
  const Eigen::Matrix3d& rotation() const { return R_; }
  const Eigen::Vector3d& translation() const { return t_; }

  // Projects a world point to pixels. If dq_dp is given, also returns the
  // 2x3 Jacobian of the pixel w.r.t. the *world* point.
  // Returns false if the point is behind the camera (z <= 0).
  bool Project(const Eigen::Vector3d& point_in_world, Eigen::Vector2d* q,
               Eigen::Matrix<double, 2, 3>* dq_dp = nullptr) const;

  // Unprojects a pixel to a unit direction in the camera frame
  // (the inverse of Project, up to scale). Throws if mrcal fails.
  Eigen::Vector3d Unproject(const Eigen::Vector2d& q) const;

 private:
  Camera() = default;
  void Init();  // validates, builds R_, t_, the mrcal lens model

  std::string name_;
  std::string lensmodel_;
  std::vector<double> intrinsics_;
  std::array<double, 6> rt_{};
  int width_ = 0;
  int height_ = 0;
  Eigen::Matrix3d R_ = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t_ = Eigen::Vector3d::Zero();
  // mrcal_lensmodel_t stored opaquely (it is a small POD struct).
  alignas(8) unsigned char lensmodel_storage_[64] = {};
};

// All cameras of a capture rig, in a fixed order (sorted by name).
class Rig {
 public:
  Rig() = default;
  explicit Rig(std::vector<Camera> cameras);

  // Loads every "*.cameramodel" in `dir`, sorted by file name. Throws Error if
  // the directory is missing or holds no camera model.
  static Rig FromDirectory(const std::filesystem::path& dir);

  size_t size() const { return cameras_.size(); }
  const Camera& operator[](size_t i) const { return cameras_[i]; }
  const std::vector<Camera>& cameras() const { return cameras_; }
  // Index of the camera called `name`, or -1.
  int IndexOf(const std::string& name) const;

 private:
  std::vector<Camera> cameras_;
};

}  // namespace suitcap
