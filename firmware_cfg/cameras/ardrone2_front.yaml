%YAML:1.0
---
# Parrot AR.Drone 2.0 front camera, 640 x 360 (the seed's calibration,
# docs/design.md#numbers-from-the-seed). radtan = OpenCV k1 k2 p1 p2 k3.
image_width: 640
image_height: 360
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 558.27, 0., 329.00, 0., 558.61, 178.92, 0., 0., 1. ]
distortion_model: radtan
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.514, 0.277, 0.0004, -0.0001, 0. ]
R_body_from_cam: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1., 0., 0., 0., 0., 1., 0., -1., 0. ]
