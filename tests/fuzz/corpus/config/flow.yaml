name: tiny
wfs: {n_subapertures: 8, grid_span_m: 40.0}
m4: {pitch_m: 0.5}
