# METIS-lite: the same ELT pupil with a coarser PWFS and M4, so the whole pipeline runs in a few
# minutes on 2 cores (the default of tools/run.sh). Everything not listed keeps the baseline.
name: metis-lite

wfs:
  n_subapertures: 40        # 40 x 40 across the 40 m square (1 m subapertures)

# The spiders scaled with the subapertures (0.54 m x 90 / 40 = 1.215 m), so that a spider is 1.2
# subapertures wide as in METIS: with the real 0.54 m arms on 1 m subapertures, an arm 3 deg off
# the pixel rows (pupil at 27 or 33 deg) lay inside one row of half-lit subapertures, a petal
# geometry METIS never has, and every CM lost the petals there (libsrtc/doc/simulation.md,
# "The petal channel"). The segments and the obstruction are the ELT's.
pupil:
  spider_widths_m: [1.215]

m4:                         # proportionally coarser: pitch x 90/40, actuators x (40/90)^2
  pitch_m: 1.125            # 0.5 m * 90 / 40
  actuators_per_petal: 176  # round(892 * (40/90)^2) = 176 -> 1056 actuators

# The coarse lite M4 has 5 x fewer actuators on the same shell, so each carries 5 x the area and
# about 5 x the force of a real M4 actuator for the same low-order shape: the force limit of
# ESO-311982 (1.2 N) is scaled by the area per actuator, (1.125 / 0.5)^2 = 5.06, to 6 N.
ccs:
  max_force_n: 6.0

# The CMs are made from an actual-pupil angle table (libsrtc/doc/angle_table.md): one IM per
# degree over the fundamental domain [0, 30] deg (31 entries, a few minutes on 2 cores), so that
# the CM is right at whatever angle the derotator puts the pupil. `calibration.pupil: envelope`
# gives the rotation-invariant calibration instead (one IM, blind to the spiders).
calibration:
  pupil: table
  table_step_deg: 1.0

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
  thresholds:               # METIS scaled and the angle table: Strehl 0.94-0.97 at 3.7 um and
    min_strehl: 0.85        # petal pistons (tip-tilt removed) of 25-82 nm rms at 5 angles x 3 seeds
    max_petal_piston_nm: 150  # (libsrtc/doc/simulation.md, "The petal channel"); the gate leaves
                              # room for seeds, not for a loop that is losing its petals
