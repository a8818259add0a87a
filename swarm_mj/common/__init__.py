"""The lowest room: where the package's data lives, progress bars, output folders
that appear whole or not at all, the user-error type and the version. Imports
nothing else of swarm_mj."""
