#pragma once
// A small system for the mis-registration tests: the ELT pupil on 16 x 16 subapertures
// (testing::small_elt_16 options), its actual-pupil VDM IM through the PWFS model, KL modes of the
// coarse M4, and the identification's ModelInputs. Builds in about a second.
#include <Eigen/SparseCore>
#include <memory>

#include "srtc/atmos/von_karman.hpp"
#include "srtc/basis/kl_basis.hpp"
#include "srtc/calibration/interaction_matrix.hpp"
#include "srtc/dm/m4.hpp"
#include "srtc/misreg/misreg_identification.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"
#include "testing/sample_systems.hpp"

namespace srtc::misreg::testing_misreg {

struct MisregSystem {
  srtc::testing::SampleOptions o = srtc::testing::sample_options(16);
  geometry::WfsGrid wgrid{o.wfs};
  geometry::SquareGrid grid = wgrid.pupil_grid();
  std::unique_ptr<geometry::ElPupil> elp = std::make_unique<geometry::ElPupil>(o.pupil);
  std::unique_ptr<dm::M4> m4 = std::make_unique<dm::M4>(o.m4);
  geometry::Map pupil_map;
  wfs::PyramidOptions wfs;  ///< Noise-free PWFS of the calibration.
  wfs::BoolMap valid;
  Eigen::MatrixXd v2s;
  Eigen::SparseMatrix<double> v2p;  ///< Kept VDM actuators.
  basis::ModalBasis basis;

  MisregSystem() {
    pupil_map = elp->sample(grid);
    wfs.grid = o.wfs;
    wfs.modulation_radius_lambda_over_d = 3.0;
    wfs.n_threads = 1;
    wfs.noise.enabled = false;
    calibration::ImOptions im_options;
    im_options.n_threads = 1;
    im_options.pupil = calibration::CalibrationPupil::kActual;
    wfs::PyramidWfs pwfs(pupil_map, wfs);
    valid = pwfs.valid_subapertures();
    const dm::VirtualDm vdm(wgrid, pupil_map, o.vdm);
    const calibration::ImResult im = calibration::compute_interaction_matrix(pwfs, vdm, im_options);
    v2s = im.v2s;
    std::vector<Eigen::Triplet<double>> t;
    for (std::size_t j = 0; j < im.kept.size(); ++j)
      for (Eigen::SparseMatrix<double>::InnerIterator it(vdm.v2p(), im.kept[j]); it; ++it)
        t.emplace_back(it.row(), static_cast<int>(j), it.value());
    v2p.resize(grid.size(), static_cast<Eigen::Index>(im.kept.size()));
    v2p.setFromTriplets(t.begin(), t.end());
    const Eigen::SparseMatrix<double> c2p = m4->c2p(grid, 0.0, {});
    const basis::KlInputs kin{c2p, grid, pupil_map, elp->petal_labels(grid), m4->stiffness_n_per_m()};
    basis = basis::compute_kl_basis(kin, atmos::r0_at_zenith(0.8, 30.0), 25.0, basis::KlOptions{});
  }

  double subaperture_m() const { return wgrid.subaperture_m(); }

  ModelInputs model_inputs() const {
    ModelInputs in;
    in.v2s = v2s;
    in.v2p = v2p;
    in.m2c = basis.m2c;
    const dm::M4* m = m4.get();
    const geometry::SquareGrid g = grid;
    in.c2p = [m, g](const geometry::Misregistration& p) { return m->c2p(g, 0.0, p); };
    in.weight = Eigen::Map<const Eigen::VectorXd>(pupil_map.data(), pupil_map.size());
    in.scale.subaperture_m = subaperture_m();
    in.scale.pupil_radius_m = o.pupil.nominal_diameter_m / 2;
    return in;
  }

  /// The PWFS of the true system (the calibration's valid subapertures), optionally noisy.
  wfs::PyramidWfs true_wfs(bool noise, double magnitude) const {
    wfs::PyramidOptions w = wfs;
    w.noise.enabled = noise;
    w.noise.magnitude = magnitude;
    wfs::PyramidWfs p(pupil_map, w);
    p.set_valid_subapertures(valid);
    return p;
  }
};

}  // namespace srtc::misreg::testing_misreg
