# Guide-star magnitude with the study's loop-rate and gain schedule (issue 15), full METIS scale.
# Acceptance (the METIS study): Strehl at 3.7 um >= 0.90 down to mK = 11 and >= 0.60 at mK = 13,
# plus the curves of TT jitter, petal piston and TVC:
#   srtc sweep examples/sweeps/magnitude.yaml --out sweeps/magnitude
# The schedule (libsrtc/doc/simulation.md, "Guide-star magnitude"): 1 kHz and the configured
# gains up to mK = 10; 500 Hz at 11, 300 Hz at 12, 200 Hz at 13; the HO integral gain goes from
# 0.45 to 0.3 and the TT proportional gain from 0.3 to 0 linearly in magnitude between 10 and 13
# (at mK = 13 a pure integrator of gain 0.3 on every mode). 8 magnitudes x 3 seeds, 2000 frames
# (2 s at 1 kHz, 10 s at 200 Hz); one calibration per magnitude (the MMSE noise covariance
# depends on the photons per frame). Not measured yet (hours at full scale on 2 cores).
base: ../metis.yaml
set:
  validation.n_frames: 2000
  validation.warmup_frames: 300
vary:
  - key: wfs.noise.magnitude
    values: [4.5, 6, 8, 9, 10, 11, 12, 13]
    unit: mag
    with:
      wfs.frame_rate_hz: [1000, 1000, 1000, 1000, 1000, 500, 300, 200]
      controller.ho_gain_i: [0.45, 0.45, 0.45, 0.45, 0.45, 0.4, 0.35, 0.3]
      controller.tt_gain_p: [0.3, 0.3, 0.3, 0.3, 0.3, 0.2, 0.1, 0.0]
      controller.tt_gain_i: [0.29, 0.29, 0.29, 0.29, 0.29, 0.29, 0.29, 0.3]
repetitions: 3
