// The angle model of the real system (kept apart from cm_updater.cpp so that users of the
// updater with their own model do not pull in the M4 and pupil implementations).
#include <Eigen/Core>
#include <memory>

#include "srtc/core/error.hpp"

#include "srtc/cm/cm_updater.hpp"
#include "srtc/dm/m4.hpp"
#include "srtc/geometry/pupil.hpp"

namespace srtc::cm {

AngleModel make_angle_model(std::shared_ptr<const dm::M4> m4, std::shared_ptr<const geometry::ElPupil> pupil,
                            const geometry::SquareGrid& grid) {
  if (!m4 || !pupil) throw InvalidArgument("make_angle_model: no M4 or no pupil");
  AngleModel model;
  model.c2p = [m4, grid](double rotation_deg, const geometry::Misregistration& misreg) {
    return m4->c2p(grid, rotation_deg, misreg);
  };
  model.pupil = [pupil, grid](double rotation_deg) -> Eigen::VectorXd {
    const geometry::Map map = pupil->rotated(rotation_deg).sample(grid);
    return Eigen::Map<const Eigen::VectorXd>(map.data(), map.size());  // index iy + n ix (column-major)
  };
  return model;
}

AngleModel make_angle_model(const dm::M4& m4, const geometry::ElPupil& pupil, const geometry::SquareGrid& grid) {
  return make_angle_model(std::make_shared<const dm::M4>(m4), std::make_shared<const geometry::ElPupil>(pupil), grid);
}

}  // namespace srtc::cm
