image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [ 628.20216,    0.     ,  318.39011,
            0.     ,  626.33807,  246.24937,
            0.     ,    0.     ,    1.     ]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.102396, -0.181823, 0.003049, -0.000879, 0.000000]
rectification_matrix:
  rows: 3
  cols: 3
  data: [ 1.,  0.,  0.,
          0.,  1.,  0.,
          0.,  0.,  1.]
projection_matrix:
  rows: 3
  cols: 4
  data: [ 637.30621,    0.     ,  317.72434,    0.     ,
            0.     ,  636.23328,  247.49506,    0.     ,
            0.     ,    0.     ,    1.     ,    0.     ]
