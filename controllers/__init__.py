"""Low-level quadrotor controllers (PID, LQR, mixer): pure, vectorised functions
over all vehicles, with parameters read from the compiled MJCF. They know
nothing of the paper's planning layer."""

# Controllers the physical model can fly with (the package stays import-light:
# the modules are loaded when a run needs them).
CONTROLLERS = ("lqr", "pid")
