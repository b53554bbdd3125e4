# Water-vapour seeing NCPA (issue 15; the METIS study: 100 Zernikes fitted to an open-loop phase
# screen, 130 nm from optics expected, WV 300 nm, up to 400 nm in bad conditions; no significant
# loss up to 300 nm), on metis-lite in minutes:
#   srtc sweep examples/sweeps/ncpa-lite.yaml --out sweeps/ncpa-lite
# The NCPA is in the science path only (the WFS does not see it): the Strehl at 3.7 um falls as
# exp(-(2 pi sigma / lambda)^2) of the NCPA on top of the loop's residual.
base: ../metis-lite.yaml
set:
  calibration.pupil: envelope
  validation.n_frames: 400
  validation.warmup_frames: 100
  validation.ncpa_water_vapour_n_zernike: 100
vary:
  - {key: validation.ncpa_water_vapour_rms_nm, values: [0, 130, 200, 300, 400], unit: nm}
