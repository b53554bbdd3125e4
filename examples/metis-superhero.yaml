# METIS "super hero" (the study's Table "Super Hero Configuration", seed section "Super Hero";
# libsrtc/doc/simulation.md, "The true system" and "Super hero"): the full-scale baseline of
# examples/metis.yaml, calibrated for nominal conditions, validated against a combination of
# errors the CM does not know about. Everything above `validation:` is examples/metis.yaml, so
# this file shares its calibration and CM (io::calibration_hash leaves the validation section
# out): `srtc calibrate` / `srtc cm` once on either file, then
#   srtc validate examples/metis-superhero.yaml --cm CM.h5 --calibration DIR --out DIR/superhero
name: metis-superhero

pupil:                      # ELT M1: 798 segments, 6 spiders
  segment_pitch_m: 1.2447
  gap_m: 0.004
  spider_widths_m: [0.54]
  missing_segments: []      # the calibration's pupil is complete; the flowers go in validation

wfs:
  n_subapertures: 90
  grid_span_m: 40.0
  wavelength_m: 2.2e-6

vdm:
  push_amplitude_m: 50.0e-9
  valid_threshold: 0.03

m4:
  actuators_per_petal: 892
  pitch_m: 0.5

fitting:
  petal_correction: piston

# Configuration column of the table: leaky PI (controller.leakage 0.999, the default) and the
# CCS on with F < 1.2 N, v < 2.5 m/s, gap < 30 um (the ccs defaults, written out here).
controller:
  leakage: 0.999
ccs:
  enabled: true
  max_force_n: 1.2
  max_speed_m_per_s: 2.5
  max_gap_m: 30.0e-6

validation:
  n_frames: 2000
  warmup_frames: 200
  # Wind-induced tip-tilt ("ON"): ESO's wind-shake PSD is not public here, so three damped
  # resonances stand in for it (this project's choice): 1.2, 0.8 and 0.5 mas rms per axis at 1.5,
  # 4 and 11 Hz, 1.5 mas rms per axis in all (2.2 mas 2-D, the order of HEEPS's 2 mas rms
  # dynamic pointing jitter; /work/shared/reference/physics.md).
  vibration_frequency_hz: [1.5, 4.0, 11.0]
  vibration_amplitude_mas: [1.2, 0.8, 0.5]
  vibration_axis: [both, both, both]
  vibration_damping: [0.3, 0.2, 0.1]
  # NCPA 130 nm: the water-vapour model (100 Zernikes fitted to a phase screen), science path.
  ncpa_water_vapour_rms_nm: 130
  # Missing segments: 3 flowers = 21 segments, in the TRUE pupil only (mid-petal in petals 1, 3
  # and 5, clear of the spiders; pupil_model.md numbering).
  true_missing_flowers: [29, 295, 561]
  # IF model error ("YES"): the true IFs' coupling 0.22 instead of the model's 0.2, and random
  # per-actuator gain and width errors of 5 % rms (this project's amplitudes; the study gives none).
  true_m4_coupling: 0.22
  true_m4_gain_error_rms: 0.05
  true_m4_shape_error_rms: 0.05
  # Scaled errors column: mis-rotation 0.2 deg and mis-registration 0.2 subaperture (0.2 x 0.444 m)
  # of the true M4 against the CM's, mis-modulation 0.2 lambda/D, pupil offset 0.14 px by the
  # prism angles, an initial petal error of 250 nm on one petal.
  use_config_misregistration: false
  m4_misregistration:
    rotation_deg: 0.2
    shift_x_m: 0.0889
  modulation_error_lambda_over_d: 0.2
  pupil_face_shift_px: 0.14
  initial_petal_pattern: single
  initial_petal: 1
  initial_petal_amplitude_nm: 250
  # The study's result and the issue's acceptance: Strehl >= 0.94 at 3.7 um, TT jitter < 1 mas,
  # petal piston (tip-tilt removed) < 10 nm rms.
  thresholds:
    min_strehl: 0.94
    max_tt_jitter_mas: 1.0
    max_petal_piston_nm: 10
