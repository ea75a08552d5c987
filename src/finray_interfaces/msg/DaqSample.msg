# One sample from the finray DAQ board (Arduino: INA219 + HX711 + quadrature encoder),
# raw values as the board sent them beside the calibrated values in SI units.
# Protocol: src/finray_driver/finray_driver/protocol.py (version in PROTOCOL_VERSION).

# stamp: host receive time corrected by the filtered device-to-host clock offset,
# i.e. the best estimate of when the board took the sample. frame_id: the motor frame.
std_msgs/Header header

uint32 seq                 # device sequence number (increments by 1 per sample; gaps = dropped frames)
uint64 device_time_us      # device timestamp [us] since the board's reset (micros(), unwrapped on the host)

float64 current            # motor current [A], INA219 shunt, signed (positive = motor driving +theta)
float64 bus_voltage        # motor supply bus voltage [V], INA219
float64 motor_torque       # calibrated motor torque [N m] = torque_constant * current + torque_offset

int32 load_cell_raw        # HX711 raw reading [counts], 24-bit signed
float64 load_cell_force    # calibrated load-cell force [N] = (raw - tare) * scale; positive = finger pushes the cell
bool load_cell_fresh       # true when the HX711 produced a new conversion for this sample (it runs at 10/80 Hz)

int32 encoder_counts       # quadrature encoder count since reset
float64 encoder_angle      # motor shaft angle [rad] = counts * 2 pi / counts_per_rev, CCW positive (REP 103)

float64 motor_command      # motor command in force on the board, normalised duty in [-1, 1]

uint16 status              # bit field of the STATUS_* flags below (0 = all healthy)
uint16 STATUS_OK = 0
uint16 STATUS_INA219_FAULT = 1      # INA219 did not answer on I2C
uint16 STATUS_LOAD_CELL_STALE = 2   # HX711 has not produced a conversion for > 200 ms
uint16 STATUS_WATCHDOG_STOP = 4     # host silent past the timeout: motor stopped by the board
uint16 STATUS_MOTOR_SATURATED = 8   # motor command clipped at +-1
uint16 STATUS_OUT_OF_RANGE = 16     # a calibrated value was outside the configured plausible range
