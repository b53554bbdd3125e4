# Mis-registration (shift along x) of the true M4 against the CM at full METIS scale: 0, 1/4, 3/8
# and 1/2 subaperture (0.4444 m subapertures on M1: 40 m / 90), 3 seeds per shift:
#   srtc sweep examples/sweeps/misregistration.yaml --out sweeps/misregistration
base: ../metis.yaml
set:
  validation.use_config_misregistration: false
vary:
  - {key: validation.m4_misregistration.shift_x_m, values: [0, 0.1111, 0.1667, 0.2222], unit: m on M1}
repetitions: 3
