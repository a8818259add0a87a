"""The simulation room: `simulate()`, the ideal and physical runners, the
compiled closed loop, the MuJoCo scene, rotors, faults, contacts, scoring and
the record of a run. Imports `planning`, `scenario`, `common` and `controllers`."""
