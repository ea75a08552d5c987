# All markers tracked in one camera frame, ordered from the finger base to the tip.

# stamp: capture time of the frame. frame_id: the finger-plane frame in which x, y are given
# (finray_base: origin at joint 1, x along the undeflected finger towards the tip, y to its left, z up).
std_msgs/Header header
string image_frame_id      # frame_id of the camera image the markers were found in
uint32 frame_index         # running index of the frame in the stream or video file
uint32 num_expected        # how many markers the tracker expects (visible or not)
uint32 num_visible         # how many of them were detected in this frame
finray_interfaces/TrackedMarker[] markers
