#include "srtc/io/aosat_json.hpp"

namespace srtc::io {
namespace {
Json tvc_json(const metrics::AosatTvc& t) {
  Json j = Json::object();
  j.set("sepvec_arcsec", Json::array_of(t.sepvec_arcsec))
      .set("tvc_ctrstmean", Json::array_of(t.tvc_ctrstmean))
      .set("tvc_ctrstmin", Json::array_of(t.tvc_ctrstmin))
      .set("tvc_ctrstmax", Json::array_of(t.tvc_ctrstmax))
      .set("raw_ctrstmean", Json::array_of(t.raw_ctrstmean))
      .set("raw_ctrstmin", Json::array_of(t.raw_ctrstmin))
      .set("raw_ctrstmax", Json::array_of(t.raw_ctrstmax))
      .set("estim_corr_time_ms", Json(t.estim_corr_time_ms));
  return j;
}
}  // namespace

Json aosat_json(const metrics::AosatSummary& s) {
  Json j = Json::object();
  j.set("n_frames", Json(s.n_frames))
      .set("sdim", Json(s.sdim))
      .set("pupildiam_px", Json(s.pupildiam_px))
      .set("aspp_arcsec", Json(s.aspp_arcsec))
      .set("s_psf", Json(s.s_psf))
      .set("s_wf", Json(s.s_wf))
      .set("ttjit_psf_mas", Json(s.ttjit_psf_mas))
      .set("ttq90_psf_mas", Json(s.ttq90_psf_mas))
      .set("ttjit_wf_mas", Json(s.ttjit_wf_mas))
      .set("ttq90_wf_mas", Json(s.ttq90_wf_mas))
      .set("std_wf_nm", Json(s.std_wf_nm))
      .set("gauss_fit_failures", Json(s.gauss_fit_failures));
  std::vector<double> pm, ps, xm, xs, ym, ys;
  std::vector<int> np;
  for (const auto& f : s.frg) {
    pm.push_back(f.pist_mean_nm), ps.push_back(f.pist_std_nm);
    xm.push_back(f.ttx_mean_mas), xs.push_back(f.ttx_std_mas);
    ym.push_back(f.tty_mean_mas), ys.push_back(f.tty_std_mas);
    np.push_back(f.n_pixels);
  }
  Json frg = Json::object();
  frg.set("pist_mean_nm", Json::array_of(pm))
      .set("pist_std_nm", Json::array_of(ps))
      .set("ttx_mean_mas", Json::array_of(xm))
      .set("ttx_std_mas", Json::array_of(xs))
      .set("tty_mean_mas", Json::array_of(ym))
      .set("tty_std_mas", Json::array_of(ys))
      .set("n_pixels", Json::array_of(np));
  j.set("frg", std::move(frg));
  Json zrn = Json::object();
  zrn.set("modes_mean_nm", Json::array_of(s.modes_mean_nm)).set("modes_std_nm", Json::array_of(s.modes_std_nm));
  j.set("zrn", std::move(zrn));
  j.set("tvc_nocor", tvc_json(s.tvc_nocor)).set("tvc_icor", tvc_json(s.tvc_icor));
  return j;
}

Json aosat_unbiased_json(const metrics::AosatSummary& s) {
  const auto& u = s.unbiased;
  Json j = Json::object();
  j.set("ttjit_wf_grad_mas", Json(u.ttjit_wf_grad_mas))
      .set("ttq90_wf_grad_mas", Json(u.ttq90_wf_grad_mas))
      .set("ttjit_wf_pistfree_mas", Json(u.ttjit_wf_pistfree_mas))
      .set("ttq90_wf_pistfree_mas", Json(u.ttq90_wf_pistfree_mas))
      .set("ttjit_psf_circ_mas", Json(u.ttjit_psf_circ_mas))
      .set("ttq90_psf_circ_mas", Json(u.ttq90_psf_circ_mas));
  return j;
}

}  // namespace srtc::io
