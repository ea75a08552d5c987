# DL3008 (pin apt versions): the ros:jazzy image's apt snapshot moves with every Jazzy sync; the
# ROS packages come pinned by the image tag, and pinning Ubuntu's python3-* versions would break the
# build at the next point release.  PyPI packages are pinned.
ignored:
  - DL3008
