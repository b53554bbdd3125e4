# Low-wind effect scaled by mu at full METIS scale (issue 15, acceptance: a run that locks into a
# 2 pi petalling state at high mu and one that stays stable at low mu), 3 seeds each (run k:
# validation.lwe_seed + k, with the atmosphere's and the noise's):
#   srtc sweep examples/sweeps/lwe.yaml --out sweeps/lwe
# (mpirun -np N srtc sweep ... spreads the cases over N ranks; README, "Parameter sweeps").
# The parametric model of sim/lwe.hpp (per petal piston 600 nm rms, tip and tilt 300 nm rms,
# Gauss-Markov of 1 s, ramped in over 0.2 s), or a CFD cube: validation.lwe_fits (OPD frames in m)
# with validation.lwe_fits_rate_hz and validation.lwe_rms_nm: 0.
base: ../metis.yaml
set:
  validation.lwe_rms_nm: 600
  validation.lwe_tiptilt_fraction: 0.5
  validation.lwe_time_constant_s: 1.0
  validation.lwe_ramp_s: 0.2
vary:
  - {key: validation.lwe_mu, range: "0:1.5:0.25"}
repetitions: 3
