# METIS-lite: the same ELT pupil with a coarser PWFS and M4, so the whole pipeline runs in a few
# minutes on 2 cores (the default of tools/run.sh). Everything not listed keeps the baseline.
name: metis-lite

wfs:
  n_subapertures: 40        # 40 x 40 across the 40 m square (1 m subapertures)

m4:                         # proportionally coarser: pitch x 90/40, actuators x (40/90)^2
  pitch_m: 1.125            # 0.5 m * 90 / 40
  actuators_per_petal: 176  # round(892 * (40/90)^2) = 176 -> 1056 actuators
