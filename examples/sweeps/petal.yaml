# Initial petal error on one petal at full METIS scale (issue 15, acceptance: brought back to 0
# for amplitudes below about 3/4 of lambda_WFS / 2 = 825 nm and to a 2 pi multiple above
# lambda_WFS / 2 = 1100 nm; show driven_petal_final_nm against the amplitude), 3 seeds each:
#   srtc sweep examples/sweeps/petal.yaml --out sweeps/petal
# (mpirun -np N srtc sweep ... spreads the cases over N ranks; README, "Sweeps").
base: ../metis.yaml
set:
  validation.initial_petal_pattern: single
  validation.initial_petal: 1
vary:
  - {key: validation.initial_petal_amplitude_nm, range: "0:3300:275", unit: nm}
repetitions: 3
