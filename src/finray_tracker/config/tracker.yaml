# finray_tracker settings (finray_tracker.tracker.TrackerConfig). Plane units: metres.
dots:                     # coloured-dot detector (OpenCV HSV: hue 0..180, saturation / value 0..255)
  hue: [40, 85]           # hue band of the dots (green); low > high wraps through 0 (red dots: [170, 10])
  sat_min: 80             # minimum saturation: rejects grey/white highlights and the finger itself
  val_min: 40             # minimum value: rejects dark noise; lower it for a dim scene
  area_min: 15.0          # blob area range [px^2]
  area_max: 3000.0
  circularity_min: 0.55   # 4 pi A / P^2 (1 = disc)
  roundness_min: 0.92     # minor/major axis ratio of the blob's moments: partly hidden / merged dots fail
  open_kernel: 3          # morphological opening against pixel noise (0 = off)
  weight_floor: 0.25      # fraction of the peak colour score dropped before the sub-pixel centroid
  pad: 3                  # pixels around each blob used by the centroid (covers blurred edges)
ordering:
  distance_tolerance: 0.0015   # slack on the chain's marker-distance intervals [m]
  turn_tolerance: 0.15         # slack on the turn-angle intervals [rad]
  max_skip: 2                  # consecutive missing markers bridged by the base-to-tip walk
  beam_width: 24
  missing_cost: 6.0
  gate: 0.004                  # association gate around each tracked marker's prediction [m]
  reacquire_gate: 0.002        # gate around a just-lost marker's chain prediction [m] ...
  reacquire_growth: 0.001      # ... growing by this per frame unseen [m/frame], up to 2 x gate
  min_tracked_fraction: 0.5    # fewer tracked markers than this fraction: re-run the base-to-tip walk
use_roi: true              # after the first frame, search only around predicted markers
roi_margin_px: 6.0
full_frame_every: 15       # while a marker stays missing, search the full frame every N frames
centroid_sigma_px: 0.05    # centroid noise of a confidence-1 detection [px] (sets the angle sigmas)
min_confidence: 0.05
area_ratio: [0.6, 1.7]     # accepted dot area / area predicted by the calibration (partly hidden or merged dots fail)
aruco_refinement: lines     # ArUco layouts: corner refinement (lines | apriltag | subpix | contour | none)
