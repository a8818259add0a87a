"""Low-level quadrotor controllers (PID, LQR, mixer): pure, vectorised functions
over all vehicles, with parameters read from the compiled MJCF. They know
nothing of the paper's planning layer."""
