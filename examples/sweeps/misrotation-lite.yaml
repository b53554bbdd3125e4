# Mis-rotation of the true M4 against the CM (issue 15; the METIS study's tolerance: about 1 Strehl
# point lost at 0.5 deg before a new CM is needed), on metis-lite in a few minutes:
#   srtc sweep examples/sweeps/misrotation-lite.yaml --out sweeps/misrotation-lite
# The CM is made for the nominal M4 (m4_misregistration of the configuration: none); the loop's M4
# is rotated by validation.m4_misregistration.rotation_deg. One calibration and one CM serve every
# case (the validation section is not part of the calibration hash). The envelope calibration
# instead of metis-lite's angle table keeps it to minutes (the table is about 30 IMs).
base: ../metis-lite.yaml
set:
  calibration.pupil: envelope
  validation.use_config_misregistration: false
  validation.n_frames: 500
  validation.warmup_frames: 100
vary:
  - {key: validation.m4_misregistration.rotation_deg, values: [0, 0.25, 0.5], unit: deg}
