# Mis-registration (shift along x) of the true M4 against the CM, 0 to 1/2 subaperture (metis-lite:
# 1 m subapertures on M1), on metis-lite in a few minutes:
#   srtc sweep examples/sweeps/misregistration-lite.yaml --out sweeps/misregistration-lite
base: ../metis-lite.yaml
set:
  calibration.pupil: envelope
  validation.use_config_misregistration: false
  validation.n_frames: 500
  validation.warmup_frames: 100
vary:
  - {key: validation.m4_misregistration.shift_x_m, range: "0:0.5:0.25", unit: m on M1}
