# A fixed-direction force on link 5 (Fig. 6; Fig. 14 applies 4-10 N on the fifth link), no motor
# torque: 6 N along -y at the middle of link 5.
name: fixed_force
description: 6 N along -y at the middle of link 5, no motor torque
chain:
  preset: paper
  stiffness: {law: parabolic, k1: 0.897}
  damping: {law: parabolic, c1: 0.090}
motor_torque: 0.0
loads:
  - {type: fixed_force, link: 5, offset: 0.005, force: [0.0, -6.0]}
solver: {rtol: 1.0e-10}
