"""The workspace's header: where each number a compiled run keeps lives.

A run's whole state between two ``mj_step`` calls is one float64 array (see
:mod:`segway_mj.native.workspace`, which lays it out from a scenario, and
:mod:`segway_mj.native.kernel`, which runs it). Its first :data:`HEADER` slots are fixed:
counters, the verdict's statistics, the offsets and sizes of the regions that follow, and
five slots per pipeline stage. The stages (:mod:`segway_mj.sensing`,
:mod:`segway_mj.actuation`, :mod:`segway_mj.world`) and the kernel read them by these names.
"""

LENGTH = 0  # total length of the workspace
K = 1  # physics steps taken (the index of the next step)
COUNTDOWN = 2  # physics steps until the law is evaluated again (0: at this step)
STOP = 3  # why the run stopped (STOP_*), 0 while it runs
STOP_K = 4  # the physics step at which it stopped
STOP_VALUE = 5  # the offending value (θ, a torque), for the message
DT = 6
HOLD = 7
TAU_MAX = 8
RHO1_0, RHO1_INF, L1, BAND = 9, 10, 11, 12
MAX_RATIO = 13  # max |θ|/ρ1 over every physics step
MAX_ABS = 14  # max |θ|
FIRST_EXIT_K = 15  # first step with |θ| >= ρ1, -1: none
LAST_OUT_K = 16  # last step with |θ| >= the settle band, -1: none
PEAK_TAU = 17  # max |applied torque| over logged control steps (a motor's: every step)
FLIPS = 18  # sign changes of the internal signal at FLIP_INDEX
LAST_SIGN = 19  # its last non-zero sign (0: none yet)
FINAL_X, FINAL_V, FINAL_THETA = 20, 21, 22
NEXT_CHANGE = 23  # index of the next row of the disturbance schedule
N_CHANGES = 24
SCHEDULE = 25  # offset of the schedule: rows (step, pitch torque, fx, fz)
CHASSIS = 26  # body index of the chassis (row of xfrc_applied)
NBODY = 27
XFRC = 28  # offset of an nbody x 6 buffer for xfrc_applied
STATE = 29  # offset of the state buffer: time, qpos (3), qvel (3)
S4 = 30  # offset of the law's input (θ, θ', θw, θw')
MEM, N_MEM = 31, 32
PAR, N_PAR = 33, 34
OUT, N_OUT = 35, 36
FLIP_INDEX = 37  # index into OUT whose sign changes are counted, -1: none
# Logged rows: offset, capacity (0: log none; when full, the last slot takes the latest), count
ROWS, ROW_CAP, N_ROWS = 38, 39, 40
U = 41  # what the last control step wrote to ``ctrl`` (the actuation stage's output)
EXTERNAL_U = 42  # the torque a Python controller computed for this control step
# The pipeline's stages (plant -> sensing -> estimator -> law -> actuation -> MuJoCo). Each
# has five slots from its base: KIND (0: off, the ideal estimator, a pass-through), the
# offset and size of its own region (parameters, then memory), the offset and count of its
# logged signals (inside the SIG region).
SENSING, ESTIMATOR, ACTUATION = 43, 48, 53
KIND, REGION, N_REGION, SIGNALS, N_SIGNALS = 0, 1, 2, 3, 4
SIG, N_SIG = 58, 59  # every stage's logged signals, logged after the law's internals
SENSORDATA, N_SENSORDATA = 60, 61  # address and length of this run's ``d.sensordata``
SENSED_K = 62  # the physics step sensing last ran at (-1: none): a driver may sense ahead
ESTIMATED_K = 63  # the physics step S4 was last estimated at (-1: none), the same way
# The plant stage (its five slots as the others'): kind 0 the planar model, whose state
# is read as it is; segway_mj.world.stage.PLANT3D the 3D model, reduced to the planar state.
PLANT = 64
# The scripted reference (its five slots as the others'): kind 0 none, else its region is
# segway_mj.controllers.reference's and its signals (x_ref, v_ref) are logged.
REFERENCE = 69
# The league's metrics, accumulated over the logged control steps (the rows of the log,
# whether or not a row is kept): sums, peaks, the last values (see workspace.metrics).
M_H = 74  # the control period, s
M_X0, M_THETA0 = 75, 76  # the initial x (distances from it) and θ (overshoot: past 0)
M_ROWS = 77  # control steps folded in
M_ABS_THETA, M_SQ_THETA, M_SQ_TAU = 78, 79, 80  # Σ|θ|, Σθ², Στ²
M_ENERGY, M_PEAK_POWER = 81, 82  # Σ|τ·ω̄| (ω̄ the mean over the period), max of it
M_PREV_TAU, M_PREV_OMEGA = 83, 84  # the last row's τ and ω (its period's end is the next row)
M_MAX_DISTANCE, M_PEAK_WHEEL_RATE, M_OVERSHOOT = 85, 86, 87
M_LAST_K, M_V_LAST_OUT_K = 88, 89  # the last row's step, the last with |v| >= V_BAND (-1)
M_ABS_TRACK, M_SQ_TRACK, M_LAST_TRACK = 90, 91, 92  # Σ|e|, Σe², |e| of the last row
TRACKS = 93  # 1: the law follows the reference (CompiledLaw.tracks_reference)
QACC, NV = 94, 95  # offset and size of a buffer for the last step's qacc (all nv of them)
HEADER = 96

ROW_FIXED = 8  # a logged row: step k, qpos (3), qvel (3), commanded torque; then OUT, SIG

STOP_FELL, STOP_UNSTABLE, STOP_RESET, STOP_NONFINITE_TORQUE, STOP_TORQUE_DIVERGED = 1, 2, 3, 4, 5
STOP_ACCELERATION = 6
