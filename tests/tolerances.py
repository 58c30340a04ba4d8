"""Tolerances for floating-point results compared with stored ones or with another process's,
each with what it stands for (docs/testing.md: what reproduces bit for bit, what to a tolerance).

Measured on one machine (OpenBLAS kernels Haswell, Sandybridge and Prescott; 1 and 2 threads):
the learnt model differs by up to 9e-15 between kernels, the metrics by up to 6e-14 relative, the
stored float32 signals by one float32 step at a sample or two; against a file written on another
machine, the metrics by up to 1.1e-13 relative.
"""

# Positions [m]: 1 um, far below a handle encoder's resolution (~10 um) and ~30 float32 steps at
# the workspace's largest coordinate (the signals are stored as float32: 3e-8 m at 0.3 m), while
# any change to the method moves the hand by millimetres.
POSITION_TOL = 1e-6
# Forces [N]: 0.1 mN, below any force sensor's resolution and ~25 float32 steps at the 30 N limit.
FORCE_TOL = 1e-4
# Times [s]: 1 ns; the samples are k dt and a pick or drop one step (1 ms) later is a change.
TIME_TOL = 1e-9
# Metrics, relative: machines differ by up to 1.1e-13 (measured), and one stored sample one
# float32 step off moves a metric by up to 6e-10 (measured, the tube deviations); 1e-7 leaves
# room for ~100 such steps and is far below what a change to the method does (percent).
METRIC_REL = 1e-7
# ... and absolute, for metrics that are zero (no master force in the baseline): in their units.
METRIC_ABS = 1e-12
# The learnt model: BLAS kernels change priors and means by ~1e-14 (measured); 1e-9 (1 nm, 1 ns)
# is far above that and far below a change in the demonstrations (micrometres and more).
MODEL_TOL = {"priors": 1e-9, "means": 1e-9, "covariances": 1e-12}  # [-], [m | s], [m^2 | s^2]
LOG_LIKELIHOOD_REL = 1e-9  # of a sum over ~3000 samples
