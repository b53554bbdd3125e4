# Low-wind effect scaled by mu (issue 15; the METIS study's LWE sweep, here with this project's
# parametric model since the study's CFD maps are not public), on metis-lite in minutes:
#   srtc sweep examples/sweeps/lwe-lite.yaml --out sweeps/lwe-lite
# validation.lwe_rms_nm: per petal, a piston of 600 nm rms and a tip and a tilt of 300 nm rms
# (lwe_tiptilt_fraction 0.5) about the petal's axes, each a Gauss-Markov process of 1 s (sim/lwe.hpp),
# in the common path, ramped in over the study's 0.2 s from the loop closure, times mu. At low mu
# the loop holds the petals; at high mu petals pass lambda_WFS / 2 = 1100 nm of OPD against their
# neighbours and the loop can lock them onto a multiple of lambda_WFS (2 pi petalling): the
# table's max_petal_piston_rms_nm then jumps towards 2200 nm. The study also closed with a more
# regularised reconstructor (alpha 5 for 1200 frames): srtc validate --initial-cm FILE with
# validation.initial_cm_frames (not part of this sweep). One calibration and one CM serve every case.
base: ../metis-lite.yaml
set:
  calibration.pupil: envelope
  validation.n_frames: 600
  validation.warmup_frames: 300
  validation.lwe_rms_nm: 600
  validation.lwe_tiptilt_fraction: 0.5
  validation.lwe_time_constant_s: 1.0
  validation.lwe_ramp_s: 0.2
vary:
  - {key: validation.lwe_mu, values: [0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5]}
