#include "srtc/io/aosat_json.hpp"

namespace srtc::io {
namespace {
Json tvc_json(const metrics::AosatTvc& t) {
  Json j = Json::object();
  j["sepvec_arcsec"] = Json(t.sepvec_arcsec);
  j["tvc_ctrstmean"] = Json(t.tvc_ctrstmean);
  j["tvc_ctrstmin"] = Json(t.tvc_ctrstmin);
  j["tvc_ctrstmax"] = Json(t.tvc_ctrstmax);
  j["raw_ctrstmean"] = Json(t.raw_ctrstmean);
  j["raw_ctrstmin"] = Json(t.raw_ctrstmin);
  j["raw_ctrstmax"] = Json(t.raw_ctrstmax);
  j["estim_corr_time_ms"] = Json(t.estim_corr_time_ms);
  return j;
}
}  // namespace

Json aosat_json(const metrics::AosatSummary& s) {
  Json j = Json::object();
  j["n_frames"] = Json(s.n_frames);
  j["sdim"] = Json(s.sdim);
  j["pupildiam_px"] = Json(s.pupildiam_px);
  j["aspp_arcsec"] = Json(s.aspp_arcsec);
  j["s_psf"] = Json(s.s_psf);
  j["s_wf"] = Json(s.s_wf);
  j["ttjit_psf_mas"] = Json(s.ttjit_psf_mas);
  j["ttq90_psf_mas"] = Json(s.ttq90_psf_mas);
  j["ttjit_wf_mas"] = Json(s.ttjit_wf_mas);
  j["ttq90_wf_mas"] = Json(s.ttq90_wf_mas);
  j["std_wf_nm"] = Json(s.std_wf_nm);
  j["gauss_fit_failures"] = Json(s.gauss_fit_failures);
  std::vector<double> pm, ps, xm, xs, ym, ys;
  std::vector<int> np;
  for (const auto& f : s.frg) {
    pm.push_back(f.pist_mean_nm), ps.push_back(f.pist_std_nm);
    xm.push_back(f.ttx_mean_mas), xs.push_back(f.ttx_std_mas);
    ym.push_back(f.tty_mean_mas), ys.push_back(f.tty_std_mas);
    np.push_back(f.n_pixels);
  }
  Json frg = Json::object();
  frg["pist_mean_nm"] = Json(pm);
  frg["pist_std_nm"] = Json(ps);
  frg["ttx_mean_mas"] = Json(xm);
  frg["ttx_std_mas"] = Json(xs);
  frg["tty_mean_mas"] = Json(ym);
  frg["tty_std_mas"] = Json(ys);
  frg["n_pixels"] = Json(np);
  j["frg"] = std::move(frg);
  Json zrn = Json::object();
  zrn["modes_mean_nm"] = Json(s.modes_mean_nm);
  zrn["modes_std_nm"] = Json(s.modes_std_nm);
  j["zrn"] = std::move(zrn);
  j["tvc_nocor"] = tvc_json(s.tvc_nocor);
  j["tvc_icor"] = tvc_json(s.tvc_icor);
  return j;
}

Json aosat_unbiased_json(const metrics::AosatSummary& s) {
  const auto& u = s.unbiased;
  Json j = Json::object();
  j["ttjit_wf_grad_mas"] = Json(u.ttjit_wf_grad_mas);
  j["ttq90_wf_grad_mas"] = Json(u.ttq90_wf_grad_mas);
  j["ttjit_wf_pistfree_mas"] = Json(u.ttjit_wf_pistfree_mas);
  j["ttq90_wf_pistfree_mas"] = Json(u.ttq90_wf_pistfree_mas);
  j["ttjit_psf_circ_mas"] = Json(u.ttjit_psf_circ_mas);
  j["ttq90_psf_circ_mas"] = Json(u.ttq90_psf_circ_mas);
  return j;
}

}  // namespace srtc::io
