# Initial petal error on one petal (issue 15; the METIS study's LWE approximation: a petal piston
# present at loop closure is brought back to 0 below about 3/4 of lambda_WFS / 2 and to a
# multiple of lambda_WFS above lambda_WFS / 2; lambda_WFS = 2.2 um), on metis-lite in minutes:
#   srtc sweep examples/sweeps/petal-lite.yaml --out sweeps/petal-lite
# validation.initial_petal_amplitude_nm is the OPD step of petal 1 against the others at frame 0
# (a static piston in the common path, sim/scenarios.hpp); the table's driven_petal_final_nm is
# the step left at the end (0, or a multiple of 2200 nm when the loop wrapped it): the study's
# "final vs initial petal piston" figure is driven_petal_final_nm against the varied amplitude.
# One calibration and one CM serve every case (validation is not part of the calibration hash).
base: ../metis-lite.yaml
set:
  calibration.pupil: envelope
  validation.n_frames: 400
  validation.warmup_frames: 100
  validation.initial_petal_pattern: single
  validation.initial_petal: 1
vary:
  - {key: validation.initial_petal_amplitude_nm, values: [0, 550, 825, 1100, 1650, 3300], unit: nm}
