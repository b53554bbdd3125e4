# Guide-star magnitude with the study's loop-rate and gain schedule (issue 15; the METIS study:
# Strehl at 3.7 um >= 0.90 down to mK = 11 and >= 0.60 at mK = 13, where it ran the loop at
# 200 Hz with an overall gain of 0.3), on metis-lite in minutes:
#   srtc sweep examples/sweeps/magnitude-lite.yaml --out sweeps/magnitude-lite
# The schedule (libsrtc/doc/simulation.md, "Guide-star magnitude"): 1 kHz and the configured
# gains up to mK = 10; 500 Hz at 11, 300 Hz at 12, 200 Hz at 13; the HO integral gain goes from
# 0.45 to 0.3 and the TT proportional gain from 0.3 to 0 linearly in magnitude between 10 and 13,
# so that at mK = 13 every mode has a pure integrator of gain 0.3. The `with:` lists are set
# together with the magnitude (one value per magnitude). Photons per frame = zero point x
# 10^(-0.4 mK) x throughput x pupil area / frame rate; the atmosphere moves v / frame rate per
# frame (real time); the delay stays 1.1 frames (5.5 ms at 200 Hz: the detector is read out over a
# frame). Each magnitude has its own calibration: the MMSE reconstructor's noise covariance
# depends on the photons per frame (wfs.* is in the calibration hash).
base: ../metis-lite.yaml
set:
  calibration.pupil: envelope
  validation.n_frames: 400
  validation.warmup_frames: 100
vary:
  - key: wfs.noise.magnitude
    values: [4.5, 9, 10, 11, 12, 13]
    unit: mag
    with:
      wfs.frame_rate_hz: [1000, 1000, 1000, 500, 300, 200]
      controller.ho_gain_i: [0.45, 0.45, 0.45, 0.4, 0.35, 0.3]
      controller.tt_gain_p: [0.3, 0.3, 0.3, 0.2, 0.1, 0.0]
      controller.tt_gain_i: [0.29, 0.29, 0.29, 0.29, 0.29, 0.3]
