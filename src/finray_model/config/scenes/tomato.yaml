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
