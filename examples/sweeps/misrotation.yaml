# Mis-rotation of the true M4 against the CM at full METIS scale (issue 15, acceptance: the Strehl
# loss at 0.5 deg is at most about 1 point), 3 seeds per angle:
#   srtc sweep examples/sweeps/misrotation.yaml --out sweeps/misrotation
# (mpirun -np N srtc sweep ... spreads the cases over N ranks; README, "Sweeps").
base: ../metis.yaml
set:
  validation.use_config_misregistration: false
vary:
  - {key: validation.m4_misregistration.rotation_deg, range: "0:1:0.25", unit: deg}
repetitions: 3
