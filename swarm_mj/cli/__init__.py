"""The `swarm-mj` command (`main`) and the argument helpers the scripts share.
The top room: nothing in the package imports it."""
