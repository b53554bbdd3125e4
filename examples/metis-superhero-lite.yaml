# METIS-lite "super hero": examples/metis-lite.yaml (everything above `validation:` is that file,
# so this one shares its calibration and CMs) validated against the errors of
# examples/metis-superhero.yaml, scaled to the lite system where they are in its units:
# mis-registration 0.2 subaperture = 0.2 m (1 m subapertures), the CCS force limit the lite's
# 6 N (area-scaled 1.2 N), the pupil offset 0.14 detector pixel and the mis-modulation 0.2 lambda/D
# as they are. libsrtc/doc/simulation.md, "Super hero", has the measured result and how to run it.
# METIS-lite: the same ELT pupil with a coarser PWFS and M4, so the whole pipeline runs in a few
# minutes on 2 cores (the default of tools/run.sh). Everything not listed keeps the baseline.
name: metis-superhero-lite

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

controller:
  leakage: 0.999            # leaky PI (the default)

validation:
  n_frames: 1000
  warmup_frames: 200
  # Wind-induced tip-tilt: the stand-in resonances of metis-superhero.yaml (1.5 mas rms per axis).
  vibration_frequency_hz: [1.5, 4.0, 11.0]
  vibration_amplitude_mas: [1.2, 0.8, 0.5]
  vibration_axis: [both, both, both]
  vibration_damping: [0.3, 0.2, 0.1]
  ncpa_water_vapour_rms_nm: 130
  true_missing_flowers: [29, 295, 561]   # 3 flowers = 21 segments, true pupil only
  true_m4_coupling: 0.22
  true_m4_gain_error_rms: 0.05
  true_m4_shape_error_rms: 0.05
  use_config_misregistration: false
  m4_misregistration:
    rotation_deg: 0.2
    shift_x_m: 0.2          # 0.2 subaperture of 1 m
  modulation_error_lambda_over_d: 0.2
  pupil_face_shift_px: 0.14
  initial_petal_pattern: single
  initial_petal: 1
  initial_petal_amplitude_nm: 250
  thresholds:               # the lite's gates (metis-lite.yaml): the scaled system, not METIS
    min_strehl: 0.85
    max_petal_piston_nm: 150
