# METIS-lite: the same ELT pupil with a coarser PWFS and M4, so the whole pipeline runs in a few
# minutes on 2 cores (the default of tools/run.sh). Everything not listed keeps the baseline.
name: metis-lite

wfs:
  n_subapertures: 40        # 40 x 40 across the 40 m square (1 m subapertures)

m4:                         # proportionally coarser: pitch x 90/40, actuators x (40/90)^2
  pitch_m: 1.125            # 0.5 m * 90 / 40
  actuators_per_petal: 176  # round(892 * (40/90)^2) = 176 -> 1056 actuators

# The coarse lite M4 has 5 x fewer actuators on the same shell, so each carries 5 x the area and
# about 5 x the force of a real M4 actuator for the same low-order shape: the force limit of
# ESO-311982 (1.2 N) is scaled by the area per actuator, (1.125 / 0.5)^2 = 5.06, to 6 N.
ccs:
  max_force_n: 6.0

# METIS scaled, not METIS made harder: the PWFS and the M4 fit work in the regime set by
# subaperture / r0 and M4 pitch / r0, so r0 is scaled by the same 90/40 = 2.25 as the pitches
# (0.157 m -> 0.353 m at 500 nm at zenith; the median profile's shape and winds are kept). With
# the median r0 on 1 m subapertures the residual was 0.9 rad rms at 2.2 um (METIS: ~0.4), the
# PWFS read the petal steps with 30-60 % of its linear gain plus a bias from the rest of the
# residual, and every CM lost the petals (libsrtc/doc/simulation.md, "The petal channel").
atmosphere:
  r0_m: 0.353

validation:
  n_frames: 1000
  warmup_frames: 200
  thresholds:               # the lite system (1.125 m M4 pitch: ~210 nm fitting error, 1 m
    min_strehl: 0.6         # subapertures) reaches Strehl 0.77 at 3.7 um, petal pistons ~200 nm rms
    max_petal_piston_nm: 300
