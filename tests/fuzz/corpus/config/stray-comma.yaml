, 0.5, 0.5,
  iderdh_itws_: null
Šž“˜dation: {}
