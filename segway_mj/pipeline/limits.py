"""The bounds every run is held to, whichever loop runs it: past them a run has fallen,
its law has diverged or the simulation has blown up (the compiled kernel stops there; the
3D model's Python validation loop uses the same bounds)."""

import math

# The body lies on the floor at ±90°: a run that gets there has fallen.
FALL_ANGLE = math.pi / 2
# A thousand times the largest torque any balancing run here needs: past it the law has
# diverged, and the next steps would blow the state up.
TORQUE_DIVERGED = 1e6
# MuJoCo's mjMAXVAL: a state or acceleration component past it has blown up. The run is
# stopped here, at that step, whatever the engine's release then does itself (4.0 warns and
# resets the data; 4.1 does not always): the verdict must not depend on it.
MAX_STATE = 1e10
# rad/s² and m/s²: an acceleration that adds 1e5 rad/s to a wheel in one millisecond. A fall,
# a kerb or a landing on stiff contact stays orders of magnitude below; a step past it is a
# numerical blow-up, caught here before MuJoCo's own check (at mjMAXVAL) would reset the data.
MAX_ACCELERATION = 1e8
# |v| below it counts as at rest for the speed's settle time (studies.metrics.V_BAND).
V_BAND = 0.05
