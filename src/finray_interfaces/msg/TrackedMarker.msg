# One marker on the finger, as seen in one camera frame.

string id                  # marker label: "dot<k>" for colour dots, "aruco<id>" for ArUco markers
uint32 index               # position along the finger, 0 = closest to the base, increasing towards the tip
bool visible               # false: expected but not detected (occluded / lost); positions are NaN then
float32 confidence         # detection confidence in [0, 1] (0 when not visible)
float64 u                  # image column of the sub-pixel centroid [px] (undistorted = false: raw image)
float64 v                  # image row of the sub-pixel centroid [px]
float64 x                  # position in the finger plane [m], frame of TrackedMarkers.header.frame_id
float64 y                  # position in the finger plane [m]
