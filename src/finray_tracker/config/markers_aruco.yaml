# ArUco alternative for the paper finger: one 6 mm tag (black square; stickers have a 1-cell white
# border) in the middle of every link, two on the long last link.  Each tag's four corners are fitted
# rigidly to its link, so one tag is enough to measure a link's orientation.
kind: aruco
chain: {lengths: [0.013, 0.010, 0.010, 0.010, 0.010, 0.010, 0.010, 0.029], base_offset: 0.0}
marker_size: 0.006       # tag side (black square) [m]
aruco_dictionary: DICT_4X4_50
joint_limit: 0.8
markers:
  - {id: aruco0, aruco_id: 0, link: 1, offset: 0.0065}
  - {id: aruco1, aruco_id: 1, link: 2, offset: 0.005}
  - {id: aruco2, aruco_id: 2, link: 3, offset: 0.005}
  - {id: aruco3, aruco_id: 3, link: 4, offset: 0.005}
  - {id: aruco4, aruco_id: 4, link: 5, offset: 0.005}
  - {id: aruco5, aruco_id: 5, link: 6, offset: 0.005}
  - {id: aruco6, aruco_id: 6, link: 7, offset: 0.005}
  - {id: aruco7, aruco_id: 7, link: 8, offset: 0.008}
  - {id: aruco8, aruco_id: 8, link: 8, offset: 0.021}
