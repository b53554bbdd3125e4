#pragma once
// The `aosat` and `unbiased` blocks of the JSON of `srtc analyze` and of the validation sheet's
// summary.json (issue 12): AOSAT's own key names (libsrtc/doc/metrics.md, "AOSAT parity block").
#include "srtc/io/json.hpp"
#include "srtc/metrics/aosat_metrics.hpp"

namespace srtc::io {

/// s_psf, s_wf, ttjit_psf_mas, ttq90_psf_mas, ttjit_wf_mas, ttq90_wf_mas, std_wf_nm, frg{...},
/// zrn{modes_mean_nm, modes_std_nm}, tvc_nocor{...}, tvc_icor{...} (NaN -> null), plus the set-up
/// (n_frames, sdim, pupildiam_px, aspp_arcsec) and gauss_fit_failures.
Json aosat_json(const metrics::AosatSummary& s);
/// The unbiased tip-tilt variants (ttjit/ttq90 of wf_grad, wf_pistfree, psf_circ) [mas].
Json aosat_unbiased_json(const metrics::AosatSummary& s);

}  // namespace srtc::io
