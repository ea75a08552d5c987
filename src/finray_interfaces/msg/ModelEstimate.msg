# One FREM model estimate, computed from one input sample (motor torque, optionally tracked angles).
# Conventions: docs/conventions.md. All vectors in header.frame_id (finray_base, planar: z = 0).

# stamp: the stamp of the input sample this estimate was computed from (so latency = now - stamp).
std_msgs/Header header
uint32 input_seq           # DAQ sequence number of the input sample

string scene               # scene name (from the scene YAML)
string fidelity            # model actually used: "quasi_static", "first_order" or "full_dynamics"
string source              # "sensorless" (motor torque only) or "fused" (torque + tracked link angles)
uint32 num_elements        # number of rigid elements N of the model that was solved
string layout              # element layout: "paper" (spring at link start) or "hencky" (second order)

float64[] joint_angles     # relative joint angles theta_1..theta_N [rad] (CCW positive)
float64 motor_torque       # motor torque used as input [N m]

geometry_msgs/Vector3 contact_force   # force the environment applies to the finger [N]
float64 contact_force_sigma           # 1-sigma uncertainty of the contact-force magnitude [N] (NaN: unknown)
uint32 contact_link                   # 1-based link carrying the contact (0: no contact)
float64 contact_offset                # contact point distance along that link from its proximal joint [m]
geometry_msgs/Point contact_point     # contact point [m]
geometry_msgs/Point fingertip         # fingertip position [m]

bool in_contact            # the unilateral contact is closed (contact force > 0)
bool converged             # the solver met its tolerance
bool valid                 # converged AND inputs were fresh and in range: safe to use downstream
float64 residual_norm      # equilibrium residual norm at the returned state [N m]
uint32 iterations          # Newton iterations used
float64 solve_time         # wall time of the solve [s]

float64 load_cell_residual     # estimated minus load-cell force magnitude [N] (NaN when no load cell)
float64 tracker_residual_rms   # RMS of predicted minus tracked joint angles [rad] (NaN when no tracker)
