# Marker layout of the paper finger (Chain.paper(), Table III: a = 13, 10 x 6, 29 mm): one coloured
# dot on every joint and one at the fingertip, 9 markers, numbered base (0) to tip (8).
# link: 1-based link the marker is fixed to; offset: distance along that link from its proximal joint [m];
# lateral: distance to the link's left (its y axis) [m], 0 = on the beam's centre line.
# A dot on joint i belongs to links i-1 and i, so every link's orientation comes from its two end dots;
# the base link's (link 1) from the dots on joints 1 and 2 -> theta_1, measured against finray_base x.
kind: dot
chain: {lengths: [0.013, 0.010, 0.010, 0.010, 0.010, 0.010, 0.010, 0.029], base_offset: 0.0}
marker_size: 0.003       # dot diameter [m]
joint_limit: 0.8         # largest |theta_i| accepted when ordering markers [rad]
markers:
  - {id: dot0, link: 1, offset: 0.0}     # joint 1 (motor axis)
  - {id: dot1, link: 2, offset: 0.0}     # joint 2
  - {id: dot2, link: 3, offset: 0.0}
  - {id: dot3, link: 4, offset: 0.0}
  - {id: dot4, link: 5, offset: 0.0}
  - {id: dot5, link: 6, offset: 0.0}
  - {id: dot6, link: 7, offset: 0.0}
  - {id: dot7, link: 8, offset: 0.0}     # joint 8
  - {id: dot8, link: 8, offset: 0.029}   # fingertip
