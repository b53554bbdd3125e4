# METIS SCAO at full scale: the baseline of DESIGN.md section 2. Every value below except
# fitting.petal_correction is also the default, so this file documents the main choices; `srtc config examples/metis.yaml` prints the
# complete resolved configuration (every key with its default and description).
name: metis

pupil:                      # ELT M1: 798 segments, 6 spiders
  segment_pitch_m: 1.2447   # flat to flat, with the M1 bowl correction (1.2273 without)
  gap_m: 0.004
  spider_widths_m: [0.54]   # one width for all six arms (or one per arm)
  missing_segments: []

wfs:                        # pyramid WFS, K band, 1 kHz
  n_subapertures: 90        # 90 x 90 across a 40 m square (0.444 m each)
  grid_span_m: 40.0
  wavelength_m: 2.2e-6

vdm:                        # virtual Fried DM, 91 x 91 before thresholding
  push_amplitude_m: 50.0e-9
  valid_threshold: 0.03

m4:                         # 6 petals x 892 = 5352 actuators at 0.5 m on M1
  actuators_per_petal: 892
  pitch_m: 0.5

fitting:                    # the rotation-invariant (envelope) calibration cannot see petal pistons:
  petal_correction: piston  # sense them per CM angle on the actual pupil (libsrtc/doc/fitting.md)
