# The 60 mm tomato of section II.A: a sphere of radius 30 mm whose centre faces the finger 25 mm
# from the fingertip (x = 77 mm), 2 mm clear of the straight finger on its +y side.  The motor
# closes the finger onto it; the contact point (closest point of the centre line) slides along
# the finger and may move from link to link.
name: tomato
description: 60 mm sphere 25 mm from the tip, motor torque 0.3 N m
chain:
  preset: paper
  stiffness: {law: parabolic, k1: 0.897}
  damping: {law: parabolic, c1: 0.090}
motor_torque: 0.3
contacts:
  - {type: sphere, center: [0.077, 0.032], radius: 0.030, side: 1}
solver: {rtol: 1.0e-10, gap_tol: 1.0e-12}
# What the live model node must serve (finray_model.live): a slow grasp; no load cell touches the
# finger; link angles come from the tracker.  0.5 mm at the tip is ~5 % of its 9.5 mm deflection.
experiment:
  inputs: [motor_torque, tracked_angles]
  accuracy: {tip_position: 0.5e-3}      # [m]
  sample_rate: 1000                     # DAQ rate [Hz]
  bandwidth: 0.05                       # [Hz]: input time scale 3.2 s
  contact_stiffness: 2.0e3              # a ripe tomato's skin, roughly [N/m] (dynamic models only)
