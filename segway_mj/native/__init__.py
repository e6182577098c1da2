"""The closed loop in compiled code: MuJoCo's C API called from numba, the laws run natively."""
