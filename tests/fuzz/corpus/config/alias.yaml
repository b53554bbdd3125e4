base: &b {gap_m: 0.004}
pupil: *b
