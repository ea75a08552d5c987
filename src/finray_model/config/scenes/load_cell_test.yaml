# The paper's load-cell test (section II.B, Tables IV and VI): a torque of 0.4944 N m at the finger
# base presses link 5 against a uniaxial load cell (the paper measured 5.5952 N).
# Here the load cell's face is a plane touching the straight finger (no preload) at the middle of
# link 5 (x = 48 mm), on the +y side the positive motor torque closes towards; it pushes back
# along -y (fixed direction, Fig. 6).  Solving it with only the motor torque known gives the
# configuration AND the contact force: the sensorless estimate a force controller needs.
name: load_cell_test
description: Tables IV/VI load-cell test, contact on link 5, torque 0.4944 N m
chain:
  preset: paper                       # Table III: 13, 10 x 6, 29 mm
  stiffness: {law: parabolic, k1: 0.897}   # eq. 19, Table V
  damping: {law: parabolic, c1: 0.090}
motor_torque: 0.4944
contacts:
  - {type: plane, link: 5, offset: 0.005, point: [0.048, 0.0], normal: [0.0, -1.0]}
solver: {rtol: 1.0e-10, atol: 1.0e-12, gap_tol: 1.0e-12, max_iter: 100}
# What the live model node must serve (finray_model.live): the paper's test is slow (quasi-static,
# "low-speed experimental tests"): the torque ramps over several seconds and holds.  1 mm at the
# tip is ~5 % of its 21.8 mm deflection at 0.4944 N m, the FREM's own deviation from the
# experiment (Table VI: up to 2.2 % in the angles).  Link angles come from the tracker (Table IV).
experiment:
  inputs: [motor_torque, load_cell, tracked_angles]
  accuracy: {tip_position: 1.0e-3}      # [m]
  sample_rate: 1000                     # DAQ rate [Hz]
  bandwidth: 0.05                       # [Hz]: input time scale 3.2 s (ramps of several seconds)
  contact_stiffness: 1.0e5              # load cell and its mount [N/m] (dynamic models only)
# The finger this FREM models (finray_design; finray_sim's structural plant solves it): the
# paper's optimum in TPU at the fast model's calibrated modulus (docs/design_study.md), pressed on
# the load cell's flat face at the same point (a frictionless plate fixed in the world).
structure:
  design: paper_optimum
  material: {youngs_modulus: 54.8e+6}   # (YAML 1.1 floats need the exponent sign)
  contact: {type: plate, x: 0.048}
# The FREM parameters fitted from that structure by `finray-design fit-frem` (docs/frem_coupled.md;
# diagonal k: every fidelity takes it; `fitted_coupled`: the coupled-K variant, quasi-static only).
fitted: load_cell_test_fitted.yaml
fitted_coupled: load_cell_test_fitted_coupled.yaml
