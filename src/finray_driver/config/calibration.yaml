# finray_driver default calibration.
# These are the TRUE constants of the simulated rig (finray-simrig defaults), so the node and the
# simulated rig agree out of the box.  For the real board, calibrate (README: "Calibration") and
# point the node's calibration_file parameter at the file finray-calibrate writes.
schema: finray_driver/calibration
version: 1
ina219:
  shunt_ohms: 0.1            # Adafruit INA219 breakout shunt [ohm]
  shunt_lsb_volts: 1.0e-05   # shunt-voltage register LSB [V]
  bus_lsb_volts: 0.001       # the firmware sends the bus voltage in mV
motor:
  torque_constant: 0.35      # K_t [N m/A], Fig. 9 fit
  torque_offset: 0.0         # [N m]
load_cell:
  tare_counts: 8421.0        # HX711 reading with no load [counts]
  scale_newton_per_count: 4.5e-05
encoder:
  counts_per_rev: 4480       # quadrature counts per finger-shaft revolution (64 CPR x 70:1)
  direction: 1               # +1: counts rise CCW about +z (REP 103)
limits:                      # beyond these a sample is flagged OUT_OF_RANGE (never dropped)
  current_abs_max: 3.2       # [A] (INA219 range with 0.1 ohm at PGA /8)
  torque_abs_max: 1.5        # [N m]
  force_abs_max: 50.0        # [N]
