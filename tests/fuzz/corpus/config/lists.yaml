pupil:
  spider_widths_m: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5]
  missing_segments: null
validation: {}
