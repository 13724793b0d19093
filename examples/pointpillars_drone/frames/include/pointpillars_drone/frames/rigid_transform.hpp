// A rigid transform (rotation + translation) as a checked 4x4 matrix: the sensor's mounting,
// bringing its points into the detector frame (x forward, y left, z up).
#pragma once

#include <Eigen/Core>
#include <Eigen/LU>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace scatterconv::drone {

class RigidTransform {
 public:
  RigidTransform() : m_(Eigen::Matrix4d::Identity()) {}

  // Throws std::invalid_argument unless m is [R t; 0 0 0 1] with R a rotation (orthonormal
  // within 1e-6, determinant +1): a scale or shear would silently distort every box.
  explicit RigidTransform(const Eigen::Matrix4d& m) : m_(m) {
    const Eigen::Matrix3d r = m.topLeftCorner<3, 3>();
    const double orthogonality = (r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
    const double bottom = (m.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff();
    if (!m.allFinite() || orthogonality > 1e-6 || std::abs(r.determinant() - 1) > 1e-6 || bottom != 0) {
      std::ostringstream s;
      s << "sensor transform is not rigid (rotation error " << orthogonality << ", determinant "
        << r.determinant() << ", bottom row " << m.row(3) << "); expected [R t; 0 0 0 1]";
      throw std::invalid_argument(s.str());
    }
  }

  const Eigen::Matrix4d& matrix() const { return m_; }

  void apply(double& x, double& y, double& z) const {
    const double px = x, py = y, pz = z;
    x = m_(0, 0) * px + m_(0, 1) * py + m_(0, 2) * pz + m_(0, 3);
    y = m_(1, 0) * px + m_(1, 1) * py + m_(1, 2) * pz + m_(1, 3);
    z = m_(2, 0) * px + m_(2, 1) * py + m_(2, 2) * pz + m_(2, 3);
  }

 private:
  Eigen::Matrix4d m_;
};

}  // namespace scatterconv::drone
