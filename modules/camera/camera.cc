#include "camera/camera.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstring>

#include "util/atomic_file.h"
#include "util/error.h"

extern "C" {
#include <mrcal/mrcal.h>
}

namespace suitcap {
namespace {

static_assert(sizeof(mrcal_lensmodel_t) <= 64, "lens model storage too small");

const mrcal_lensmodel_t& Lens(const unsigned char* storage) {
  return *reinterpret_cast<const mrcal_lensmodel_t*>(storage);
}

Eigen::Matrix3d RotationFromRodrigues(const double r[3]) {
  const Eigen::Vector3d v(r[0], r[1], r[2]);
  const double angle = v.norm();
  if (angle < 1e-15) return Eigen::Matrix3d::Identity();
  return Eigen::AngleAxisd(angle, v / angle).toRotationMatrix();
}

}  // namespace

Camera Camera::FromFile(const std::filesystem::path& path) {
  if (!std::filesystem::exists(path)) {
    ThrowInputError(path.string(), "", "camera model file not found");
  }
  // Read through our own ReadFile so a directory or unreadable file gets a
  // clear message, then let libmrcal parse.
  const std::string text = ReadFile(path);
  mrcal_cameramodel_t* model = mrcal_read_cameramodel_string(text.c_str(), static_cast<int>(text.size()));
  if (model == nullptr) {
    ThrowInputError(path.string(), "",
                    "not a valid mrcal .cameramodel (libmrcal could not parse "
                    "it; see mrcal's error above)");
  }
  const int n = mrcal_lensmodel_num_params(&model->lensmodel);
  char name_buf[256] = {};
  if (!mrcal_lensmodel_name(name_buf, sizeof(name_buf), &model->lensmodel)) {
    mrcal_free_cameramodel(&model);
    ThrowInputError(path.string(), "lensmodel", "unsupported lens model");
  }
  std::vector<double> intrinsics(model->intrinsics, model->intrinsics + n);
  std::array<double, 6> rt;
  std::copy(model->rt_cam_ref, model->rt_cam_ref + 6, rt.begin());
  const int w = static_cast<int>(model->imagersize[0]);
  const int h = static_cast<int>(model->imagersize[1]);
  mrcal_free_cameramodel(&model);
  return FromParameters(path.stem().string(), name_buf, std::move(intrinsics), rt, w, h, path.string());
}

Camera Camera::FromParameters(std::string name, const std::string& lensmodel, std::vector<double> intrinsics,
                              const std::array<double, 6>& rt, int width, int height,
                              const std::string& source) {
  Camera cam;
  cam.name_ = std::move(name);
  cam.lensmodel_ = lensmodel;
  cam.intrinsics_ = std::move(intrinsics);
  cam.rt_ = rt;
  cam.width_ = width;
  cam.height_ = height;
  const std::string where = source.empty() ? "camera " + cam.name_ : source;

  mrcal_lensmodel_t lens;
  std::memset(&lens, 0, sizeof(lens));
  if (!mrcal_lensmodel_from_name(&lens, lensmodel.c_str())) {
    ThrowInputError(where, "lensmodel", "unknown mrcal lens model '" + lensmodel + "'");
  }
  const int n = mrcal_lensmodel_num_params(&lens);
  if (static_cast<int>(cam.intrinsics_.size()) != n) {
    ThrowInputError(where, "intrinsics",
                    "expected " + std::to_string(n) + " values for " + lensmodel + ", got " +
                        std::to_string(cam.intrinsics_.size()));
  }
  for (size_t i = 0; i < cam.intrinsics_.size(); ++i) {
    if (!std::isfinite(cam.intrinsics_[i])) {
      ThrowInputError(where, "intrinsics[" + std::to_string(i) + "]", "not a finite number");
    }
  }
  for (int i = 0; i < 6; ++i) {
    if (!std::isfinite(rt[i])) {
      ThrowInputError(where, "extrinsics[" + std::to_string(i) + "]", "not a finite number");
    }
  }
  if (width <= 0 || height <= 0) {
    ThrowInputError(where, "imagersize", "width and height must be positive");
  }
  if (cam.intrinsics_.size() >= 2 && (cam.intrinsics_[0] <= 0 || cam.intrinsics_[1] <= 0)) {
    ThrowInputError(where, "intrinsics", "focal lengths fx, fy must be positive");
  }
  std::memcpy(cam.lensmodel_storage_, &lens, sizeof(lens));
  cam.R_ = RotationFromRodrigues(rt.data());
  cam.t_ = Eigen::Vector3d(rt[3], rt[4], rt[5]);
  return cam;
}

void Camera::WriteFile(const std::filesystem::path& path) const {
  const size_t bytes = sizeof(mrcal_cameramodel_t) + intrinsics_.size() * sizeof(double);
  std::vector<unsigned char> buf(bytes, 0);
  auto* model = reinterpret_cast<mrcal_cameramodel_t*>(buf.data());
  std::copy(rt_.begin(), rt_.end(), model->rt_cam_ref);
  model->imagersize[0] = static_cast<unsigned>(width_);
  model->imagersize[1] = static_cast<unsigned>(height_);
  std::memcpy(&model->lensmodel, lensmodel_storage_, sizeof(mrcal_lensmodel_t));
  std::copy(intrinsics_.begin(), intrinsics_.end(), model->intrinsics);
  WriteFileAtomicWith(path, [&](const std::filesystem::path& tmp) {
    if (!mrcal_write_cameramodel_file(tmp.c_str(), model)) {
      ThrowInputError(path.string(), "", "libmrcal could not write the camera model");
    }
  });
}

Eigen::Vector3d Camera::CamFromWorld(const Eigen::Vector3d& p) const { return R_ * p + t_; }

Eigen::Vector3d Camera::CenterInWorld() const { return -R_.transpose() * t_; }

bool Camera::Project(const Eigen::Vector3d& point_in_world, Eigen::Vector2d* q,
                     Eigen::Matrix<double, 2, 3>* dq_dp) const {
  const Eigen::Vector3d pc = CamFromWorld(point_in_world);
  mrcal_point3_t p;
  p.x = pc.x();
  p.y = pc.y();
  p.z = pc.z();
  mrcal_point2_t out;
  mrcal_point3_t grad[2];
  if (!mrcal_project(&out, dq_dp ? grad : nullptr, nullptr, &p, 1, &Lens(lensmodel_storage_),
                     intrinsics_.data())) {
    return false;
  }
  (*q) << out.x, out.y;
  if (dq_dp) {
    Eigen::Matrix<double, 2, 3> d_cam;
    d_cam << grad[0].x, grad[0].y, grad[0].z, grad[1].x, grad[1].y, grad[1].z;
    *dq_dp = d_cam * R_;
  }
  return pc.z() > 0;
}

Eigen::Vector3d Camera::Unproject(const Eigen::Vector2d& q) const {
  mrcal_point2_t in;
  in.x = q.x();
  in.y = q.y();
  mrcal_point3_t v;
  if (!mrcal_unproject(&v, &in, 1, &Lens(lensmodel_storage_), intrinsics_.data())) {
    throw Error("camera " + name_ + ": mrcal_unproject failed");
  }
  Eigen::Vector3d d(v.x, v.y, v.z);
  if (!d.allFinite() || d.norm() == 0) {
    throw Error("camera " + name_ + ": cannot unproject pixel");
  }
  return d.normalized();
}

Rig::Rig(std::vector<Camera> cameras) : cameras_(std::move(cameras)) {}

Rig Rig::FromDirectory(const std::filesystem::path& dir) {
  if (!std::filesystem::is_directory(dir)) {
    ThrowInputError(dir.string(), "", "rig directory not found");
  }
  std::vector<std::filesystem::path> files;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    if (entry.path().extension() == ".cameramodel") files.push_back(entry.path());
  }
  std::sort(files.begin(), files.end());
  if (files.empty()) {
    ThrowInputError(dir.string(), "", "no *.cameramodel files in the rig directory");
  }
  std::vector<Camera> cameras;
  for (const auto& f : files) cameras.push_back(Camera::FromFile(f));
  return Rig(std::move(cameras));
}

int Rig::IndexOf(const std::string& name) const {
  for (size_t i = 0; i < cameras_.size(); ++i)
    if (cameras_[i].name() == name) return static_cast<int>(i);
  return -1;
}

}  // namespace suitcap
