# METIS-lite: the same ELT pupil with a coarser PWFS and M4, so the whole pipeline runs in a few
# minutes on 2 cores (the default of tools/run.sh). Everything not listed keeps the baseline.
name: metis-lite

wfs:
  n_subapertures: 40        # 40 x 40 across the 40 m square (1 m subapertures)

m4:                         # proportionally coarser: pitch x 90/40, actuators x (40/90)^2
  pitch_m: 1.125            # 0.5 m * 90 / 40
  actuators_per_petal: 176  # round(892 * (40/90)^2) = 176 -> 1056 actuators

# The coarse lite M4 is not a real shell: its thin-plate forces are far above the real M4's for the
# same turbulence, so the CCS limits of ESO-311982 (1.2 N, 30 um) would cut every mode. The lite
# run validates the pipeline end to end with the CCS off; examples/metis.yaml keeps the CCS on.
ccs:
  enabled: false

controller:
  leakage: 0.99             # bounds the drift of the modes the coarse PWFS barely senses

validation:
  n_frames: 1000
  warmup_frames: 200
  thresholds:               # smoke-test gate for the lite system (1.125 m M4 pitch: ~210 nm fitting error)
    min_strehl: 0.5
    max_petal_piston_nm: 400
