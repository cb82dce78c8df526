// Multi-view triangulation of one labeled point (paper §3.2, eq. 1).
//
// LinearTriangulate: the Linear-LS method of Hartley & Sturm in a form that
// works for any mrcal lens model: each observation is unprojected to a ray d
// in its camera frame and the point X must satisfy d x (R X + t) = 0 (two
// independent rows per camera), solved in least squares.
// RefineTriangulation: minimises the reprojection error sum_k |f_k(X) - c_k|^2
// with Ceres, using mrcal's analytic projection gradients.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "camera/camera.h"

namespace suitcap {

struct RayObservation {
  const Camera* camera = nullptr;
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();
};

// Needs >= 2 observations from distinct centres. Returns false if the system
// is degenerate (parallel rays).
bool LinearTriangulate(const std::vector<RayObservation>& obs, Eigen::Vector3d* point_mm);

// Ceres Levenberg-Marquardt from `*point_mm`; returns false if the solver
// failed (the point is left at its initial value).
bool RefineTriangulation(const std::vector<RayObservation>& obs, Eigen::Vector3d* point_mm,
                         int max_iterations = 20);

// Reprojection error (px) of `point_mm` in each observation (inf if behind).
std::vector<double> ReprojectionErrors(const std::vector<RayObservation>& obs,
                                       const Eigen::Vector3d& point_mm);

// Outlier threshold of the 1.5 x IQR rule (Upton & Cook) over `values`:
// Q3 + k * (Q3 - Q1), quartiles by linear interpolation.
double IqrUpperFence(std::vector<double> values, double k = 1.5);

}  // namespace suitcap
