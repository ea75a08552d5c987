# Image -> finger-plane homography of the virtual camera: [x y 1]^T ~ H [u v 1]^T, (u, v) undistorted
# pixels, (x, y) in finray_base [m]. Camera 0.2 m above the plane, tilted 4 deg / -2 deg; joint 1 at pixel (110, 240).
frame_id: finray_base
image_frame_id: finray_camera
units: m
applies_to: undistorted pixels (camera_matrix of the camera YAML)
homography:
  rows: 3
  cols: 3
  data: [0.00024025870878706143, -3.810794047824558e-06, -0.02551386739509886, -5.2535939057104205e-09,
    -0.00024291044901370945, 0.05829908565861988, -4.217917921403947e-05, -8.451283862269561e-05,
    1.0]
rms_error: null
