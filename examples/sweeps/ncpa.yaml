# Water-vapour seeing NCPA at full METIS scale (issue 15, acceptance: no significant loss up to
# 300 nm; the study retuned modulation, regularisation and gain per point: this sweep keeps the
# base configuration's), 3 seeds each:
#   srtc sweep examples/sweeps/ncpa.yaml --out sweeps/ncpa
base: ../metis.yaml
set:
  validation.ncpa_water_vapour_n_zernike: 100
vary:
  - {key: validation.ncpa_water_vapour_rms_nm, values: [0, 130, 200, 300, 400], unit: nm}
repetitions: 3
