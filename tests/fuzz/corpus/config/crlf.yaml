# comment first
name: cr
vdm:
  valid_threshold: 0.03
